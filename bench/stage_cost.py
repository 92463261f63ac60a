"""Where a run's time goes: LIGGGHTS' loop seconds by stage (fill, settle, settle2, lid, cycles) of
finished run folders, read back from their screen output with the driver's own `LogWatcher` (so it
works on folders run before the manifest split its loop time by stage), as core-seconds (loop
seconds times the ranks) per folder group: the median over its folders, and each stage's share.

    PYTHONPATH=. .venv/bin/python bench/stage_cost.py runs/campaign-calibration/strong 'runs/campaign/*rolling_friction=0.3*'

Each argument is a folder of run folders or a glob of run folders; each is one row of the table.
"""
from __future__ import annotations

import argparse
import glob
import statistics
from pathlib import Path

from liggghts_driver.progress import LogWatcher
from liggghts_driver.runfolder import SCREEN_FILE, read_manifest

STAGES = ("setup", "fill", "settle", "settle2", "lid", "cycles")


def stage_core_s(folder: Path) -> dict | None:
    """{stage: core-seconds} of a finished run folder's last attempt, with its cycles run; None
    where it is not done or has no screen output."""
    manifest = read_manifest(folder) or {}
    screen = folder / SCREEN_FILE
    if manifest.get("status") != "done" or not screen.is_file():
        return None
    watcher = LogWatcher(enabled=False)
    with open(screen, errors="replace") as f:
        for line in f:
            watcher.feed(line)
    watcher.close()
    ranks = manifest.get("np") or 1
    out = {stage: s * ranks for stage, s in watcher.loop_seconds_by_stage.items()}
    out["cycles_run"] = (manifest.get("scene") or {}).get("bulldozer", {}).get("cycles")
    out["resumed"] = manifest.get("resumed_from_cycle") is not None or manifest.get("extended_from_cycle") is not None
    return out


def folders(pattern: str) -> list[Path]:
    path = Path(pattern)
    if path.is_dir() and not (path / "manifest.json").is_file():
        return sorted(p for p in path.iterdir() if (p / "manifest.json").is_file())
    return sorted(Path(p) for p in glob.glob(pattern) if (Path(p) / "manifest.json").is_file())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("groups", nargs="+", help="a folder of run folders, or a glob of run folders")
    args = ap.parse_args()
    print("| folders | runs | cycles | " + " | ".join(f"{s} (core-s)" for s in STAGES) + " | in all | cycles' share |")
    print("|---|---|---|" + "---|" * (len(STAGES) + 2))
    for pattern in args.groups:
        rows = [r for r in map(stage_core_s, folders(pattern)) if r is not None and not r["resumed"]]
        if not rows:
            print(f"| {pattern} | 0 | | " + " | " * (len(STAGES) + 1))
            continue
        median = {s: statistics.median(r.get(s, 0.0) for r in rows) for s in STAGES}
        total = statistics.median(sum(r.get(s, 0.0) for s in STAGES) for r in rows)
        share = statistics.median(r.get("cycles", 0.0) / sum(r.get(s, 0.0) for s in STAGES) for r in rows)
        cycles = sorted({r["cycles_run"] for r in rows})
        print(f"| `{pattern}` | {len(rows)} | {', '.join(map(str, cycles))} | "
              + " | ".join(f"{median[s]:.0f}" for s in STAGES) + f" | {total:.0f} | {share:.2f} |")


if __name__ == "__main__":
    main()
