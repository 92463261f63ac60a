"""Parameter studies: a study file expanded into validated scenes, run on Dask, summarised per run.

A study file (TOML) names a base scene and the overrides applied to it, by dotted key:

    base = "../demo.toml"                     # relative to the study file
    [grid]                                    # every combination (cartesian product)
    "bulldozer.amplitude_m" = [0.005, 0.01]
    [[runs]]                                  # explicit override tables, each combined with the grid
    "material.wall_friction_deg" = 0
    [cluster]                                 # kind = local | slurm | pbs, workers, cores, memory, ...

Each run lives in `<root>/<study name>/<run id>/`, a run folder of `run_scene`; the id is a readable
prefix of its overrides plus a hash of the resolved scene, so the same scene keeps its folder.
Runs sharing a `packing_key` start from the settled pile of the first of them. The summary
(`study.csv`, `study.parquet`, `study.h5`) is built from the run folders' manifests only.
"""
from __future__ import annotations

import asyncio
import contextlib
import hashlib
import importlib.util
import itertools
import json
import os
import re
import shutil
import signal
import sys
import threading
import time
import tomllib
import uuid
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from .deck import SETTLED_FILE
from .errors import EmbankmentError, InvalidInput, LiggghtsFailed, PostProcessError, RunInterrupted, SceneError
from .pipeline import after_run
from .runner import MANIFEST, Profile, packing_key, read_manifest, run_scene, scene_hash, write_json_atomic
from .scene import NAME_RE, Scene, apply_overrides, scene_from_dict

DEFAULT_ROOT = Path("runs")
CLUSTER_KINDS = ("local", "slurm", "pbs")
BATCH_WORKERS = 10  # default number of batch jobs (slurm, pbs) when neither the file nor --workers says
MAX_LISTED = 40


class StudyError(InvalidInput):
    """An invalid study: problems of the file itself, or of runs whose scene does not validate.

    `problems` holds (run id or None, overrides, key, value, rule) tuples.
    """

    def __init__(self, problems: list[tuple[str | None, dict, str, object, str]], source: str | None = None):
        self.problems = problems
        self.source = source
        lines = []
        for run_id, overrides, key, value, rule in problems[:MAX_LISTED]:
            where = f"run {run_id} ({_overrides_text(overrides)})" if run_id else (source or "study")
            lines.append(f"{where}: {key} = {value!r}: {rule}")
        if len(problems) > MAX_LISTED:
            lines.append(f"... and {len(problems) - MAX_LISTED} more")
        super().__init__("invalid study, nothing was run\n  " + "\n  ".join(lines))


class StudyInterrupted(RunInterrupted):
    """Ctrl-C or SIGTERM stopped the study; its runs in flight are marked interrupted."""


# ---------------------------------------------------------------------------------- the study file

@dataclass(frozen=True)
class ClusterSpec:
    """Where the runs go; `[cluster]` of the study file, then the command line."""

    kind: str = "local"
    workers: int | None = None     # local: worker processes (default: cores of the machine / cores); batch: jobs
    np: int | None = None          # MPI processes of every run (sets [numerics] np); default the scene's
    cores: int | None = None       # cores per worker (one LIGGGHTS run at a time); default the largest np
    memory: str | None = None      # per worker; batch default 2GB
    walltime: str = "01:00:00"     # batch jobs; workers retire a little before it
    account: str | None = None
    queue: str | None = None
    interface: str | None = None   # network interface of scheduler and workers, e.g. ib0 (batch)
    retries: int = 2               # for runs whose worker was lost or that raised unexpectedly


CLUSTER_RULES = {
    "kind": (str, lambda v: v in CLUSTER_KINDS, f"must be one of {', '.join(CLUSTER_KINDS)}"),
    "workers": (int, lambda v: v >= 1, "must be an integer >= 1"),
    "np": (int, lambda v: 1 <= v <= 1024, "must be an integer within [1, 1024]"),
    "cores": (int, lambda v: v >= 1, "must be an integer >= 1"),
    "memory": (str, lambda v: _parse_bytes(v) is not None, "must be a size such as \"4GB\""),
    "walltime": (str, lambda v: _walltime_s(v) is not None, "must be HH:MM:SS or D-HH:MM:SS"),
    "account": (str, lambda v: bool(v), "must be a non-empty string"),
    "queue": (str, lambda v: bool(v), "must be a non-empty string"),
    "interface": (str, lambda v: bool(v), "must be a non-empty string"),
    "retries": (int, lambda v: 0 <= v <= 20, "must be an integer within [0, 20]"),
}


