"""The worker side of a study: one run through `run_scene` inside a Dask task, LIGGGHTS tied to
the worker's life, and the stop of a study's runs on every worker."""
from __future__ import annotations

import asyncio
import contextlib
import os
import shutil
import signal
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from ..errors import EmbankmentError, LiggghtsFailed, PostProcessError, RunInterrupted
from ..runfolder import MANIFEST, PID_FILE, is_locked, read_manifest, write_json_atomic
from ..runner import Profile, packing_key, run_scene, scene_hash
from ..scene import Scene

FOLDER_WAIT_S = 120.0  # Dask closes a retiring worker within its close timeouts (30 s each)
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


def execute_run(run_id: str, scene: Scene, directory: str, packing: str | None, token: str, after=None,
                runner=None) -> dict:
    """The task: one run through `runner` (default `run_scene`; `flows.steady.run_as_asked` for
    until_steady) in its folder. LIGGGHTS failures are results, not errors, so that Dask retries
    only what is worth retrying (a lost worker, an unexpected exception)."""
    directory = Path(directory)
    _event(token, {"run": run_id, "state": "started"})
    try:
        # before this worker claims the folder: its pid file may name the earlier attempt's LIGGGHTS
        _wait_for_folder(directory, token)
        with _LOCK:
            _ACTIVE.setdefault(token, set()).add(str(directory))
        manifest = (runner or run_scene)(scene, directory, progress=False, after=after, packing=packing,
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


def _wait_for_folder(directory: Path, token: str, limit_s: float = FOLDER_WAIT_S) -> None:
    """A task taken from a retiring worker (its `--lifetime` reached) starts elsewhere at once, while
    the earlier attempt's LIGGGHTS runs on until Dask closes that worker: wait for the run folder's
    lock, for `limit_s` at most (`run_scene` then says who holds it), or until the study stops."""
    t0 = time.monotonic()
    while is_locked(directory) and token not in _STOPPED and time.monotonic() - t0 < limit_s:
        time.sleep(0.5)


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
                pid = int((Path(directory) / PID_FILE).read_text())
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
