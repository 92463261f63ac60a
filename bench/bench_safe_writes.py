"""What writing safely costs: storing /analysis into a copy of the run file renamed over it
(`analysis.io.store.write_analysis`), against the analysis itself; and the sha256 of a run's
outputs that the manifest records (`liggghts_driver.provenance.file_hashes`).

    .venv/bin/python bench/bench_safe_writes.py [--grains 6000] [--frames 1000] [--repeat 5]
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench_analysis import synthetic_run, write_h5

from analysis.compute import compute
from analysis.io import store
from analysis.io.h5md import load
from liggghts_driver.provenance import file_hashes


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--grains", type=int, default=6000)
    p.add_argument("--frames", type=int, default=1000)
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        h5 = Path(tmp) / "run.h5"
        positions, radius, _, force = synthetic_run(args.grains, args.frames)
        write_h5(h5, positions, radius, force)
        size_mb = h5.stat().st_size / 1e6
        res = compute(load(h5))
        write = median_time(lambda: store.write_analysis(h5, res), args.repeat)
        hashing = median_time(lambda: file_hashes(h5.parent, [h5.name]), args.repeat)
        analysis = median_time(lambda: compute(load(h5)), max(1, args.repeat // 2))
    print(f"{args.grains} grains x {args.frames} frames, run file {size_mb:.0f} MB")
    print(f"write_analysis (copy, write, rename): {write:.3f} s; the analysis itself: {analysis:.2f} s")
    print(f"sha256 of the run file: {hashing:.3f} s ({size_mb / hashing:.0f} MB/s)")


if __name__ == "__main__":
    main()