@dataclass(frozen=True)
class Run:
    id: str
    overrides: dict[str, Any]
    scene: Scene

    @property
    def packing_key(self) -> str:
        return packing_key(self.scene)


@dataclass(frozen=True)
class Study:
    name: str
    path: Path
    base: Path
    runs: tuple[Run, ...]
    cluster: ClusterSpec
    duplicates: tuple[str, ...] = ()   # override sets dropped because they resolve to an earlier run's scene

    def directory(self, root: str | Path = DEFAULT_ROOT) -> Path:
        return Path(root) / self.name

    @property
    def cores_per_run(self) -> int:
        return max(r.scene.numerics.np for r in self.runs)


def load_study(path: str | Path) -> Study:
    """Read a study file and expand it into validated runs; raise StudyError listing every problem."""
    path = Path(path)
    source = str(path)
    data = _read_toml(path, source)
    problems: list = []
    known = ("name", "base", "grid", "runs", "cluster")
    for key in data:
        if key not in known:
            problems.append((None, {}, key, data[key], f"unknown key or table; known: {', '.join(known)}"))
    name = data.get("name", path.stem)
    if not isinstance(name, str) or not NAME_RE.match(name):
        problems.append((None, {}, "name", name, "must be 1-100 characters of letters, digits, '_', '-', '.'"))
    base_path, base = None, None
    if not isinstance(data.get("base"), str):
        problems.append((None, {}, "base", data.get("base"), "is required: the base scene file, relative to the study file"))
    else:
        base_path = (path.parent / data["base"]).resolve()
        try:
            base = tomllib.loads(base_path.read_text())
        except OSError as e:
            problems.append((None, {}, "base", data["base"], f"cannot be read ({base_path}): {e.strerror}"))
        except tomllib.TOMLDecodeError as e:
            problems.append((None, {}, "base", data["base"], f"is not valid TOML: {e}"))
    cluster = _cluster_spec(data.get("cluster", {}), problems)
    combos = _override_sets(data.get("grid"), data.get("runs"), problems)
    if problems:
        raise StudyError(problems, source)
    runs, duplicates = _expand(base, combos, cluster, problems)
    if not runs and not problems:
        problems.append((None, {}, "grid", None, "gives no runs"))
    elif runs and cluster.cores is not None and cluster.cores < max(r.scene.numerics.np for r in runs):
        problems.append((None, {}, "cluster.cores", cluster.cores, "must be at least the np of every run"))
    if problems:
        raise StudyError(problems, source)
    return Study(name=name, path=path.resolve(), base=base_path, runs=tuple(runs), cluster=cluster,
                 duplicates=tuple(duplicates))


def _read_toml(path: Path, source: str) -> dict:
    try:
        return tomllib.loads(path.read_text())
    except OSError as e:
        raise StudyError([(None, {}, "file", source, f"cannot be read: {e.strerror}")], source) from e
    except tomllib.TOMLDecodeError as e:
        raise StudyError([(None, {}, "file", source, f"is not valid TOML: {e}")], source) from e


def _cluster_spec(raw, problems) -> ClusterSpec:
    if not isinstance(raw, dict):
        problems.append((None, {}, "[cluster]", raw, "must be a table"))
        return ClusterSpec()
    values = {}
    for key, value in raw.items():
        if key not in CLUSTER_RULES:
            problems.append((None, {}, f"cluster.{key}", value, f"unknown key; known: {', '.join(CLUSTER_RULES)}"))
            continue
        kind, check, rule = CLUSTER_RULES[key]
        if isinstance(value, bool) or not isinstance(value, kind) or not check(value):
            problems.append((None, {}, f"cluster.{key}", value, rule))
            continue
        values[key] = value
    return ClusterSpec(**values)


