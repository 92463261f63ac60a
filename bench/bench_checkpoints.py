"""Cost of the checkpoints: the cyclic stage with a restart every cycle against one at the end only.

Both start from the same settled pile (`packing`), so only the cyclic stage runs; the runs
alternate so that machine noise hits both alike. A checkpoint costs outside LIGGGHTS' loop time (the
`run` setup, `write_restart`, the rename): its cost is the difference of (wall time - loop time)
between the two, which other processes on the machine disturb much less than the wall time itself.
Prints that cost per checkpoint and what the default `checkpoint_every_cycles` costs as a fraction
of a cycle.

    PYTHONPATH=. .venv/bin/python bench/bench_checkpoints.py [--scene runs/demo.toml] [--repeats 3]
"""
from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

from liggghts_driver.checkpoints import EVERY_CYCLES
from liggghts_driver.runfolder import SETTLED_FILE
from liggghts_driver.runner import run_scene
from liggghts_driver.scene import apply_overrides, load_scene, scene_from_dict


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="runs/demo.toml")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    base = load_scene(args.scene)
    cycles = base.bulldozer.cycles
    scenes = {every: scene_from_dict(apply_overrides(base.to_dict(), {"numerics.checkpoint_every_cycles": every}))
              for every in (1, cycles)}
    wall = {every: [] for every in scenes}
    outside = {every: [] for every in scenes}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        first = run_scene(scenes[cycles], tmp / "settle", progress=False)
        packing = tmp / "settle" / SETTLED_FILE
        for i in range(args.repeats):
            for every, scene in scenes.items():
                m = run_scene(scene, tmp / f"every{every}-{i}", progress=False, packing=packing)
                wall[every].append(m["wall_s"])
                outside[every].append(m["wall_s"] - m["liggghts_loop_s"])
    one, end = statistics.median(wall[1]), statistics.median(wall[cycles])
    per_checkpoint = (statistics.median(outside[1]) - statistics.median(outside[cycles])) / (cycles - 1)
    per_cycle = min(wall[cycles] + wall[1]) / cycles
    default = EVERY_CYCLES
    print(f"{base.name}: {first['grains']} grains, {cycles} cycles from a settled pile, median of {args.repeats}")
    print(f"  a checkpoint every cycle: {one:.2f} s; only at the end: {end:.2f} s (wall); outside the loop: "
          f"{statistics.median(outside[1]):.3f} s and {statistics.median(outside[cycles]):.3f} s")
    print(f"  one checkpoint: {per_checkpoint * 1e3:.0f} ms = {100 * per_checkpoint / per_cycle:.2f}% of a cycle "
          f"({per_cycle:.2f} s); every {default} cycles (the default): {100 * per_checkpoint / per_cycle / default:.2f}%")


if __name__ == "__main__":
    main()
