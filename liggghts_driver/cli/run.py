"""Run a scene file with LIGGGHTS into a run folder (deck, log, dumps, wall force, manifest)."""
from __future__ import annotations

import sys
from pathlib import Path

from ..flows.box import wedge_warning
from ..flows.postprocess import after_run
from ..runner import run_scene
from ..scene import load_scene

DEFAULT_RUNS = Path("runs")


def configure(p) -> None:
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--out", type=Path, help="run folder (default: runs/<scene name>)")
    p.add_argument("--np", type=int, help="MPI processes (overrides [numerics] np)")
    p.add_argument("--force", action="store_true", help="run again even if the folder holds a finished run")
    p.add_argument("--no-post", action="store_true", help="skip ingest and analysis after the run")


def main(args) -> int:
    scene = load_scene(args.scene, {"numerics.np": args.np} if args.np is not None else None)
    warning = wedge_warning(scene)
    if warning:
        print(f"embankment run: {warning}", file=sys.stderr)
    out = args.out or DEFAULT_RUNS / scene.name
    manifest = run_scene(scene, out, force=args.force, after=None if args.no_post else after_run)
    print(f"run folder: {out}")
    print(f"status: {manifest['status']}  grains: {manifest.get('grains')}  frames: {manifest.get('frames')}  "
          f"wall: {manifest.get('wall_s')} s  particle-steps/s: {manifest.get('particle_steps_per_s'):.3g}")
    for line in manifest.get("report", []):
        print(line)
    return 0