def _flatten(table: dict, prefix: str = "") -> dict[str, Any]:
    """Dotted keys from nested TOML tables: `[grid.bulldozer] amplitude_m` is `"bulldozer.amplitude_m"`."""
    out = {}
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(_flatten(value, dotted + "."))
        else:
            out[dotted] = value
    return out


def _override_sets(grid, runs, problems) -> list[dict[str, Any]]:
    """[[runs]] x [grid], in file order; one empty set when neither is given (the base alone)."""
    grid = {} if grid is None else grid
    runs = [{}] if runs is None else runs
    if not isinstance(grid, dict):
        problems.append((None, {}, "[grid]", grid, "must be a table of dotted keys -> lists of values"))
        return []
    if not isinstance(runs, list) or not all(isinstance(r, dict) for r in runs):
        problems.append((None, {}, "[[runs]]", runs, "must be an array of tables of dotted keys -> values"))
        return []
    grid = _flatten(grid)
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            problems.append((None, {}, f"grid.{key}", values, "must be a non-empty list of values"))
    runs = [_flatten(r) for r in runs]
    for i, r in enumerate(runs):
        for key in r:
            if key in grid:
                problems.append((None, {}, f"runs[{i}].{key}", r[key], "is also in [grid]: give each key in one place"))
    if problems:
        return []
    keys = list(grid)
    return [{**r, **dict(zip(keys, combo))} for r in runs for combo in itertools.product(*grid.values())]


def _expand(base: dict, combos, cluster: ClusterSpec, problems) -> tuple[list[Run], list[str]]:
    runs, seen, duplicates = [], {}, []
    start = apply_overrides(base, {"numerics.np": cluster.np}) if cluster.np is not None else base
    for overrides in combos:
        resolved = apply_overrides(start, overrides)
        try:
            scene = scene_from_dict(resolved)
        except SceneError as e:
            rid = run_id(overrides, _dict_hash(resolved))
            problems += [(rid, overrides, key, value, rule) for key, value, rule in e.problems]
            continue
        digest = scene_hash(scene)
        if digest in seen:
            duplicates.append(f"{_overrides_text(overrides)} = {seen[digest]}")
            continue
        rid = run_id(overrides, digest)
        seen[digest] = rid
        runs.append(Run(id=rid, overrides=overrides, scene=scene))
    return runs, duplicates


def run_id(overrides: dict[str, Any], digest: str) -> str:
    """`amplitude_m=0.005_wall_friction_deg=10-<10 hex of the scene hash>`; `base-<hash>` without overrides."""
    parts = [f"{key.rsplit('.', 1)[-1]}={_short(value)}" for key, value in overrides.items()]
    prefix = re.sub(r"[^A-Za-z0-9._=+-]", "-", "_".join(parts))[:80] or "base"
    return f"{prefix}-{digest[:10]}"


def _short(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (int, str)):
        return str(value)
    return json.dumps(value, separators=(",", ":"), sort_keys=True)


def _dict_hash(d: dict) -> str:
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()


def _overrides_text(overrides: dict) -> str:
    return ", ".join(f"{k}={_short(v)}" for k, v in overrides.items()) or "base scene"


def _parse_bytes(text: str) -> int | None:
    from dask.utils import parse_bytes

    try:
        return parse_bytes(text)
    except (ValueError, TypeError):
        return None


def _walltime_s(text: str) -> int | None:
    m = re.fullmatch(r"(?:(\d+)-)?(\d+):(\d{2}):(\d{2})", text)
    if not m:
        return None
    days, h, mi, s = (int(g or 0) for g in m.groups())
    total = ((days * 24 + h) * 60 + mi) * 60 + s
    return total if total > 0 else None


# ------------------------------------------------------------------------ worker side: one run

_ACTIVE: dict[str, set[str]] = {}   # study token -> run folders being run in this worker process
_STOPPED: set[str] = set()
_LOCK = threading.Lock()


