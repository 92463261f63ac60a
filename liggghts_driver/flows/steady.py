"""Run a scene until its free-surface slope and its peak push force are steady
(`bulldozer.until_steady`), `bulldozer.cycles` being the upper bound.

The run goes in legs of `steady_check_cycles`: each leg extends the run folder from its last
checkpoint (`run_scene` does), then `measure` ingests and analyses it and applies
`analysis.physics.transient.run_steady` to the slope after each cycle and to the peak push force of
each cycle over the last `steady_window_cycles`. The run stops at the first check where both are
steady, or at the upper bound; the manifest's `until_steady` records every check, the window and
why it stopped. The scene recorded in the folder holds the cycles actually run.
"""
from __future__ import annotations

import math
from pathlib import Path

from analysis.compute import analyze
from analysis.io.store import read_analysis
from analysis.physics.transient import peak_force_per_cycle, run_steady, slope_per_cycle

from .. import checkpoints
from ..runfolder import read_manifest, write_manifest
from ..runner import run_scene
from ..scene import scene_from_dict
from .postprocess import after_run, ingest_folder

BAND_SD = 2.0  # band of run_steady in the run's own scatter about its trend (one run, not an ensemble)
# and at least these: a change below them over the window counts as steady
SLOPE_TOLERANCE_DEG = 1.0
FORCE_TOLERANCE_REL = 0.1  # of the window's mean peak force


def with_cycles(scene, cycles: int):
    data = scene.to_dict()
    data["bulldozer"]["cycles"] = cycles
    return scene_from_dict(data)


def watched(stored: dict) -> dict:
    """The per-cycle series the rule watches, from a run's stored analysis (`read_analysis`):
    the slope after each cycle (deg) and each cycle's peak push force (N), without gaps."""
    return {"slope_deg": slope_per_cycle(stored["surface"]["series"]).dropna(),
            "P_max_N": peak_force_per_cycle(stored["force"]).dropna()}


def tolerance(name: str, s, window: int) -> float:
    """The least change over the window the rule counts as motion for the series `name` of
    `watched`: SLOPE_TOLERANCE_DEG, or FORCE_TOLERANCE_REL of the window's mean force."""
    return SLOPE_TOLERANCE_DEG if name == "slope_deg" else FORCE_TOLERANCE_REL * abs(float(s.iloc[-window:].mean()))


def measure(directory: Path, window: int) -> dict:
    """Both series of the run folder and whether each is steady over the last `window` cycles."""
    h5 = ingest_folder(directory)
    analyze(h5)
    out = {}
    for name, s in watched(read_analysis(h5)).items():
        if len(s) < window:
            out[name] = {"steady": False, "why": f"{len(s)} cycles measured, fewer than the window"}
            continue
        verdict = run_steady(s, window, band_sd=BAND_SD, tolerance=tolerance(name, s, window))
        verdict["window"] = list(verdict["window"])  # as JSON holds it
        out[name] = {k: (None if isinstance(v, float) and not math.isfinite(v) else float(v) if isinstance(v, float) else v)
                     for k, v in verdict.items()}
    return out


def _legs(scene, done: int) -> list[int]:
    b = scene.bulldozer
    every = b.steady_check_cycles or checkpoints.every_cycles(scene)
    first = max(every, b.window_cycles + 1, b.min_cycles or 0)
    ends = list(range(first, b.cycles, every)) + [b.cycles]
    return [c for c in ends if c > done]


def run_as_asked(scene, directory, **options) -> dict:
    """`run_until_steady` for a scene that asks for it, `run_scene` otherwise (a study's runner)."""
    if scene.bulldozer.until_steady:
        return run_until_steady(scene, directory, **options)
    return run_scene(scene, directory, **options)


def run_until_steady(scene, directory: str | Path, *, force: bool = False, from_scratch: bool = False,
                     progress: bool | None = None, after=after_run, check=measure, **run_options) -> dict:
    """Run `scene` in legs until both series are steady or `bulldozer.cycles` are done; return the
    manifest. `check(directory, window)` says per series whether it is steady (`measure`);
    `run_options` (`packing`, `profile`, `np`) go to every `run_scene`."""
    directory = Path(directory)
    b = scene.bulldozer
    window = b.window_cycles
    old = None if (force or from_scratch) else read_manifest(directory)
    record = (old or {}).get("until_steady") or {}
    if old and record and old.get("status") == "done" and checkpoints.stopped_as_asked(record, b):
        return old if after is None or "metrics" in old else run_scene(with_cycles(scene, old["scene"]["bulldozer"]["cycles"]),
                                                                       directory, progress=progress, after=after,
                                                                       **run_options)
    done = (old or {}).get("scene", {}).get("bulldozer", {}).get("cycles", 0) if old else 0
    if old and old.get("status") != "done":
        done = 0  # the unfinished leg is resumed: its own end is the next leg's
        legs = [c for c in _legs(scene, 0) if c >= old["scene"]["bulldozer"]["cycles"]] or _legs(scene, 0)
    else:
        legs = _legs(scene, done)
    checks = list(record.get("checks", [])) if old else []
    first = True
    manifest = old
    for end in legs:
        manifest = run_scene(with_cycles(scene, end), directory, force=force and first,
                             from_scratch=from_scratch and first, progress=progress, **run_options)
        first = False
        verdict = check(directory, window)
        steady = all(v["steady"] for v in verdict.values())
        checks.append({"cycles": end, "steady": steady, **verdict})
        stopped = "steady" if steady else ("upper bound" if end >= b.cycles else None)
        manifest["until_steady"] = {"max_cycles": b.cycles, "min_cycles": b.min_cycles, "window_cycles": window, "band_sd": BAND_SD,
                                    "slope_tolerance_deg": SLOPE_TOLERANCE_DEG, "force_tolerance_rel": FORCE_TOLERANCE_REL,
                                    "checks": checks, "steady": steady, "stopped": stopped,
                                    "window": verdict.get("slope_deg", {}).get("window") if steady else None}
        write_manifest(directory, manifest)
        if stopped:
            break
    return run_scene(with_cycles(scene, manifest["scene"]["bulldozer"]["cycles"]), directory, progress=progress,
                     after=after, **run_options) if after is not None else manifest
