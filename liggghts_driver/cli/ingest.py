"""Ingest a run folder or a LIGGGHTS dump into one H5MD (HDF5) file."""
from __future__ import annotations

import glob
import sys
import time
import warnings
from pathlib import Path

from analysis.io.dumps import TruncatedFrameWarning

from ..errors import UsageError
from ..flows.postprocess import ingest_source


def configure(p) -> None:
    p.add_argument("source", metavar="RUN_DIR_OR_DUMP",
                   help="run folder, dump file, or quoted glob of one file per frame "
                        "('frame_*.dump')")
    p.add_argument("--out", type=Path, metavar="FILE.h5",
                   help="output file (default: <run>/<run>.h5, or the dump's name with .h5)")
    p.add_argument("--timestep", type=float, metavar="S",
                   help="timestep in s, for a bare dump (a run folder has its own)")
    p.add_argument("--columns", nargs="+", metavar="NAME",
                   help="column names of a binary dump (default: the scene's, else "
                        "id type x y z vx vy vz radius)")
    p.add_argument("--rewrite", action="store_true",
                   help="write the file afresh instead of appending new frames")
    p.add_argument("--compress", action="store_true",
                   help="compress positions and velocities too (smaller by ~15%%, much slower)")


def main(args) -> int:
    if not Path(args.source).exists() and not glob.has_magic(args.source):
        raise UsageError(f"{args.source}: no such run folder or dump file")
    t0 = time.perf_counter()
    options = dict(columns=args.columns, timestep_s=args.timestep, rewrite=args.rewrite,
                   compress_trajectory=args.compress)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedFrameWarning)
        try:
            out = ingest_source(args.source, args.out, **options)
        finally:
            _report(caught)
    print(f"{out} ({out.stat().st_size / 1e6:.1f} MB, {time.perf_counter() - t0:.2f} s)")
    return 0


def _report(caught) -> None:
    for w in caught:
        print(f"embankment ingest: warning: {w.message}", file=sys.stderr)