@dataclass(frozen=True)
class GuardedProfile(Profile):
    """LIGGGHTS launched so that it dies with the worker thread that started it, and not at all
    once its study is stopped (a cancelled task keeps running in its thread otherwise)."""

    token: str = ""

    def command(self, np: int) -> list[str]:
        if self.token in _STOPPED:
            raise RunInterrupted("study stopped before LIGGGHTS started")
        cmd = super().command(np)
        setpriv = shutil.which("setpriv")
        # the parent-death signal goes to LIGGGHTS (SIGKILL: it takes SIGTERM as "stop at the next
        # restart") or to mpirun (SIGTERM, which it passes on to its ranks) when the worker dies
        return [setpriv, "--pdeathsig", "KILL" if np == 1 else "TERM", *cmd] if setpriv else cmd


def execute_run(run_id: str, scene: Scene, directory: str, packing: str | None, token: str, after=None) -> dict:
    """The task: one run through `run_scene` in its folder. LIGGGHTS failures are results, not errors,
    so that Dask retries only what is worth retrying (a lost worker, an unexpected exception)."""
    directory = Path(directory)
    _event(token, {"run": run_id, "state": "started"})
    with _LOCK:
        _ACTIVE.setdefault(token, set()).add(str(directory))
    try:
        manifest = run_scene(scene, directory, progress=False, after=after, packing=packing,
                             profile=GuardedProfile(token=token))
        return {"run_id": run_id, "status": manifest["status"], "reason": None}
    except PostProcessError as e:  # LIGGGHTS is done; the manifest holds `post_error`
        return {"run_id": run_id, "status": "done", "reason": str(e)}
    except EmbankmentError as e:
        stopped = token in _STOPPED or isinstance(e, RunInterrupted)
        status = "interrupted" if stopped else "failed"
        reason = e.reason if isinstance(e, LiggghtsFailed) else str(e)
        if read_manifest(directory) is None:  # failed before run_scene wrote one
            record_outcome(directory, scene, status, reason)
        return {"run_id": run_id, "status": status, "reason": reason}
    except Exception as e:
        m = read_manifest(directory)
        if m and m.get("status") == "running" and m.get("driver_pid") == os.getpid():
            record_outcome(directory, scene, "failed", f"{type(e).__name__}: {e}")
        raise
    finally:
        with _LOCK:
            _ACTIVE.get(token, set()).discard(str(directory))
        _event(token, {"run": run_id, "state": "finished"})


def _event(token: str, msg: dict) -> None:
    try:
        from distributed import get_worker

        get_worker().log_event(f"embankment-study-{token}", msg)
    except ValueError:  # not in a worker
        pass


async def stop_runs(token: str, grace_s: float = 3.0, limit_s: float = 15.0) -> int:
    """Run on every worker (`client.run`): no new LIGGGHTS for this study, and the running ones
    killed with their process group (SIGTERM, SIGKILL after `grace_s`); returns once their tasks ended."""
    with _LOCK:
        _STOPPED.add(token)
    t0 = time.monotonic()
    termed: dict[int, float] = {}
    while True:
        with _LOCK:
            active = list(_ACTIVE.get(token, ()))
        if not active or time.monotonic() - t0 > limit_s:
            return len(termed)
        for directory in active:
            try:
                pid = int((Path(directory) / "liggghts.pid").read_text())
            except (OSError, ValueError):
                continue
            now = time.monotonic()
            if pid not in termed or now - termed[pid] > grace_s:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    os.killpg(pid, signal.SIGKILL if pid in termed else signal.SIGTERM)
                termed.setdefault(pid, now)
        await asyncio.sleep(0.1)


def ignore_interrupt_plugin():
    """A worker plugin for local workers: Ctrl-C reaches the whole terminal process group, and the
    study, not each worker, must stop the runs (the workers go when the cluster closes)."""
    from distributed.diagnostics.plugin import WorkerPlugin

    class IgnoreInterrupt(WorkerPlugin):
        name = "embankment-ignore-sigint"

        def setup(self, worker):
            if threading.current_thread() is threading.main_thread():
                signal.signal(signal.SIGINT, signal.SIG_IGN)

    return IgnoreInterrupt()


