"""Look at a run: a VTK time series for ParaView, pictures and animations rendered off-screen.

With neither --vtk nor --gif, writes the picture of --frame (default: the last). A run folder
without its HDF5 file is ingested first.
"""
from __future__ import annotations

import re
import time
from pathlib import Path

from analysis.errors import AnalysisError

from ..errors import UsageError
from ..flows.postprocess import run_file
from ..runfolder import MANIFEST, VTK_DIR, hdf5_path, is_run_folder

DEFAULT = "default"  # an option given without its value: the path next to the run file
COLOR_HELP = ("displacement_per_cycle (default; magnitude, m), displacement_total (since the "
              "first frame, m), speed (m/s), species, radius (m)")


def configure(p) -> None:
    p.add_argument("source", metavar="RUN_DIR_OR_H5", type=Path,
                   help="run folder, or HDF5 file written by `embankment ingest`")
    p.add_argument("--vtk", nargs="?", const=DEFAULT, metavar="DIR",
                   help="write the VTK time series into DIR (default: <run>/vtk); open "
                        "DIR/<name>.pvd in ParaView")
    p.add_argument("--glyphs", action="store_true",
                   help="with --vtk: each grain also as a cylinder (plates) or a sphere "
                        "(inplane), so ParaView shows the packing as is; large files")
    p.add_argument("--compression", default="none", metavar="KIND",
                   help="with --vtk: none (default, fastest), lz4 or zlib (smallest, slow)")
    p.add_argument("--png", nargs="?", const=DEFAULT, metavar="FILE",
                   help="picture of --frame (default: <run>/<name>_<color>_frame<K>.png)")
    p.add_argument("--gif", nargs="?", const=DEFAULT, metavar="FILE",
                   help="animation over the cycles, one picture per cycle at the phase of "
                        "--frame (default: <run>/<name>_<color>.gif)")
    p.add_argument("--frame", type=int, default=-1, metavar="K",
                   help="frame of the picture, from 0, or from the end when negative "
                        "(default: -1, the last)")
    p.add_argument("--color", default="displacement_per_cycle", metavar="QTY",
                   help=f"colour of the grains: {COLOR_HELP}")
    p.add_argument("--size", metavar="WxH",
                   help="picture size in pixels (default: 1600x900, 960x540 for --gif)")


def main(args) -> int:
    from analysis.io.h5md import load  # VTK and pyvista only when this command runs
    from analysis.views import render, vtk_export

    given = {"frame": args.frame, "color": args.color, "size": args.size,
             "compression": args.compression, "phase_index": args.frame}
    options = {"phase_index": "frame"}
    try:
        size = _size(args.size)
        h5 = run_file(_checked_source(args.source))
        try:
            run = load(h5)
        except (ValueError, KeyError) as exc:  # an HDF5 file that is not a run file
            raise AnalysisError(f"{args.source}: not a run file written by `embankment ingest` "
                                f"({exc})") from None
        if args.vtk is None and args.gif is None and args.png is None:
            args.png = DEFAULT
        if args.vtk is None and (args.glyphs or args.compression != "none"):
            raise UsageError("--glyphs and --compression go with --vtk")
        if args.vtk is not None and args.compression not in vtk_export.COMPRESSIONS:
            raise vtk_export.ViewError("compression", args.compression,
                                       f"must be one of {', '.join(vtk_export.COMPRESSIONS)}")
        if args.png is not None or args.gif is not None:  # before a long export
            render.frame_index(run, args.frame)
            render.check_color(run, args.color)
            if size is not None:
                render.check_size(size)
        if args.vtk is not None:
            t0 = time.perf_counter()
            out = h5.parent / VTK_DIR if args.vtk == DEFAULT else Path(args.vtk)
            pvd = vtk_export.export_vtk(run, out, glyphs=args.glyphs, compression=args.compression)
            print(f"{pvd} ({run.n_frames} frames, {time.perf_counter() - t0:.1f} s): open it "
                  f"in ParaView")
        if args.png is not None:
            k = render.frame_index(run, args.frame)
            png = h5.parent / f"{h5.stem}_{args.color}_frame{k:04d}.png" \
                if args.png == DEFAULT else Path(args.png)
            render.render_png(run, png, frame=k, color=args.color, **_sized(size))
            print(png)
        if args.gif is not None:
            k = render.frame_index(run, args.frame)
            gif = h5.parent / f"{h5.stem}_{args.color}.gif" if args.gif == DEFAULT \
                else Path(args.gif)
            phase = k % (run.frames_per_cycle or 1)
            render.render_gif(run, gif, color=args.color, phase_index=phase, **_sized(size))
            print(gif)
    except vtk_export.ViewError as exc:  # the parameter as its option
        option = options.get(exc.parameter, exc.parameter)
        raise UsageError(f"--{option} {given.get(exc.parameter, exc.value)}: {exc.rule}") from None
    return 0


def _size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match:
        raise UsageError(f"--size {text}: must be WIDTHxHEIGHT in pixels, e.g. 1600x900")
    return int(match[1]), int(match[2])


def _sized(size) -> dict:
    return {} if size is None else {"size": size}


def _checked_source(source: Path) -> Path:
    if source.is_dir() and not is_run_folder(source) and not hdf5_path(source).is_file():
        raise UsageError(f"RUN_DIR_OR_H5 {source}: no {MANIFEST}, so not a run folder")
    if not source.exists():
        raise UsageError(f"RUN_DIR_OR_H5 {source}: no such run folder or HDF5 file")
    return source
