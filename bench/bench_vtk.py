"""VTK export speed: a run of 6000 grains x 400 frames written as a ParaView time series
(`analysis.views.vtk_export.export_vtk`) against the ingest of the same run into HDF5 (`analysis.io.ingest`),
measured in the same run, plus the files' size.

    .venv/bin/python bench/bench_vtk.py [--grains 6000] [--frames 400] [--repeat 5] [--glyphs]

The run folder is synthetic but laid out as the driver writes it: manifest.json, a stroboscopic
dump in LIGGGHTS' text format with the decks' `dump_modify format` (%d for id and type, %.10e
for the rest; columns id type x y z vx vy vz radius), and the wall force series, two frames per
cycle, model "plates". Every measurement runs in its own process (timed inside it, after
imports); the methods take turns in each repetition so that a busy machine slows all of them
alike; the dump is read from the page cache and the outputs are written to it. The export
timings include reading the HDF5 file. Figures are medians.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

PROJECT_FORMAT = "%d %d %.10e %.10e %.10e %.10e %.10e %.10e %.10e"
DIAMETER_M = 0.005
HALF = 5000  # steps per half cycle
DT = 1e-5
FORCE_SAMPLES_PER_HALF = 50
METHODS = ["ingest text", "load HDF5", "export, no compression", "export, lz4", "export, zlib"]
GLYPH_METHODS = ["export + glyphs, no compression", "export + glyphs, lz4"]


def make_run(folder: Path, grains: int, frames: int) -> Path:
    """A pile on a loose lattice whose grains drift a little from frame to frame."""
    from analysis.io.dumps import DEFAULT_COLUMNS, Frame, write_text_frame

    run = folder / f"bench_{grains}x{frames}"
    if (run / "manifest.json").exists():
        return run
    run.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(20231)
    radius = rng.uniform(0.9, 1.1, grains) * DIAMETER_M / 2
    width = int(np.sqrt(grains * 3))
    k = np.arange(grains)
    spacing = 1.1 * DIAMETER_M
    position = np.column_stack([(k % width + 0.5) * spacing, rng.uniform(-2e-4, 2e-4, grains),
                                (k // width + 0.5) * spacing])
    length, height = width * spacing, (grains // width + 1) * spacing
    box = np.array([[-2 * DIAMETER_M, length + DIAMETER_M], [-0.004, 0.004],
                    [-DIAMETER_M, 3 * height]])
    columns = {"id": k + 1, "type": np.ones(grains, np.int64)}
    with open(run / "strobe.dump", "wb") as fh:
        for f in range(frames):
            velocity = rng.normal(0.0, 1e-3, (grains, 3))
            position = position + velocity * 0.05
            columns.update(x=position[:, 0], y=position[:, 1], z=position[:, 2],
                           vx=velocity[:, 0], vy=velocity[:, 1], vz=velocity[:, 2], radius=radius)
            write_text_frame(fh, Frame(f * HALF, box, dict(columns)), fmt=PROJECT_FORMAT)
    every = HALF // FORCE_SAMPLES_PER_HALF
    steps = np.arange(every, (frames - 1) * HALF + 1, every)
    wall = 0.01 * (1 - np.cos(np.pi * steps / HALF)) / 2
    force = np.column_stack([steps, steps * DT, wall, rng.normal(1.0, 0.1, len(steps)),
                             rng.normal(0.0, 0.1, len(steps))])
    with open(run / "wall_force.txt", "w") as fh:
        fh.write("# Fix print output for fix forceout\n# step time_s wall_x_m P_N Fz_N\n")
        np.savetxt(fh, force, fmt=["%d", "%.10g", "%.10g", "%.10g", "%.10g"])
    scene = {"name": run.name, "geometry": {"length_m": length, "height_m": height},
             "grains": {"diameter_m": DIAMETER_M},
             "bulldozer": {"amplitude_m": 0.01, "period_s": 2 * HALF * DT},
             "model": {"kind": "plates"}, "output": {"dump_columns": list(DEFAULT_COLUMNS)}}
    derived = {"timestep_s": DT, "steps_per_half_cycle": HALF, "frames_per_cycle": 2,
               "thickness_m": DIAMETER_M, "wall_height_m": 3 * height - DIAMETER_M}
    manifest = {"name": run.name, "status": "done", "scene": scene, "derived": derived,
                "files": {"strobe": "strobe.dump", "wall_force": "wall_force.txt"}}
    (run / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return run


def child(method: str, run_dir: str, h5: str, out: str) -> None:
    """One measurement, in this process: prints seconds and bytes written as JSON."""
    import warnings

    from analysis.io.ingest import ingest
    from analysis.io.h5md import load
    from analysis.views.vtk_export import export_vtk

    warnings.simplefilter("ignore")
    t0 = time.perf_counter()
    written = None
    if method == "ingest text":
        ingest(run_dir, h5, rewrite=True)
        written = Path(h5).stat().st_size
    elif method == "load HDF5":
        load(h5)
    else:
        compression = {"no compression": "none"}.get(method.split(", ")[-1],
                                                     method.split(", ")[-1])
        pvd = export_vtk(h5, out, glyphs="glyphs" in method, compression=compression)
        seconds = time.perf_counter() - t0
        written = sum(p.stat().st_size for p in (pvd.parent / pvd.stem).iterdir())
        print(json.dumps({"seconds": seconds, "bytes": written}))
        return
    print(json.dumps({"seconds": time.perf_counter() - t0, "bytes": written}))


def measure(method: str, run_dir: Path, h5: Path, work: Path) -> dict:
    out = work / "vtk"
    if out.exists():
        shutil.rmtree(out)
    done = subprocess.run([sys.executable, __file__, "--child", method, str(run_dir), str(h5),
                           str(out)], capture_output=True, text=True)
    if done.returncode:
        raise SystemExit(f"{method} failed:\n{done.stderr}")
    return json.loads(done.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--grains", type=int, default=6000)
    p.add_argument("--frames", type=int, default=400)
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--glyphs", action="store_true",
                   help="also time the export with glyphs (several GB written per repetition)")
    p.add_argument("--workdir", type=Path, help="where the run folder is kept (default: a "
                   "temporary folder, removed at the end)")
    p.add_argument("--child", nargs=4, metavar=("METHOD", "RUN", "H5", "OUT"),
                   help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        child(*args.child)
        return 0
    methods = METHODS + (GLYPH_METHODS if args.glyphs else [])
    with tempfile.TemporaryDirectory(dir=args.workdir) as tmp:
        folder = args.workdir or Path(tmp)
        t0 = time.perf_counter()
        run = make_run(folder, args.grains, args.frames)
        dump_bytes = (run / "strobe.dump").stat().st_size
        print(f"run folder: {run.name}, dump {dump_bytes / 1e6:.0f} MB "
              f"({time.perf_counter() - t0:.0f} s to make)", file=sys.stderr)
        h5 = Path(tmp) / "bench.h5"
        subprocess.run(["cat", str(run / "strobe.dump")], stdout=subprocess.DEVNULL, check=True)
        measure("ingest text", run, h5, Path(tmp))  # the HDF5 file the exports read
        results: dict[str, list[dict]] = {m: [] for m in methods}
        for rep in range(args.repeat):
            for m in methods:
                results[m].append(measure(m, run, h5, Path(tmp)))
            print(f"repetition {rep + 1}/{args.repeat} done", file=sys.stderr)
    print(report(results, dump_bytes, args))
    return 0


def report(results: dict, dump_bytes: int, args) -> str:
    med = {m: statistics.median(r["seconds"] for r in rs) for m, rs in results.items()}
    lines = [f"{args.grains} grains x {args.frames} frames, text dump {dump_bytes / 1e6:.0f} MB; "
             f"median of {args.repeat}; {os.cpu_count()} cores "
             f"({platform.processor() or platform.machine()}), load average "
             f"{os.getloadavg()[0]:.1f}",
             "", "| step | median s | written MB | / ingest |", "|---|---:|---:|---:|"]
    for m, rs in results.items():
        size = f"{rs[0]['bytes'] / 1e6:.0f}" if rs[0].get("bytes") else ""
        lines.append(f"| {m} | {med[m]:.2f} | {size} | {med[m] / med['ingest text']:.2f} |")
    best = min((m for m in results if m.startswith("export,")), key=med.get)
    ok = med["export, no compression"] <= med["ingest text"]
    lines += ["", f"export (no compression) / ingest: "
              f"{med['export, no compression'] / med['ingest text']:.2f}; target <= 1: "
              f"{'met' if ok else 'NOT met'}; fastest export: {best}"]
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