def record_outcome(directory: Path, scene: Scene, status: str, reason: str) -> None:
    """Mark a run folder's manifest (or write a minimal one) when the run ended outside `run_scene`."""
    directory.mkdir(parents=True, exist_ok=True)
    m = read_manifest(directory) or {"name": scene.name, "scene": scene.to_dict(), "scene_sha256": scene_hash(scene),
                                     "packing_key": packing_key(scene), "packing_source": None, "started": None}
    m.update(status=status, reason=reason, ended=datetime.now(timezone.utc).isoformat(timespec="seconds"))
    write_json_atomic(directory / MANIFEST, m)


# ------------------------------------------------------------------------------------ clusters

def machine_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


@contextlib.contextmanager
def open_client(spec: ClusterSpec, cores: int, n_runs: int, scheduler: str | None = None,
                log_directory: Path | None = None):
    """A Dask client: joined to `scheduler`, or on a cluster made from `spec` and closed afterwards.
    Yields (client, cluster or None, number of workers asked for)."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        with Client(scheduler) as client:
            yield client, None, None
        return
    # the workers' statistical profiler costs a few % of a core each, for nothing here
    with dask.config.set({"distributed.scheduler.allowed-failures": spec.retries,
                          "distributed.worker.profile.enabled": False}):
        if spec.kind == "local":
            n = min(spec.workers or max(1, machine_cores() // cores), n_runs)
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                   memory_limit=spec.memory or "auto", dashboard_address=None)
        else:
            n = min(spec.workers or BATCH_WORKERS, n_runs)
            cluster = _batch_cluster(spec, cores, log_directory)
            cluster.scale(jobs=n)
    try:
        with Client(cluster) as client:
            if spec.kind == "local":
                client.register_plugin(ignore_interrupt_plugin())
            yield client, cluster, n
    finally:
        cluster.close()


def _batch_cluster(spec: ClusterSpec, cores: int, log_directory: Path | None):
    """SLURM or PBS jobs of one worker process with one thread each, asking for `cores` CPUs."""
    import dask_jobqueue

    walltime = _walltime_s(spec.walltime)
    lifetime = max(60, walltime - max(120, walltime // 20))  # retire before the batch system kills the job
    memory = spec.memory or "2GB"
    kw = dict(cores=1, processes=1, memory=memory, walltime=spec.walltime, account=spec.account,
              queue=spec.queue, interface=spec.interface, python=sys.executable, job_name="embankment",
              worker_extra_args=["--lifetime", f"{lifetime}s"],
              log_directory=str(log_directory) if log_directory else None)
    if spec.kind == "slurm":
        if cores == 1:
            return dask_jobqueue.SLURMCluster(**kw)
        # MPI slots are tasks: one job of `cores` tasks (not one task of `cores` CPUs) for mpirun
        return dask_jobqueue.SLURMCluster(job_directives_skip=["-n 1", "--cpus-per-task"],
                                          job_extra_directives=["--nodes=1", f"--ntasks={cores}", "--cpus-per-task=1"], **kw)
    from dask_jobqueue.pbs import pbs_format_bytes_ceil

    mem = pbs_format_bytes_ceil(_parse_bytes(memory))
    return dask_jobqueue.PBSCluster(resource_spec=f"select=1:ncpus={cores}:mpiprocs={cores}:mem={mem}", **kw)


# ------------------------------------------------------------------------------- running a study

@dataclass(frozen=True)
class StudyResult:
    table: Any                      # the summary (pandas DataFrame), one row per run
    ran: tuple[str, ...]            # runs started by this call
    skipped: tuple[str, ...]        # runs already done

    @property
    def failed(self) -> tuple[str, ...]:
        return tuple(self.table.loc[self.table["status"] != "done", "run_id"])

    @property
    def post_failed(self) -> tuple[str, ...]:
        """Runs done in LIGGGHTS whose ingest or analysis failed."""
        return tuple(self.table.loc[self.table["post_error"].notna(), "run_id"])


def _is_done(run: Run, directory: Path, after) -> bool:
    """As `run_scene` sees it: done for this scene, and post-processed when there is post-processing."""
    m = read_manifest(directory)
    return (bool(m) and m.get("status") == "done" and m.get("scene_sha256") == scene_hash(run.scene)
            and (after is None or "metrics" in m))


def _packing_sources(study: Study, study_dir: Path) -> dict[str, Path]:
    """packing_key -> settled.data of a finished run of the study that filled and settled its pile."""
    sources = {}
    for run in study.runs:
        m = read_manifest(study_dir / run.id)
        settled = study_dir / run.id / SETTLED_FILE
        if m and m.get("status") == "done" and not m.get("packing_source") and settled.is_file():
            sources.setdefault(run.packing_key, settled.resolve())
    return sources


class _Schedule:
    """Which runs may start now: the first run of each packing key, then the rest from its pile."""

    def __init__(self, todo: list[Run], sources: dict[str, Path], reuse_packing: bool):
        self.ready: list[tuple[Run, Path | None]] = []
        self.waiting: dict[str, list[Run]] = {}
        self.leaders: dict[str, Run] = {}
        for run in todo:
            key = run.packing_key
            if not reuse_packing:
                self.ready.append((run, None))
            elif key in sources:
                self.ready.append((run, sources[key]))
            elif key in self.leaders:
                self.waiting.setdefault(key, []).append(run)
            else:
                self.leaders[key] = run
                self.ready.append((run, None))

    def pop_ready(self) -> list[tuple[Run, Path | None]]:
        out, self.ready = self.ready, []
        return out

    def finished(self, run: Run, settled: Path | None) -> None:
        """A leader ended: its followers start from its pile, or the next one leads if it failed."""
        key = run.packing_key
        if self.leaders.get(key) is not run:
            return
        followers = self.waiting.pop(key, [])
        if settled is not None and settled.is_file():
            del self.leaders[key]
            self.ready += [(f, settled) for f in followers]
        elif followers:
            self.leaders[key] = followers[0]
            self.ready.append((followers[0], None))
            if followers[1:]:
                self.waiting[key] = followers[1:]
        else:
            del self.leaders[key]

    def cancel(self) -> None:
        self.ready, self.waiting = [], {}


class _Progress:
    """The study's bar: runs done, failed and running; tqdm's estimate of the time left."""

    def __init__(self, study: Study, total: int, enabled: bool | None):
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="run", desc=study.name, dynamic_ncols=True,
                        disable=None if enabled is None else not enabled)
        self.done = self.failed = 0
        self.running: set[str] = set()
        self.started: set[str] = set()

    def on_event(self, event) -> None:  # from the workers, through the scheduler
        msg = event[1]
        if msg["state"] == "started":
            self.started.add(msg["run"])
            self.running.add(msg["run"])
        else:
            self.running.discard(msg["run"])

    def finished(self, run: Run, status: str, reason: str | None) -> None:
        self.running.discard(run.id)
        if status == "done":
            self.done += 1
        else:
            self.failed += 1
        if reason:
            self.bar.write(f"{run.id} {status}: {reason}")
        self.bar.update(1)

    def refresh(self) -> None:
        self.bar.set_postfix_str(f"done {self.done} failed {self.failed} running {len(self.running)}")

    def close(self) -> None:
        self.bar.close()


def run_study(study: Study, root: str | Path = DEFAULT_ROOT, *, scheduler: str | None = None,
              reuse_packing: bool = True, after=after_run, progress: bool | None = None) -> StudyResult:
    """Run every run of the study not yet done, on the cluster of `study.cluster` (or `scheduler`).

    Finished runs are skipped; a failed run is recorded in its folder and the others go on; Ctrl-C
    or SIGTERM stops every LIGGGHTS of the study and raises StudyInterrupted once the summary is
    written. `after` is the post-processing of each run (`run_scene`'s `after`; None for none).
    """
    study_dir = study.directory(root).resolve()
    study_dir.mkdir(parents=True, exist_ok=True)
    todo = [r for r in study.runs if not _is_done(r, study_dir / r.id, after)]
    todo_ids = {r.id for r in todo}
    skipped = tuple(r.id for r in study.runs if r.id not in todo_ids)
    if not todo:
        return StudyResult(write_summary(study, root), (), skipped)
    schedule = _Schedule(todo, _packing_sources(study, study_dir), reuse_packing)
    bar = _Progress(study, len(todo), progress)
    previous_term = _raise_on_sigterm()
    try:
        with open_client(study.cluster, study.cluster.cores or study.cores_per_run, len(todo), scheduler,
                         study_dir / "jobs") as (client, cluster, n_workers):
            _drive(client, cluster, n_workers, study, study_dir, schedule, bar, after)
    except KeyboardInterrupt:
        bar.close()
        write_summary(study, root)
        raise StudyInterrupted(f"study {study.name} interrupted; its LIGGGHTS runs were stopped "
                               "(run it again to go on: finished runs are kept)") from None
    finally:
        bar.close()
        if threading.current_thread() is threading.main_thread():
            signal.signal(signal.SIGTERM, previous_term)
    return StudyResult(write_summary(study, root), tuple(r.id for r in todo), skipped)


def _drive(client, cluster, n_workers, study: Study, study_dir: Path, schedule: _Schedule,
           progress: _Progress, after) -> None:
    """Submit what the schedule allows, collect what ends, until nothing is left; on Ctrl-C, stop."""
    from distributed import wait

    token = uuid.uuid4().hex
    in_flight: dict = {}  # future -> Run
    batch = cluster is not None and study.cluster.kind != "local"
    client.subscribe_topic(f"embankment-study-{token}", progress.on_event)

    def submit():
        for run, packing in schedule.pop_ready():
            fut = client.submit(execute_run, run.id, run.scene, str(study_dir / run.id),
                                str(packing) if packing else None, token, after,
                                key=f"embankment-{run.id}-{token[:8]}", pure=False,
                                retries=study.cluster.retries, priority=0 if packing else 1)
            in_flight[fut] = run

    try:
        submit()
        last_scale = time.monotonic()
        while in_flight:
            try:
                done = wait(list(in_flight), timeout=1, return_when="FIRST_COMPLETED").done
            except TimeoutError:
                done = ()
            for fut in done:
                run = in_flight.pop(fut)
                status, reason = _outcome(fut, run, study_dir)
                progress.finished(run, status, reason)
                schedule.finished(run, study_dir / run.id / SETTLED_FILE if status == "done" else None)
            submit()
            progress.refresh()
            if batch and time.monotonic() - last_scale > 10:
                cluster.scale(jobs=n_workers)  # submits jobs anew for workers that retired or died
                last_scale = time.monotonic()
    except KeyboardInterrupt:
        _stop(client, token, in_flight, progress.started, schedule, study_dir)
        raise


def _outcome(fut, run: Run, study_dir: Path) -> tuple[str, str | None]:
    """Status and reason of a finished task; a task that raised (retries used up, worker lost)
    is recorded in its folder here, since no worker could."""
    if fut.status == "finished":
        result = fut.result()
        return result["status"], result["reason"]
    exc = fut.exception() if fut.status == "error" else None
    reason = f"{type(exc).__name__}: {exc}" if exc is not None else f"task {fut.status}"
    m = read_manifest(study_dir / run.id)
    if not m or m.get("status") in ("running", None):
        record_outcome(study_dir / run.id, run.scene, "failed", reason)
    return "failed", (m or {}).get("reason") or reason


def _stop(client, token: str, in_flight: dict, started: set[str], schedule: _Schedule, study_dir: Path) -> None:
    client.cancel(list(in_flight), force=True)
    schedule.cancel()
    with contextlib.suppress(Exception):
        client.run(stop_runs, token, on_error="ignore")
    for run in in_flight.values():
        m = read_manifest(study_dir / run.id)
        # stopped runs end as `running` (their worker died) or `failed` (LIGGGHTS killed)
        if m is not None and (m.get("status") == "running" or (run.id in started and m.get("status") != "done")):
            record_outcome(study_dir / run.id, run.scene, "interrupted", "study interrupted")


def _raise_on_sigterm():
    """SIGTERM (e.g. scancel of a study driven from a batch job) stops the study like Ctrl-C."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def on_term(signum, frame):
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, on_term)


