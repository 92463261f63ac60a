"""Driver overhead: the demo scene through `run_scene` against the same deck by hand (`liggghts -in`).

Runs alternate (driver, hand, driver, hand, ...) so that machine noise hits both alike; prints the
median wall time and particle-steps per second of each and their ratio.

    .venv/bin/python bench/bench_driver.py [--repeats 3] [--scene runs/demo.toml]
"""
from __future__ import annotations

import argparse
import shutil
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

from liggghts_driver.runner import LOG_FILE, run_scene
from liggghts_driver.scene import load_scene


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="runs/demo.toml")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    scene = load_scene(args.scene)
    driver_s, hand_s, psteps = [], [], None
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for i in range(args.repeats):
            m = run_scene(scene, tmp / f"driver{i}", force=True, progress=False)
            driver_s.append(m["wall_s"])
            psteps = m["particle_steps"]
            hand = tmp / f"hand{i}"
            shutil.copytree(tmp / f"driver{i}", hand, ignore=shutil.ignore_patterns("strobe*", "wall_force*", "log*", "screen*"))
            t0 = time.perf_counter()
            subprocess.run(["liggghts", "-in", "in.deck", "-log", LOG_FILE], cwd=hand, check=True,
                           stdout=subprocess.DEVNULL)
            hand_s.append(time.perf_counter() - t0)
    d, h = statistics.median(driver_s), statistics.median(hand_s)
    print(f"scene {scene.name}: {psteps:.3g} particle-steps, {args.repeats} repeats")
    print(f"driver  median {d:.2f} s  {psteps / d:.3g} particle-steps/s  (all: {', '.join(f'{x:.2f}' for x in driver_s)})")
    print(f"by hand median {h:.2f} s  {psteps / h:.3g} particle-steps/s  (all: {', '.join(f'{x:.2f}' for x in hand_s)})")
    print(f"throughput ratio driver / by hand: {h / d:.3f}")


if __name__ == "__main__":
    main()
