"""Ingest speed: MB/s of LIGGGHTS text and binary dumps into HDF5, against a per-frame
`pandas.read_csv` reader and plain `cat` measured in the same run, plus peak memory.

    .venv/bin/python bench/bench_ingest.py [--grains 6000] [--frames 400] [--repeat 5]

The dumps are synthetic but in LIGGGHTS' exact format (the writers in `analysis.io.dumps`
reproduce real LIGGGHTS files byte for byte, see tests/test_dumps.py): text with the decks'
`dump_modify format` (%d for id and type, %.10e for the rest) and the native binary layout,
columns id type x y z vx vy vz radius, sorted by id. Every measurement runs in its own process
(timed inside it, after imports; `cat` from outside, its start included); the methods take
turns in each repetition so that a busy machine slows all of them alike; files are read from
the page cache and the HDF5 file is written to it. Figures are medians; MB/s counts the
dump's bytes; CPU s is the process's CPU time, which contention inflates less than wall time.
"""
from __future__ import annotations

import argparse
import io
import itertools
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PROJECT_FORMAT = "%d %d %.10e %.10e %.10e %.10e %.10e %.10e %.10e"
METHODS = ("cat text", "cat binary", "pandas per frame (text)", "read text", "ingest text",
           "ingest text, 1 thread", "read binary", "ingest binary")


def make_dumps(folder: Path, grains: int, frames: int) -> tuple[Path, Path]:
    """A settling pile: grains on a loose lattice drifting a little from frame to frame."""
    from analysis.io.dumps import Frame, write_binary_frame, write_text_frame

    text, binary = folder / f"bench_{grains}x{frames}.dump", folder / f"bench_{grains}x{frames}.bin"
    if text.exists() and binary.exists():
        return text, binary
    rng = np.random.default_rng(20231)
    radius = rng.uniform(0.9, 1.1, grains) * 1e-3
    width = int(np.sqrt(grains * 3))
    k = np.arange(grains)
    position = np.column_stack([(k % width) * 2.2e-3, rng.uniform(0.9e-3, 1.1e-3, grains),
                                (k // width) * 2.2e-3 + 1e-3])
    box = np.array([[0.0, width * 2.2e-3], [0.0, 2.2e-3], [0.0, 0.5]])
    columns = {"id": k + 1, "type": np.ones(grains, np.int64)}
    with open(text, "wb") as ft, open(binary, "wb") as fb:
        for f in range(frames):
            velocity = rng.normal(0.0, 1e-3, (grains, 3))
            position = position + velocity * 5e-3
            columns.update(x=position[:, 0], y=position[:, 1], z=position[:, 2],
                           vx=velocity[:, 0], vy=velocity[:, 1], vz=velocity[:, 2], radius=radius)
            frame = Frame(f * 5000, box, dict(columns))
            write_text_frame(ft, frame, fmt=PROJECT_FORMAT)
            write_binary_frame(fb, frame)
    return text, binary


def pandas_per_frame(path: Path):
    """The usual reader: header lines one by one, then read_csv on each frame's rows."""
    import pandas as pd

    with open(path) as fh:
        while fh.readline():  # ITEM: TIMESTEP
            step = int(fh.readline())
            fh.readline()
            natoms = int(fh.readline())
            for _ in range(4):  # BOX BOUNDS and its three lines
                fh.readline()
            names = fh.readline().split()[2:]
            rows = "".join(itertools.islice(fh, natoms))
            table = pd.read_csv(io.StringIO(rows), sep=r"\s+", header=None, names=names)
            yield step, table.sort_values("id")


def child(method: str, dump: str, out: str) -> None:
    """One measurement, in this process: prints seconds and peak RSS as JSON."""
    import warnings

    from analysis.io.dumps import iter_frames
    from analysis.io.ingest import ingest

    warnings.simplefilter("ignore")
    Path(out).unlink(missing_ok=True)  # replacing a file costs its unlink, not ingest's work
    rss_before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0, cpu0 = time.perf_counter(), time.process_time()
    if method == "pandas per frame (text)":
        frames = sum(1 for _ in pandas_per_frame(Path(dump)))
    elif method.startswith("read"):
        frames = sum(1 for _ in iter_frames(dump))
    else:
        ingest(dump, out, rewrite=True, threads=not method.endswith("1 thread"),
               timestep_s=1e-5)
        frames = None
    seconds, cpu = time.perf_counter() - t0, time.process_time() - cpu0
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"seconds": seconds, "cpu_seconds": cpu, "frames": frames,
                      "rss_before_kb": rss_before, "rss_peak_kb": rss}))