# ---------------------------------------------------------------------------------- the summary

# manifest entries copied into the summary, after the run id and the override columns
MANIFEST_COLUMNS = ("status", "reason", "post_error", "wall_s", "particle_steps_per_s", "grains", "started", "ended")
NUMERIC_COLUMNS = ("wall_s", "particle_steps_per_s", "grains")


def summary_table(study: Study, root: str | Path = DEFAULT_ROOT):
    """One row per run, from the run folders' manifests: `run_id`, each override as a column
    (dotted key), status, reason, post-processing error, wall time, particle-steps/s, grains,
    start and end, `packing_reused`, `packing_key`, the overrides as JSON, and the run's
    `metrics` as `metrics.<name>` columns. A run not started yet is `pending`."""
    import pandas as pd

    study_dir = study.directory(root)
    keys = list(dict.fromkeys(k for r in study.runs for k in r.overrides))
    rows = []
    for run in study.runs:
        m = read_manifest(study_dir / run.id) or {"status": "pending"}
        row = {"run_id": run.id, **{k: _cell(run.overrides.get(k)) for k in keys}}
        row.update({k: m.get(k) for k in MANIFEST_COLUMNS})
        row.update(packing_reused=bool(m.get("packing_source")), packing_key=run.packing_key,
                   overrides=json.dumps(run.overrides))
        row.update({f"metrics.{k}": _cell(v) for k, v in _flatten(m.get("metrics") or {}).items()})
        rows.append(row)
    df = pd.DataFrame(rows)
    df[list(NUMERIC_COLUMNS)] = df[list(NUMERIC_COLUMNS)].apply(pd.to_numeric, errors="coerce")
    for col in df.columns:  # one type per column, so that parquet and HDF5 take it
        if df[col].dtype == object:
            values = df[col].dropna()
            if not values.map(lambda v: isinstance(v, str)).all() and not values.map(_is_number).all():
                df[col] = df[col].map(lambda v: v if v is None or isinstance(v, str) else json.dumps(v))
    return df


