"""Look at a run: a VTK time series for ParaView, pictures and animations rendered off-screen.

With neither --vtk nor --gif, writes the picture of --frame (default: the last). A run folder
without its HDF5 file is ingested first.
"""
from __future__ import annotations

import re
import sys
import time
from pathlib import Path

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
    from analysis import vtk
    from analysis.dumps import DumpFormatError
    from analysis.ingest import IngestError
    from analysis.loaders import load

    given = {"frame": args.frame, "color": args.color, "size": args.size,
             "compression": args.compression, "phase_index": args.frame}
    options = {"phase_index": "frame"}
    try:
        size = _size(args.size)
        h5 = _run_file(args.source)
        run = load(h5)
        if args.vtk is None and args.gif is None and args.png is None:
            args.png = DEFAULT
        if args.vtk is None and (args.glyphs or args.compression != "none"):
            raise _Usage("--glyphs and --compression go with --vtk")
        if args.vtk is not None and args.compression not in vtk.COMPRESSIONS:
            raise vtk.ViewError("compression", args.compression,
                                f"must be one of {', '.join(vtk.COMPRESSIONS)}")
        if args.png is not None or args.gif is not None:  # before a long export
            vtk.frame_index(run, args.frame)
            vtk.check_color(run, args.color)
            if size is not None:
                vtk.check_size(size)
        if args.vtk is not None:
            t0 = time.perf_counter()
            out = h5.parent / "vtk" if args.vtk == DEFAULT else Path(args.vtk)
            pvd = vtk.export_vtk(run, out, glyphs=args.glyphs, compression=args.compression)
            print(f"{pvd} ({run.n_frames} frames, {time.perf_counter() - t0:.1f} s): open it "
                  f"in ParaView")
        if args.png is not None:
            k = vtk.frame_index(run, args.frame)
            png = h5.parent / f"{h5.stem}_{args.color}_frame{k:04d}.png" \
                if args.png == DEFAULT else Path(args.png)
            vtk.render_png(run, png, frame=k, color=args.color, **_sized(size))
            print(png)
        if args.gif is not None:
            k = vtk.frame_index(run, args.frame)
            gif = h5.parent / f"{h5.stem}_{args.color}.gif" if args.gif == DEFAULT \
                else Path(args.gif)
            phase = k % (run.frames_per_cycle or 1)
            vtk.render_gif(run, gif, color=args.color, phase_index=phase, **_sized(size))
            print(gif)
    except _Usage as exc:
        return _error(str(exc), 2)
    except vtk.ViewError as exc:
        option = options.get(exc.parameter, exc.parameter)
        return _error(f"--{option} {given.get(exc.parameter, exc.value)}: {exc.rule}", 2)
    except (IngestError, DumpFormatError, vtk.RenderError) as exc:
        return _error(str(exc), 1)
    except OSError as exc:
        return _error(f"{exc.filename or args.source}: {exc.strerror or exc}", 1)
    except ValueError as exc:  # an HDF5 file that is not a run file
        return _error(str(exc), 1)
    except KeyError as exc:
        return _error(f"{args.source}: not a run file written by `embankment ingest` (no "
                      f"{exc})", 1)
    return 0


class _Usage(Exception):
    pass


def _size(text: str | None) -> tuple[int, int] | None:
    if text is None:
        return None
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match:
        raise _Usage(f"--size {text}: must be WIDTHxHEIGHT in pixels, e.g. 1600x900")
    return int(match[1]), int(match[2])


def _sized(size) -> dict:
    return {} if size is None else {"size": size}


def _run_file(source: Path) -> Path:
    """The HDF5 file of a run folder (ingested when missing) or the file given."""
    from analysis.ingest import MANIFEST, ingest

    if source.is_dir():
        if not (source / MANIFEST).is_file():
            raise _Usage(f"RUN_DIR_OR_H5 {source}: no {MANIFEST}, so not a run folder")
        h5 = source / f"{source.resolve().name}.h5"
        if not h5.is_file():
            print(f"ingesting {source} into {h5.name}", file=sys.stderr)
            h5 = ingest(source)
        return h5
    if not source.is_file():
        raise _Usage(f"RUN_DIR_OR_H5 {source}: no such run folder or HDF5 file")
    return source


def _error(message: str, code: int) -> int:
    print(f"embankment view: {message}", file=sys.stderr)
    return code
