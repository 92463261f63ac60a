"""phi of the campaign's pile: one-cycle runs at its largest stroke (`runs/campaign-calibration.toml`),
12 seeds in two `embankment calibrate` calls side by side (one per core), each writing its
result to `runs/results/campaign-calibration/seeds-<first>-<last>.json`; then the seeds pooled:
phi from the force ratio (phi_w = the contact wall friction) with its Student-t interval, the
joint (phi, phi_w) fit of all seeds' forces, and Coulomb's beta_cyclic with the uncertainty
phi's standard error gives it.

    .venv/bin/python bench/campaign_calibration.py          # runs what is missing, then pools
    .venv/bin/python bench/campaign_calibration.py --no-run
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from analysis.physics.calibration import cyclic_uncertainty, fit_angles
from analysis.physics.coulomb import cyclic_solution
from analysis.physics.statistics import t_interval
from liggghts_driver.scene import load_scene

SCENE = Path("runs/campaign-calibration.toml")
RESULTS = Path("runs/results/campaign-calibration")
BLOCKS = ((1, 6), (7, 6))  # (first seed, seeds): one call per core


def run_missing() -> None:
    procs = []
    RESULTS.mkdir(parents=True, exist_ok=True)
    for first, n in BLOCKS:
        out = RESULTS / f"seeds-{first}-{first + n - 1}.json"
        if out.is_file():
            continue
        cmd = [sys.executable, "-m", "liggghts_driver.cli", "calibrate", str(SCENE), "--seeds", str(n),
               "--first-seed", str(first), "--out", f"runs/campaign-calibration/seeds-{first}", "--json"]
        procs.append((out, subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)))
    for out, p in procs:
        text, _ = p.communicate()
        if p.returncode != 0:
            raise SystemExit(f"{out.name}: embankment calibrate failed ({p.returncode})")
        tmp = out.with_suffix(".tmp")
        tmp.write_text(text)
        tmp.replace(out)


def pooled() -> dict:
    # this pile's own files only: the folder also holds other piles' (seeds-rough-*.json)
    files = [RESULTS / f"seeds-{first}-{first + n - 1}.json" for first, n in BLOCKS]
    runs = [r for f in files for r in json.loads(f.read_text())["runs"]]
    scene = load_scene(SCENE)
    phi_w = scene.material.wall_friction_deg
    ci = t_interval([r["phi_from_ratio_deg"] for r in runs if r.get("phi_from_ratio_deg") is not None])
    joint = fit_angles([r["P_passive_rel"] for r in runs], [r["P_active_rel"] for r in runs])
    sol = cyclic_solution(ci.mean, phi_w)
    unc = cyclic_uncertainty(ci.mean, phi_w, [[ci.se ** 2, 0.0], [0.0, 0.0]])
    return {"seeds": len(runs), "phi_from_ratio_deg": ci.mean, "phi_se_deg": ci.se, "phi_ci95_deg": ci.half_width,
            "n": ci.n, "phi_w_deg": phi_w, "joint": joint, "beta_cyclic_deg": sol.beta_deg,
            "beta_cyclic_sd_deg": unc["beta_cyclic_deg_sd"], "alpha_cyclic_deg": sol.alpha_deg}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-run", action="store_true")
    args = ap.parse_args()
    if not args.no_run:
        run_missing()
    s = pooled()
    (RESULTS / "pooled.json").write_text(json.dumps(s, indent=1, default=float) + "\n")
    print(f"phi = {s['phi_from_ratio_deg']:.2f} +/- {s['phi_ci95_deg']:.2f} deg (t 95%, n = {s['n']}; SE "
          f"{s['phi_se_deg']:.2f}) at phi_w = {s['phi_w_deg']:g}; beta_cyclic = {s['beta_cyclic_deg']:.2f} "
          f"+/- {s['beta_cyclic_sd_deg']:.2f} deg (standard uncertainty from phi), alpha_cyclic "
          f"{s['alpha_cyclic_deg']:.1f} deg")
    j = s["joint"]
    if j.get("phi_half_width_deg") is not None:
        print(f"joint fit of both forces: phi = {j['phi_deg']:.1f} +/- {j['phi_half_width_deg']:.1f}, phi_w = "
              f"{j['phi_w_deg']:.1f} +/- {j['phi_w_half_width_deg']:.1f} deg (t 95%, n = {j['n']})")


if __name__ == "__main__":
    main()
