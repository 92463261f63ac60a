"""Running a study: which runs may start (the first of each packing, then the rest from its
pile), submitting them to Dask, collecting what ends, and stopping everything on Ctrl-C."""
from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .. import checkpoints
from ..derived import derive
from ..runfolder import SETTLED_FILE, read_manifest
from ..runner import done_for
from .cluster import machine_cores, open_client
from .spec import DEFAULT_ROOT, Study, StudyInterrupted, StudyRun
from .adopt import adopt_earlier_ids
from .results import is_recorded, read_record, record_path, update_records
from .table import write_summary
from .worker import execute_run, record_outcome, stop_runs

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


def _is_done(run: StudyRun, directory: Path, after) -> bool:
    """As `run_scene` sees it: done for this scene (or, until steady, stopped for it), and
    post-processed when there is post-processing."""
    m = read_manifest(directory)
    return done_for(m, run.scene) and (after is None or "metrics" in m)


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

    def __init__(self, todo: list[StudyRun], sources: dict[str, Path], reuse_packing: bool):
        self.ready: list[tuple[StudyRun, Path | None]] = []
        self.waiting: dict[str, list[StudyRun]] = {}
        self.leaders: dict[str, StudyRun] = {}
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

    def pop_ready(self, free_cores: int | None = None, busy: bool = False) -> list[tuple[StudyRun, Path | None]]:
        """The runs that may start, in order, as long as their MPI ranks fit in `free_cores` (None:
        no limit); a run larger than what is free waits, and the runs behind it too, so that it is
        not starved. A run larger than the machine starts when nothing else is `busy`."""
        free_cores = math.inf if free_cores is None else free_cores
        out = []
        while self.ready:
            np_ = self.ready[0][0].scene.numerics.np
            if np_ > free_cores and (busy or out):
                break
            out.append(self.ready.pop(0))
            free_cores -= np_
        return out

    def finished(self, run: StudyRun, settled: Path | None) -> None:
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

    def finished(self, run: StudyRun, status: str, reason: str | None) -> None:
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
              reuse_packing: bool = True, after=None, progress: bool | None = None,
              dashboard: str | None = None, runner=None) -> StudyResult:
    """Run every run of the study not yet done, on the cluster of `study.cluster` (or `scheduler`).

    Finished runs are skipped; a failed run is recorded in its folder and the others go on; Ctrl-C
    or SIGTERM stops every LIGGGHTS of the study and raises StudyInterrupted once the summary is
    written. `after` is the post-processing of each run (`run_scene`'s `after`; None for none).
    `dashboard`: serve the Dask dashboard of the cluster at that address (needs bokeh). `runner`
    runs one scene in its folder (default `run_scene`; `flows.steady.run_as_asked` honours
    `until_steady`).
    """
    study_dir = study.directory(root).resolve()
    study_dir.mkdir(parents=True, exist_ok=True)
    adopt_earlier_ids(study, root)
    todo = [r for r in study.runs if not _is_done(r, study_dir / r.id, after)
            and not is_recorded(r, read_record(record_path(study, r.id, root)))]
    todo_ids = {r.id for r in todo}
    skipped = tuple(r.id for r in study.runs if r.id not in todo_ids)
    if not todo:
        return StudyResult(write_summary(study, root), (), skipped)
    schedule = _Schedule(todo, _packing_sources(study, study_dir), reuse_packing)
    bar = _Progress(study, len(todo), progress)
    try:
        with _Interrupts() as interrupts, \
                open_client(study.cluster, study.cluster.cores or study.cores_per_run, len(todo), scheduler,
                            study_dir / "jobs", dashboard) as (client, cluster, n_workers):
            if dashboard:
                bar.bar.write(f"Dask dashboard: {client.dashboard_link}")
            _drive(client, cluster, n_workers, study, study_dir, schedule, bar, after, runner, interrupts)
    except KeyboardInterrupt:
        bar.close()
        write_summary(study, root)
        raise StudyInterrupted(f"study {study.name} interrupted; its LIGGGHTS runs were stopped "
                               "(run it again to go on: finished runs are kept)") from None
    finally:
        bar.close()
    return StudyResult(write_summary(study, root), tuple(r.id for r in todo), skipped)