def measure(method: str, text: Path, binary: Path, out: Path) -> dict:
    dump = binary if "binary" in method else text
    if method.startswith("cat"):
        t0 = time.perf_counter()
        subprocess.run(["cat", str(dump)], stdout=subprocess.DEVNULL, check=True)
        return {"seconds": time.perf_counter() - t0}
    done = subprocess.run([sys.executable, __file__, "--child", method, str(dump), str(out)],
                          capture_output=True, text=True, check=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grains", type=int, default=6000)
    p.add_argument("--frames", type=int, default=400)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--workdir", type=Path, help="where the dumps are kept (default: a temporary "
                   "folder, removed at the end)")
    p.add_argument("--child", nargs=3, metavar=("METHOD", "DUMP", "OUT"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        child(*args.child)
        return 0
    args.load_at_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(dir=args.workdir) as tmp:
        folder = args.workdir or Path(tmp)
        t0 = time.perf_counter()
        text, binary = make_dumps(folder, args.grains, args.frames)
        print(f"dumps: {text.name} {text.stat().st_size / 1e6:.0f} MB, {binary.name} "
              f"{binary.stat().st_size / 1e6:.0f} MB ({time.perf_counter() - t0:.0f} s to make)",
              file=sys.stderr)
        out = Path(tmp) / "bench.h5"
        results: dict[str, list[dict]] = {m: [] for m in METHODS}
        for m in ("cat text", "cat binary"):  # the dumps into the page cache
            measure(m, text, binary, out)
        for rep in range(args.repeat):
            for m in METHODS:
                results[m].append(measure(m, text, binary, out))
            print(f"repetition {rep + 1}/{args.repeat} done", file=sys.stderr)
        sizes = text.stat().st_size, binary.stat().st_size, out.stat().st_size
    print(report(results, *sizes, args))
    return 0


def report(results, text_bytes, binary_bytes, h5_bytes, args) -> str:
    med = {m: statistics.median(r["seconds"] for r in rs) for m, rs in results.items()}
    size = {m: binary_bytes if "binary" in m else text_bytes for m in results}
    rate = {m: size[m] / med[m] / 1e6 for m in results}
    lines = [f"{args.grains} grains x {args.frames} frames; text {text_bytes / 1e6:.0f} MB, "
             f"binary {binary_bytes / 1e6:.0f} MB, HDF5 {h5_bytes / 1e6:.0f} MB; median of "
             f"{args.repeat}; {os.cpu_count()} cores "
             f"({platform.processor() or platform.machine()}), "
             f"load average {args.load_at_start:.1f} at the start, "
             f"{os.getloadavg()[0]:.1f} at the end",
             "", "| method | median s | MB/s | CPU s | peak RSS MB (after imports) |",
             "|---|---:|---:|---:|---:|"]
    for m in results:
        rss = [r.get("rss_peak_kb") for r in results[m]]
        base = [r.get("rss_before_kb") for r in results[m]]
        mem = f"{max(rss) / 1024:.0f} ({max(base) / 1024:.0f})" if rss[0] else ""
        cpu = [r["cpu_seconds"] for r in results[m] if "cpu_seconds" in r]
        cpu_text = f"{statistics.median(cpu):.3f}" if cpu else ""
        lines.append(f"| {m} | {med[m]:.3f} | {rate[m]:.0f} | {cpu_text} | {mem} |")
    text_ratio = rate["ingest text"] / rate["pandas per frame (text)"]
    text_ratio_1 = rate["ingest text, 1 thread"] / rate["pandas per frame (text)"]
    target = min(1000.0, rate["cat binary"] / 3)
    lines += ["",
              f"text ingest / pandas reader: {text_ratio:.2f}x ({text_ratio_1:.2f}x on one "
              f"thread); target 1.5x: {'met' if text_ratio >= 1.5 else 'NOT met'}",
              f"binary ingest: {rate['ingest binary']:.0f} MB/s, cat {rate['cat binary']:.0f} "
              f"MB/s (cat / ingest {rate['cat binary'] / rate['ingest binary']:.1f}); target "
              f"{target:.0f} MB/s: {'met' if rate['ingest binary'] >= target else 'NOT met'}"]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
