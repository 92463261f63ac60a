"""How far a running run has got, from its screen output and manifest: cycles done and an ETA."""
from __future__ import annotations

import time
from datetime import datetime
from pathlib import Path

from ..progress import LogWatcher
from ..runfolder import SCREEN_FILE


def run_progress(directory: str | Path, manifest: dict, now: float | None = None) -> dict:
    """`cycles_done` (float, from the last thermo line of the cyclic stage; 0 before it) and
    `eta_s`: the steps left over the steps this attempt has run per second of its wall time
    (None before the first thermo line). For a run whose manifest says `running`."""
    derived = manifest.get("derived") or {}
    spc = 2 * derived.get("steps_per_half_cycle", 0)
    cycle_steps = derived.get("cycle_steps", 0)
    watcher = LogWatcher(enabled=False)
    try:
        with open(Path(directory) / SCREEN_FILE, errors="replace") as screen:
            for line in screen:
                watcher.feed(line)
    except OSError:
        pass
    watcher.close()
    stage, stage_steps, step, done = watcher.stage, watcher.stage_steps, watcher.last_step, watcher.steps_run
    in_cycles = stage == "cycles" and step is not None
    cycles_done = step / spc if in_cycles and spc else 0.0
    if in_cycles:
        left = cycle_steps - step
    else:
        start = (manifest.get("resumed_from_cycle") or manifest.get("extended_from_cycle") or 0) * spc
        left = cycle_steps - start + (max(stage_steps - done, 0) if stage else 0)
    eta = None
    started = manifest.get("started")
    if started and done > 0:
        elapsed = (now if now is not None else time.time()) - datetime.fromisoformat(started).timestamp()
        eta = round(max(left, 0) * elapsed / done, 1) if elapsed > 0 else None
    return {"cycles_done": round(cycles_done, 2), "eta_s": eta}