def _drive(client, cluster, n_workers, study: Study, study_dir: Path, schedule: _Schedule,
           progress: _Progress, after, runner, interrupts: "_Interrupts") -> None:
    """Submit what the schedule allows, collect what ends, until nothing is left; on Ctrl-C, stop."""
    from distributed import wait

    token = uuid.uuid4().hex
    in_flight: dict = {}  # future -> StudyRun
    submitted: dict[str, _Submitted] = {}
    batch = cluster is not None and study.cluster.kind != "local"
    client.subscribe_topic(f"embankment-study-{token}", progress.on_event)

    def submit_run(run: StudyRun, packing: Path | None) -> None:
        before = submitted.get(run.id)
        fut = client.submit(execute_run, run.id, run.scene, str(study_dir / run.id),
                            str(packing) if packing else None, token, after, runner,
                            key=f"embankment-{run.id}-{token[:8]}" + (f"-{uuid.uuid4().hex[:6]}" if before else ""),
                            pure=False, retries=study.cluster.retries, priority=0 if packing else 1)
        in_flight[fut] = run
        m = read_manifest(study_dir / run.id) or {}
        unstarted = before.unstarted + 1 if before and m.get("started") == before.started else 0
        submitted[run.id] = _Submitted(packing, _last_checkpoint(study_dir / run.id), m.get("started"), unstarted)

    # a local cluster's runs share this machine's cores: no more MPI ranks at once than it has
    budget = machine_cores() if cluster is not None and not batch else None

    def submit():
        free = None if budget is None else budget - sum(r.scene.numerics.np for r in in_flight.values())
        for run, packing in schedule.pop_ready(free, busy=bool(in_flight)):
            submit_run(run, packing)

    try:
        submit()
        last_scale = time.monotonic()
        while in_flight:
            interrupts.check()
            try:
                done = wait(list(in_flight), timeout=1, return_when="FIRST_COMPLETED").done
            except TimeoutError:
                done = ()
            for fut in done:
                run = in_flight.pop(fut)
                if _goes_on_after_loss(fut, run, study_dir / run.id, submitted[run.id]):
                    progress.running.discard(run.id)
                    submit_run(run, submitted[run.id].packing)
                    continue
                status, reason = _outcome(fut, run, study_dir)
                progress.finished(run, status, reason)
                if status == "done":  # its result file now, should the study stop before the summary
                    update_records(study, study_dir.parent, runs=[run])
                schedule.finished(run, study_dir / run.id / SETTLED_FILE if status == "done" else None)
            submit()
            progress.refresh()
            if batch and time.monotonic() - last_scale > 10:
                cluster.scale(jobs=n_workers)  # submits jobs anew for workers that retired or died
                last_scale = time.monotonic()
    except KeyboardInterrupt:
        _stop(client, token, in_flight, progress.started, schedule, study_dir)
        raise


@dataclass(frozen=True)
class _Submitted:
    """A run's task as submitted: its packing, its folder's last checkpoint step and the start of
    its last attempt then, and how many submissions before it were lost before they started."""

    packing: Path | None
    checkpoint: int
    started: str | None
    unstarted: int


UNSTARTED_LOSSES = 5  # a run lost this often in a row before it started fails (workers die on it)


def _last_checkpoint(directory: Path) -> int:
    steps = checkpoints.kept(directory)
    return steps[-1] if steps else -1


def _goes_on_after_loss(fut, run: StudyRun, directory: Path, sub: _Submitted) -> bool:
    """Whether a task whose workers were lost more often than `retries` allows (KilledWorker) is
    submitted again: when its run wrote a checkpoint meanwhile (as a run longer than a few batch
    walltimes does), or never started (it waited on a worker that died running another run)."""
    from distributed import KilledWorker

    if fut.status != "error" or not isinstance(fut.exception(), KilledWorker):
        return False
    m = read_manifest(directory) or {}
    if m.get("started") == sub.started:
        return sub.unstarted < UNSTARTED_LOSSES
    step = _last_checkpoint(directory)
    if step <= sub.checkpoint:
        return False
    if m.get("status") == "running":
        cycle = step // checkpoints.steps_per_cycle(derive(run.scene))
        record_outcome(directory, run.scene, "interrupted", "its worker was lost (e.g. its batch job reached "
                       f"its walltime); submitted again, to go on from its checkpoint of cycle {cycle}")
    return True


def _outcome(fut, run: StudyRun, study_dir: Path) -> tuple[str, str | None]:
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


class _Interrupts:
    """Ctrl-C and SIGTERM (e.g. scancel of a study driven from a batch job) stop the study: each
    raises KeyboardInterrupt wherever the main thread is, and is remembered, so that one raised
    inside a finaliser or a callback (where Python reports it and goes on) is raised again by the
    study's loop within a second. SIGINT stays ignored where the study's parent ignored it."""

    def __enter__(self):
        self.received = threading.Event()
        self.previous = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                if not (sig == signal.SIGINT and signal.getsignal(sig) == signal.SIG_IGN):
                    self.previous[sig] = signal.signal(sig, self._raise)
        return self

    def _raise(self, signum, frame):
        self.received.set()
        raise KeyboardInterrupt

    def check(self) -> None:
        if self.received.is_set():
            raise KeyboardInterrupt

    def __exit__(self, *exc):
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)
