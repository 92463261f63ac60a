"""Run a scene with Debian's LIGGGHTS: write_input -> execute -> read_results, in a run folder.

The run folder's files are named in `runfolder`; `manifest.json` is the record of what ran, how
it ended and what it cost.
"""
from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import time
from datetime import datetime, timezone
from pathlib import Path

from . import checkpoints, deck, provenance
from .derived import Derived, derive
from .errors import (EmbankmentError, LiggghtsFailed, LiggghtsNotFound, PostProcessError, RunFolderBusy,
                     RunInterrupted, UsageError)
from .progress import LogWatcher
from .scene import stated_of
from .runfolder import (DECK_FILE, FILL_FILE, FORCE_FILE, LOG_FILE, MANIFEST, PACKING_FILE, PID_FILE,
                        SCENE_FILE, SCREEN_FILE, SETTLED_FILE, WALL_STL, atomic_path, forced_restart_files,
                        hdf5_path, output_files, pid_alive, read_manifest, remove_stale_temporaries,
                        run_lock, strobe_file, write_json_atomic, write_manifest_last_resort,
                        write_text_atomic)

OVERLAP_WARN = 0.01  # of the mean diameter
INSTALL_HINT = ("install Debian's LIGGGHTS and Open MPI: "
                "sudo apt-get install liggghts openmpi-bin (or run `make setup`)")


