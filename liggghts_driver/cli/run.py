"""Run a scene file with LIGGGHTS into a run folder (deck, log, dumps, wall force, manifest)."""
from __future__ import annotations

import sys
from pathlib import Path

from ..flows.box import wedge_warning
from ..flows.postprocess import after_run
from ..flows.steady import run_until_steady
from ..runner import run_scene
from ..scene import load_scene

DEFAULT_RUNS = Path("runs")


def configure(p) -> None:
    p.add_argument("scene", help="scene file (TOML)")
    p.add_argument("--out", type=Path, help="run folder (default: runs/<scene name>)")
    p.add_argument("--np", type=int, help="MPI processes (overrides [numerics] np)")
    p.add_argument("--force", action="store_true", help="run again even if the folder holds a finished run")
    p.add_argument("--no-post", action="store_true", help="skip ingest and analysis after the run")
    p.add_argument("--cycles", type=int, help="cycles (overrides [bulldozer] cycles); on a finished run folder "
                   "with fewer cycles, extends it from its last checkpoint")
    p.add_argument("--from-scratch", action="store_true",
                   help="start an unfinished run folder again from the fill instead of resuming its last checkpoint")


def main(args) -> int:
    overrides = {k: v for k, v in (("numerics.np", args.np), ("bulldozer.cycles", args.cycles)) if v is not None}
    scene = load_scene(args.scene, overrides or None)
    warning = wedge_warning(scene)
    if warning:
        print(f"embankment run: {warning}", file=sys.stderr)
    out = args.out or DEFAULT_RUNS / scene.name
    after = None if args.no_post else after_run
    if scene.bulldozer.until_steady:
        manifest = run_until_steady(scene, out, force=args.force, from_scratch=args.from_scratch, after=after)
    else:
        manifest = run_scene(scene, out, force=args.force, after=after, from_scratch=args.from_scratch)
    print(f"run folder: {out}")
    if (steady := manifest.get("until_steady")) is not None:
        print(f"until steady: stopped at cycle {manifest['scene']['bulldozer']['cycles']} of {steady['max_cycles']} "
              f"({steady['stopped']}; window {steady['window']})")
    for key, what in (("resumed_from_cycle", "resumed from the checkpoint of cycle"),
                      ("extended_from_cycle", "extended from cycle")):
        if manifest.get(key) is not None:
            print(f"{what} {manifest[key]}")
    print(f"status: {manifest['status']}  grains: {manifest.get('grains')}  frames: {manifest.get('frames')}  "
          f"wall: {manifest.get('wall_s')} s  particle-steps/s: {manifest.get('particle_steps_per_s'):.3g}")
    for line in manifest.get("report", []):
        print(line)
    return 0
