"""Measure the macroscopic friction angles of a scene's packing, or find the rolling friction for a phi."""
from __future__ import annotations

import json
from pathlib import Path

from ..errors import SceneError, UsageError
from ..flows.calibrate import find_rolling_friction, measure_angles
from ..scene import apply_overrides, load_scene, scene_from_dict
from ..study import ClusterSpec
from .study import add_where_arguments, cluster_options


def configure(p) -> None:
    p.add_argument("scene", help="scene file (TOML); its cycles and lid are ignored")
    p.add_argument("--seeds", type=int, default=3, help="realisations per measurement (default 3)")
    p.add_argument("--target-phi", type=float, help="find the rolling friction giving this macroscopic phi (deg)")
    p.add_argument("--first-seed", type=int, help="seed of the first realisation (default the scene's): "
                   "calls with disjoint seeds add to one folder")
    p.add_argument("--out", type=Path, help="folder of the calibration runs (default runs/<name>-calibration)")
    p.add_argument("--json", action="store_true")
    add_where_arguments(p)   # the seeds run as a study: side by side on this machine's cores, or on batch jobs


def main(args) -> int:
    if args.seeds < 1:
        raise UsageError(f"--seeds = {args.seeds}: must be >= 1")
    scene = load_scene(args.scene)
    if args.first_seed is not None:
        scene = scene_from_dict(apply_overrides(scene.to_dict(), {"model.seed": args.first_seed}))
    out = args.out or Path("runs") / f"{scene.name}-calibration"
    where = {"cluster": cluster_options(ClusterSpec(), args, scene.numerics.np), "scheduler": args.scheduler}
    if args.target_phi is not None:
        if not 0 < args.target_phi < 89:
            raise SceneError([("--target-phi", args.target_phi, "must be an angle within (0, 89) deg")])
        result = find_rolling_friction(scene, args.target_phi, out, args.seeds, progress=None, **where)
    else:
        result = measure_angles(scene, out, args.seeds, progress=None, **where)
    if args.json:
        print(json.dumps(result, indent=2))
    elif args.target_phi is not None:
        for h in result["history"]:
            print(f"rolling friction {h['rolling_friction']:.4f}: phi = {h['phi_deg']:.1f} +/- {h['phi_err_deg'] or 0:.1f} deg")
        print(f"found rolling_friction = {result['rolling_friction']:.4f}" if result["found"] else result["reason"])
    else:
        def f(key):
            if result[key] is None:
                return "n/a"
            ci = result[key + "_ci95"]
            return f"{result[key]:.1f}" + (f" +/- {ci:.1f}" if ci is not None else "") + f" (n = {result[key + '_n']})"
        print(f"{result['n']} of {args.seeds} seeds measured, 95% Student-t intervals: phi (force ratio, phi_w = "
              f"contact wall friction) = {f('phi_from_ratio_deg')} deg; fitted to both forces: phi = {f('phi_deg')} "
              f"deg, phi_w = {f('phi_w_deg')} deg")
        for bad in result["failed"]:
            print(f"seed {bad['seed']} not measured: {bad['reason']}")
    return 0