@dataclasses.dataclass(frozen=True)
class Profile:
    """How LIGGGHTS is launched; from EMBANKMENT_LIGGGHTS / EMBANKMENT_MPIRUN or the defaults."""

    liggghts: str = os.environ.get("EMBANKMENT_LIGGGHTS", "liggghts")
    mpirun: str = os.environ.get("EMBANKMENT_MPIRUN", "mpirun")

    def command(self, np: int) -> list[str]:
        exe = shutil.which(self.liggghts)
        if exe is None:
            raise LiggghtsNotFound(f"'{self.liggghts}' is not on PATH: {INSTALL_HINT}")
        # line-buffered stdout, or an `ERROR on proc N` line can be lost
        cmd = ["stdbuf", "-oL", exe, "-in", DECK_FILE, "-log", LOG_FILE]
        if np > 1:
            mpi = shutil.which(self.mpirun)
            if mpi is None:
                raise LiggghtsNotFound(f"'{self.mpirun}' is not on PATH (needed for np = {np}): {INSTALL_HINT}")
            cmd = [mpi, "-np", str(np)] + cmd
        return cmd


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def scene_hash(scene) -> str:
    """sha256 of what the scene states (`Scene.stated`): options added later with a default do not
    change it, so run folders and result files keep their names across versions."""
    text = json.dumps(scene.stated(), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def same_scene(manifest: dict, scene) -> bool:
    """Whether a run folder's manifest was written for this scene: by its hash, or, for a folder
    of an earlier version (whose hash covered every field), by what its recorded scene states."""
    return manifest.get("scene_sha256") == scene_hash(scene) or stated_of(manifest.get("scene")) == scene.stated()


def done_for(manifest: dict | None, scene) -> bool:
    """Whether a run folder's manifest is a finished run of this scene: the same scene, or, until
    steady, a stop the scene asks for (its cycles those run)."""
    return bool(manifest) and manifest.get("status") == "done" and (
        checkpoints.stopped_as_asked(manifest.get("until_steady"), scene.bulldozer) or same_scene(manifest, scene))


def packing_key(scene) -> str:
    """Hash of what the filled and settled pile depends on: runs with the same key can share it."""
    d = scene.stated()
    numerics = {k: v for k, v in d.get("numerics", {}).items() if k in ("rayleigh_fraction", "timestep_s", "settle_s")}
    part = {k: d.get(k, {}) for k in ("geometry", "grains", "material", "model")} | {"numerics": numerics}
    return hashlib.sha256(json.dumps(part, sort_keys=True).encode()).hexdigest()[:16]


def write_input(scene, directory: Path, d: Derived | None = None, packing: Path | None = None,
                resume: checkpoints.Plan | None = None) -> str:
    """Write the deck and its inputs into the run folder; return the deck's sha256.

    With `packing` (a settled pile written by an earlier run), the deck starts from a copy of it.
    """
    directory.mkdir(parents=True, exist_ok=True)
    d = d or derive(scene)
    if packing is not None:
        with atomic_path(directory / PACKING_FILE) as tmp:
            shutil.copyfile(packing, tmp)
    text = deck.render_deck(scene, d, packing=packing is not None, resume=resume, directory=directory)
    write_text_atomic(directory / DECK_FILE, text)
    write_text_atomic(directory / WALL_STL, deck.wall_stl(scene, d))
    write_text_atomic(directory / FILL_FILE, deck.fill_data(scene, d))
    write_json_atomic(directory / SCENE_FILE, scene.to_dict())
    return hashlib.sha256(text.encode()).hexdigest()


def _error_line(*paths: Path) -> str | None:
    for path in paths:
        try:
            text = path.read_text(errors="replace")
        except OSError:
            continue
        for line in text.splitlines():
            if line.startswith("ERROR"):
                return line.strip()
    return None


# what an ERROR line of this LIGGGHTS build means where its own words mislead
ERROR_MEANINGS = (
    ("ERROR: Lost atoms", "a grain left the box through a wall, the floor or the top (this build prints the "
                          "current count twice), squeezed through under a large force: a stiffer material "
                          "(a smaller [numerics] max_overlap) holds that; if the log's largest overlap "
                          "(maxdelta) grew to a good part of a diameter at a small wall force, stiffness "
                          "does not help (a lower contact or rolling friction does)"),
)


def explained(line: str) -> str:
    """An ERROR line with what it means where LIGGGHTS's own words are misleading."""
    return next((f"{line}: {meaning}" for start, meaning in ERROR_MEANINGS if line.startswith(start)), line)


def execute(directory: Path, np: int = 1, profile: Profile | None = None, total_steps: int | None = None,
            steps_per_cycle: int | None = None, progress: bool | None = None) -> LogWatcher:
    """Run LIGGGHTS in the run folder, streaming its screen output to screen.txt and a progress bar.

    Ctrl-C or SIGTERM stops LIGGGHTS and its children (its own process group) and raises
    RunInterrupted; a bad exit raises LiggghtsFailed quoting the ERROR line.
    """
    profile = profile or Profile()
    cmd = _dies_with_driver(profile.command(np), np)
    env = dict(os.environ, OMPI_ALLOW_RUN_AS_ROOT="1", OMPI_ALLOW_RUN_AS_ROOT_CONFIRM="1")
    watcher = LogWatcher(total_steps=total_steps, steps_per_cycle=steps_per_cycle, enabled=progress)
    screen = directory / SCREEN_FILE
    previous_term = signal.getsignal(signal.SIGTERM)

    def on_term(signum, frame):
        raise KeyboardInterrupt

    with open(screen, "w", errors="replace") as out:
        proc = subprocess.Popen(cmd, cwd=directory, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                env=env, start_new_session=True, text=True, errors="replace", bufsize=1)
        if threading_is_main():
            signal.signal(signal.SIGTERM, on_term)
        try:
            (directory / PID_FILE).write_text(str(proc.pid))
            for line in proc.stdout:
                out.write(line)
                watcher.feed(line)
            returncode = proc.wait()
        except KeyboardInterrupt:
            _kill_group(proc)
            raise RunInterrupted(f"run in {directory} interrupted; LIGGGHTS stopped") from None
        except BaseException:  # e.g. screen.txt on a full disk: LIGGGHTS must not run on unwatched
            _kill_group(proc)
            raise
        finally:
            if threading_is_main():
                signal.signal(signal.SIGTERM, previous_term)
            watcher.close()
            (directory / PID_FILE).unlink(missing_ok=True)
    log = directory / LOG_FILE
    if returncode != 0:
        err = _error_line(screen, log)
        if returncode < 0:
            reason = f"LIGGGHTS was killed by signal {-returncode} ({signal.Signals(-returncode).name})"
        elif err:
            reason = explained(err)
        else:
            reason = f"LIGGGHTS exited with status {returncode} and no ERROR line"
        raise LiggghtsFailed(reason, log if log.exists() else screen, returncode)
    return watcher


def _dies_with_driver(cmd: list[str], np: int) -> list[str]:
    """LIGGGHTS (or mpirun, which passes SIGTERM on to its ranks) gets a parent-death signal, so
    it does not outlive a driver killed with SIGKILL. SIGKILL for LIGGGHTS itself: it takes SIGTERM
    as "write a restart file and stop"."""
    setpriv = shutil.which("setpriv")
    if setpriv is None or Path(cmd[0]).name == "setpriv":
        return cmd
    return [setpriv, "--pdeathsig", "KILL" if np == 1 else "TERM", *cmd]


def threading_is_main() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


def _kill_group(proc: subprocess.Popen) -> None:
    for sig, wait in ((signal.SIGINT, 3), (signal.SIGTERM, 3), (signal.SIGKILL, 5)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(wait)
            return
        except subprocess.TimeoutExpired:
            continue


def _count_frames(path: Path) -> int:
    if not path.exists():
        return 0
    n = 0
    with open(path, "rb") as f:
        while chunk := f.read(1 << 24):
            n += chunk.count(b"ITEM: TIMESTEP")
    return n


def read_results(directory: Path, watcher: LogWatcher, d: Derived, scene, packing: bool = False) -> dict:
    """Check what LIGGGHTS wrote: grain counts (LIGGGHTS can lose atoms and still exit 0), frames."""
    stages = watcher.markers
    log = directory / LOG_FILE
    if "done" not in stages:
        raise LiggghtsFailed("LIGGGHTS exited 0 but the deck did not reach its end", log)
    settled, final = stages.get("settled", {}).get("grains"), stages["done"].get("grains")
    fill = d.lattice_nx * d.lattice_nz
    first = watcher.min_atoms.get("settle")
    if not packing and first is not None and first < fill:
        raise LiggghtsFailed(f"atoms were lost while settling: {first} of {fill} left", log)
    if not final or final != settled:
        raise LiggghtsFailed(f"atoms were lost: {final} grains at the end of {settled} settled "
                             "(a timestep too large makes grains vanish without an error)", log)
    strobe = directory / strobe_file(scene.output.dump_format)
    if scene.output.dump_format == "text":
        frames = _count_frames(strobe)
        if frames != d.n_frames:
            raise LiggghtsFailed(f"{strobe.name} holds {frames} frames, {d.n_frames} expected", log)
    overlap = max(watcher.max_overlap_m.values(), default=float("nan"))
    rel = overlap / scene.grains.diameter_m
    limit = scene.numerics.max_overlap or OVERLAP_WARN
    warnings = list(watcher.warnings)
    if rel > limit:
        warnings.append(f"largest grain overlap {100 * rel:.2f}% of the diameter exceeds {100 * limit:.2g}%: "
                        "the grains are too soft for this load (raise youngs_modulus_pa)")
    cyclic = watcher.max_overlap_m.get("cycles", float("nan")) / scene.grains.diameter_m
    turned = {"turned_grains": stages["done"]["turned"]} if "turned" in stages["done"] else {}
    return {"grains": final, **turned, "frames": d.n_frames, "max_overlap_m": overlap, "max_overlap_rel": round(rel, 6),
            "max_overlap_limit_rel": limit,
            "overlap_cycles": {"predicted_rel": round(d.predicted_max_overlap_rel, 6), "measured_rel": round(cyclic, 6),
                               "youngs_modulus_pa": d.youngs_modulus_pa, "youngs_modulus_source": d.youngs_modulus_source},
            "max_overlap_by_stage_m": watcher.max_overlap_m, "max_kinetic_energy_by_stage_j": watcher.max_kinetic_j,
            "warnings": warnings}


def liggghts_version(directory: Path) -> str | None:
    try:
        with open(directory / SCREEN_FILE, errors="replace") as f:
            first = f.readline().strip()
    except OSError:
        return None
    m = re.match(r"LIGGGHTS \((.*)\)", first)
    return m.group(1) if m else first or None


def _previous_attempts(manifest: dict | None) -> list[dict]:
    if not manifest:
        return []
    keep = {k: manifest.get(k) for k in ("status", "reason", "started", "ended", "wall_s", "resumed_from_cycle",
                                         "extended_from_cycle")}
    if keep["status"] == "running":  # read under the lock: its driver is gone
        keep.update(status="interrupted", reason=f"its driver (pid {manifest.get('driver_pid')} on "
                    f"{manifest.get('host')}) ended without recording how the run ended")
    return manifest.get("previous_attempts", []) + [keep]


def _holding_folder_lock(run):
    """Around `run_scene`: the run folder's lock for the whole run; SIGTERM as Ctrl-C; a manifest
    marked `failed` or `interrupted` for any failure; forced restart files removed; provenance
    and the output files' sha256 added to a finished run's manifest."""

    @functools.wraps(run)
    def locked(scene, directory, *args, **kwargs):
        directory = Path(directory)
        if directory.exists() and not directory.is_dir():
            raise UsageError(f"{directory} is a file, not a run folder: give --out a folder")
        with run_lock(directory), _sigterm_as_interrupt():
            _refuse_live_liggghts(directory)
            remove_stale_temporaries(directory)
            try:
                manifest = run(scene, directory, *args, **kwargs)
            except BaseException as exc:
                if isinstance(exc, OSError) and exc.filename is None:
                    exc.filename = str(directory)  # e.g. screen.txt on a full disk: say where
                _mark_unfinished(directory, exc)
                raise
            finally:
                remove_forced_restarts(directory)
            if manifest.get("driver_pid") == os.getpid() and "provenance" not in manifest:
                manifest = _record_provenance(directory, manifest)
            if "refused" in manifest:  # this attempt went through: an earlier refusal no longer stands
                manifest = {k: v for k, v in manifest.items() if k != "refused"}
                write_json_atomic(directory / MANIFEST, manifest)
            return manifest

    return locked


@contextlib.contextmanager
def _sigterm_as_interrupt():
    if not threading_is_main():
        yield
        return

    def on_term(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _refuse_live_liggghts(directory: Path) -> None:
    """A LIGGGHTS left running by a driver that died (no parent-death signal) still writes here."""
    try:
        pid = int((directory / PID_FILE).read_text().strip())
        cmdline = Path(f"/proc/{pid}/cmdline").read_bytes()
    except (OSError, ValueError):
        return
    if pid_alive(pid) and b"liggghts" in cmdline:
        raise RunFolderBusy(f"LIGGGHTS of an earlier run (pid {pid}) still runs in {directory}: "
                            f"stop it (kill {pid}) before running there again")


def _mark_unfinished(directory: Path, exc: BaseException) -> None:
    """A manifest this driver left `running` becomes `interrupted` or `failed`, with the reason.
    A run refused before it started (it cannot resume, a different finished scene holds the folder)
    leaves the earlier attempt's manifest as it was, with `refused` (its reason and when) added."""
    manifest = read_manifest(directory)
    if not manifest:
        return
    if manifest.get("status") != "running" or manifest.get("driver_pid") != os.getpid():
        if isinstance(exc, EmbankmentError):
            manifest["refused"] = {"reason": str(exc), "at": _now()}
            write_manifest_last_resort(directory, manifest)
        return
    stopped = isinstance(exc, (KeyboardInterrupt, RunInterrupted))
    manifest.update(status="interrupted" if stopped else "failed", ended=_now(),
                    reason=str(exc) or type(exc).__name__,
                    provenance=provenance.collect(liggghts_version(directory)))
    write_manifest_last_resort(directory, manifest)


def remove_forced_restarts(directory: Path) -> list[Path]:
    """LIGGGHTS writes `restart_forced_liggghts_*.data` when it is stopped by a signal; they are
    not checkpoints of this driver, so they go."""
    removed = forced_restart_files(directory)
    for path in removed:
        path.unlink(missing_ok=True)
    return removed


def _record_provenance(directory: Path, manifest: dict) -> dict:
    names = [*manifest.get("files", {}).values()]
    if hdf5_path(directory).is_file():
        names.append(hdf5_path(directory).name)
    manifest["provenance"] = provenance.collect(manifest.get("liggghts_version"))
    manifest["file_sha256"] = provenance.file_hashes(directory, names)
    write_json_atomic(directory / MANIFEST, manifest)
    return manifest


@_holding_folder_lock
def run_scene(scene, directory: str | Path, *, np: int | None = None, force: bool = False,
              profile: Profile | None = None, progress: bool | None = None, after=None,
              packing: str | Path | None = None, from_scratch: bool = False) -> dict:
    """Run one scene in `directory`; return its manifest.

    A run folder whose manifest says `done` for the same scene is left as it is unless `force`;
    a failed or interrupted one is started again. `after(directory, manifest)` runs once the
    LIGGGHTS run is done (ingest, analysis) and may return entries to add to the manifest.
    `packing`: the `settled.data` of a finished run with the same `packing_key`, to start from
    instead of filling and settling again. An unfinished run resumes from its last checkpoint and
    a finished one asked for more cycles is extended (`checkpoints.plan_run`) unless `from_scratch`.
    """
    directory = Path(directory)
    d = derive(scene)
    np = np or scene.numerics.np
    shash = scene_hash(scene)
    old = read_manifest(directory)
    plan = checkpoints.plan_run(scene, d, directory, old, from_scratch=from_scratch or force)
    if old and not force and plan.mode != "extend":
        if not same_scene(old, scene) and old.get("status") == "done":
            raise EmbankmentError(f"{directory} holds a finished run of a different scene: "
                                  "use --force to replace it, or another --out")
        if old.get("status") == "done":
            # a finished run whose post-processing is missing or failed gets only that redone
            return old if after is None or "metrics" in old else _post_process(directory, old, after)
        # a `running` manifest read under the folder's lock is stale: its driver is gone
    profile = profile or Profile()
    cmd = profile.command(np)  # fails early when the binary is missing
    if plan.goes_on:
        checkpoints.prepare(directory, scene, plan)
    else:
        checkpoints.clear(directory)
        for name in (strobe_file(scene.output.dump_format), FORCE_FILE, LOG_FILE, SCREEN_FILE, SETTLED_FILE,
                     PACKING_FILE):
            (directory / name).unlink(missing_ok=True)
    packing = Path(packing) if packing is not None else None
    if packing is not None and not packing.is_file():
        raise EmbankmentError(f"packing file {packing} does not exist")
    deck_hash = write_input(scene, directory, d, packing, resume=plan)
    manifest = {
        "name": scene.name, "status": "running", "scene": scene.to_dict(), "scene_sha256": shash,
        "derived": d.to_dict(), "deck_sha256": deck_hash, "files": output_files(scene),
        "command": shlex.join(cmd), "np": np, "host": socket.gethostname(), "driver_pid": os.getpid(),
        "started": _now(), "ended": None, "wall_s": None, "liggghts_version": None,
        "previous_attempts": _previous_attempts(old), "packing_key": packing_key(scene),
        "packing_source": str(packing) if packing is not None else None,
        "resumed_from_cycle": plan.cycle if plan.mode == "resume" else None,
        "extended_from_cycle": plan.cycle if plan.mode == "extend" else None,
        "checkpoints": checkpoints.record(directory, d),
    }
    steady = (old or {}).get("until_steady")
    if plan.goes_on and steady and not steady.get("stopped"):
        manifest["until_steady"] = steady  # the checks of the legs before this one, kept should it be interrupted
    write_json_atomic(directory / MANIFEST, manifest)
    t0 = time.perf_counter()
    total = (d.cycle_steps - plan.step if plan.goes_on else
             (0 if packing else 2 * d.settle_steps) + (d.settle_steps if scene.lid else 0) + d.cycle_steps)

    def finish(status, **extra):
        manifest.update(status=status, ended=_now(), wall_s=round(time.perf_counter() - t0, 3),
                        liggghts_version=liggghts_version(directory),
                        checkpoints=checkpoints.after_attempt(directory, scene, d),
                        **extra)
        write_json_atomic(directory / MANIFEST, manifest)

    try:
        watcher = execute(directory, np, profile, total_steps=total,
                          steps_per_cycle=2 * d.steps_per_half_cycle, progress=progress)
        results = read_results(directory, watcher, d, scene, packing=packing is not None)
    except RunInterrupted as e:
        finish("interrupted", reason=str(e))
        raise
    except LiggghtsFailed as e:
        finish("failed", reason=e.reason, log=str(e.log_path) if e.log_path else None)
        raise
    wall = time.perf_counter() - t0
    manifest.update(results, particle_steps=watcher.particle_steps,
                    particle_steps_per_s=round(watcher.particle_steps / wall, 1),
                    liggghts_loop_s=round(watcher.loop_seconds, 3),
                    liggghts_loop_s_by_stage={k: round(v, 3) for k, v in watcher.loop_seconds_by_stage.items()})
    finish("done")
    return _post_process(directory, manifest, after)


def _post_process(directory: Path, manifest: dict, after) -> dict:
    if after is None:
        return manifest
    manifest.pop("post_error", None)
    try:
        manifest.update(after(directory, manifest) or {})
    except Exception as e:
        manifest["post_error"] = f"{type(e).__name__}: {e}"
        write_json_atomic(directory / MANIFEST, manifest)
        raise PostProcessError(f"the run in {directory} is done, but its post-processing failed: {e}") from e
    write_json_atomic(directory / MANIFEST, manifest)
    return manifest