def _cell(value):
    return json.dumps(value, sort_keys=True) if isinstance(value, (dict, list)) else value


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def write_summary(study: Study, root: str | Path = DEFAULT_ROOT):
    """Write study.csv, study.parquet and study.h5 in the study folder; return the table."""
    df = summary_table(study, root)
    study_dir = study.directory(root)
    study_dir.mkdir(parents=True, exist_ok=True)
    _atomic(study_dir / "study.csv", lambda p: df.to_csv(p, index=False))
    if importlib.util.find_spec("pyarrow") is not None:
        _atomic(study_dir / "study.parquet", lambda p: df.to_parquet(p, index=False))
    _atomic(study_dir / "study.h5", lambda p: _write_h5(df, p, study))
    return df


def _atomic(path: Path, write) -> None:
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    os.replace(tmp, path)


def _write_h5(df, path: Path, study: Study) -> None:
    """/runs/<column>: one dataset per column (numbers as numbers, the rest as UTF-8 strings)."""
    import h5py
    import numpy as np
    import pandas as pd

    with h5py.File(path, "w") as f:
        f.attrs.update(study=study.name, study_file=str(study.path), base=str(study.base), n_runs=len(df))
        g = f.create_group("runs")
        names = []
        for col in df.columns:
            name = col.replace("/", "_")
            s = df[col]
            if pd.api.types.is_bool_dtype(s) or pd.api.types.is_numeric_dtype(s):
                g.create_dataset(name, data=s.to_numpy())
            else:
                text = [v if isinstance(v, str) else "" if pd.isna(v) else str(v) for v in s]
                g.create_dataset(name, data=np.array(text, dtype=object), dtype=h5py.string_dtype())
            names.append(name)
        g.attrs["columns"] = names
