"""The campaign that answers the paper's open questions, designed from the spreads already measured.

Reads the result files of a finished reproduction study (default: the `small` one,
runs/results/reproduce-small/*.json; no run folder needed), measures the run-to-run spread of
every observable a question rests on, and computes for each question the runs that a two-sided
test at 5% needs to tell its alternatives apart with 80% power (`analysis.physics.design`), on a
target pile (h0 = 20 D, strokes of 1 to 4 D, a box that holds the cyclic wedge), with the cost of
each run from the measured particle-steps per second. Writes docs/campaign-plan.md and
docs/campaign-plan.json.

    .venv/bin/python bench/campaign_plan.py            # --study, --h0, --cycles, --budget
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.io.store import jsonable
from analysis.physics.calibration import cyclic_uncertainty
from analysis.physics.coulomb import box_holds_cyclic_wedge
from analysis.physics.statistics import t_interval
from analysis.physics.design import pooled_sd, runs_for_difference, runs_for_exponent
from analysis.reports.records import from_record
from liggghts_driver.derived import derive
from liggghts_driver.flows.reproduce import roles, study_file
from liggghts_driver.scene import apply_overrides, scene_from_dict
from liggghts_driver.study import load_study, study_records

ALPHA, POWER = 0.05, 0.8
SLOPE_RESOLUTION_DEG = 2.0     # question 1: tell the steady slope from an alternative 2 deg away
SHARE_RESOLUTION = 0.10        # question 4: a bulk share 0.1 apart
LID_RESOLUTION = math.log(1.25)  # question 5: a 25% change of the convection speed


def measured_runs(study, root) -> pd.DataFrame:
    table = roles(study)
    records, _ = study_records(study, root)
    rows = [{"run_id": rid, **from_record(rec["measured"])[0], "core_s": rec["cost"]["core_s"],
             "cycles_run": rec["cost"]["cycles"], "particle_steps": rec.get("particle_steps"),
             "particle_steps_per_s": rec["cost"]["particle_steps_per_s"]}
            for rid, rec in records.items() if "measured" in rec]
    return table.merge(pd.DataFrame(rows), on="run_id", how="inner")


def spreads(runs: pd.DataFrame) -> dict:
    """Pooled within-setting SDs (across seeds) of the observables, with their degrees of freedom."""
    sweep = runs[runs["sweep"]]
    by_stroke = [g for _, g in sweep.groupby("amplitude_m")]
    out = {}
    for name, values in (("log_speed", lambda g: np.log(g["speed"])),
                         ("log_roll_flux", lambda g: np.log(g["roll_flux"].where(g["roll_flux"] > 0))),
                         ("log_D_xx", lambda g: np.log(g["D_xx"])),
                         ("log_speed_over_D", lambda g: np.log(g["speed"] / g["D_xx"]))):
        out[name] = pooled_sd(values(g) for g in by_stroke)
    ref = runs[runs["at_ref"] & runs["base_material"] & (runs["lid_kg"] == 0)]
    out["beta_steady_deg"] = pooled_sd(g["beta_steady_deg"] for _, g in ref.groupby("initial_slope_deg"))
    flat = runs[runs["at_ref"] & (runs["initial_slope_deg"] == 0) & (runs["lid_kg"] == 0)]
    out["bulk_flux_share"] = pooled_sd(g["bulk_flux_share"] for _, g in flat.groupby("base_material"))
    return out


def target_scene(study, h0_m: float, strokes_m, cycles: int, phi: float, phi_w: float) -> tuple[dict, dict]:
    """The base scene of the study scaled to h0, in a box that holds the cyclic wedge at the
    largest stroke (plus 10%), with E from the overlap budget; and what derive() gives for it."""
    base = study.runs[0].scene.to_dict()
    check = box_holds_cyclic_wedge(1.0, h0_m, phi, phi_w, stroke_m=max(strokes_m))
    length = round(1.1 * check.length_needed_m, 2)
    data = apply_overrides(base, {"geometry.height_m": h0_m, "geometry.length_m": length,
                                  "geometry.initial_slope_deg": 0.0, "bulldozer.cycles": cycles,
                                  "bulldozer.amplitude_m": max(strokes_m), "model.seed": 1})
    data["material"].pop("youngs_modulus_pa", None)
    d = derive(scene_from_dict(data))
    return data, {"length_m": length, "wedge_m": check.length_needed_m, "grains": d.n_grains_estimate,
                  "youngs_modulus_pa": d.youngs_modulus_pa, "steps_per_cycle": d.cycle_steps / cycles,
                  "particle_steps_per_run": d.particle_steps_estimate}


def plan(sd: dict, strokes_m, cost_run_core_h: float, theory_sd_deg: float) -> list[dict]:
    """Per question: the spread it rests on, the runs it needs, and their core-hours."""
    k = len(strokes_m)
    rows = []

    def add(question, test, spread, dof, runs_needed, n_settings, note=""):
        total = None if runs_needed is None else runs_needed * n_settings
        rows.append({"question": question, "test": test, "spread": spread, "spread_dof": dof,
                     "runs_per_setting": runs_needed, "settings": n_settings, "runs": total,
                     "core_hours": None if total is None else total * cost_run_core_h, "note": note})

    s, dof = sd["beta_steady_deg"]
    need_se = SLOPE_RESOLUTION_DEG / 2.8   # z(0.975) + z(0.8): a normal-theory bound on the total SE
    if theory_sd_deg >= need_se:
        add("1. slope selection", f"steady beta against beta_cyclic, {SLOPE_RESOLUTION_DEG:g} deg apart",
            s, dof, None, 3, f"beta_cyclic's own uncertainty ({theory_sd_deg:.2f} deg, from the calibrated phi) "
            f"exceeds the {need_se:.2f} deg a test needs: no number of runs resolves it before phi is "
            "calibrated more tightly")
    else:
        s_eff = math.sqrt(s ** 2 / (1 - (theory_sd_deg / need_se) ** 2))
        add("1. slope selection", f"steady beta against beta_cyclic (one-sample t, {SLOPE_RESOLUTION_DEG:g} deg, "
            f"theory SD {theory_sd_deg:.2f} deg)", s, dof, runs_for_difference(s_eff, SLOPE_RESOLUTION_DEG),
            3 * 2, "three starts (flat, at beta_cyclic, steeper) in two friction regimes")
    for name, key in (("2. convection against stroke: speed", "log_speed"),
                      ("2. convection against stroke: roll flux", "log_roll_flux")):
        s, dof = sd[key]
        add(name, f"exponent 1 against 2 over {k} strokes", s, dof, runs_for_exponent(s, strokes_m, 1.0), k)
        add(name + ", local", f"exponent 1 against 2 between neighbouring strokes ({strokes_m[0] * 1e3:g} and "
            f"{strokes_m[1] * 1e3:g} mm)", s, dof, runs_for_exponent(s, strokes_m[:2], 1.0), k)
    s, dof = sd["log_speed_over_D"]
    add("3. diffusion against convection", f"Peclet exponent 0 against 1 over {k} strokes", s, dof,
        runs_for_exponent(s, strokes_m, 1.0), 0, "the sweep's runs of question 2: no runs of its own")
    s, dof = sd["bulk_flux_share"]
    add("4. bulk against localised flow", f"bulk share of the circulation, two ensembles {SHARE_RESOLUTION:g} "
        "apart (two-sample t)",
        s, dof, runs_for_difference(s, SHARE_RESOLUTION, two_sample=True), 2,
        "inside and outside the domain of the cyclic solution")
    s, dof = sd["log_speed"]
    add("5. the lid", f"convection speed with and without, {math.exp(LID_RESOLUTION) - 1:.0%} apart "
        "(two-sample t on log speed)", s, dof, runs_for_difference(s, LID_RESOLUTION, two_sample=True), 1,
        "the lid runs; the free runs are the sweep's at the same stroke")
    return rows


def campaign_core_hours(rows: list[dict]) -> float:
    """Core-hours of the campaign: questions that share runs (the speed and the roll flux of one
    sweep) count once, at the larger of their needs; the local exponents are left out (they are
    reported, not planned)."""
    need: dict[str, float] = {}
    for r in rows:
        if r["question"].endswith("local") or r["core_hours"] is None:
            continue
        key = r["question"].split(":")[0]
        need[key] = max(need.get(key, 0.0), r["core_hours"])
    return sum(need.values())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--study", type=Path, default=study_file("small"))
    ap.add_argument("--h0", type=float, default=0.10, help="target pile height (m): 20 D")
    ap.add_argument("--cycles", type=int, default=100, help="cycles per run (the cap of until_steady)")
    ap.add_argument("--budget", type=float, default=20.0, help="core-hours available")
    ap.add_argument("--out", type=Path, default=Path("docs/campaign-plan.md"))
    ap.add_argument("--runs", type=Path, default=Path("runs"), help="the root holding results/<study>/")
    args = ap.parse_args()
    study = load_study(args.study)
    runs = measured_runs(study, args.runs)
    sd = spreads(runs)
    base = runs[runs["at_ref"] & runs["base_material"] & (runs["initial_slope_deg"] == 0) & (runs["lid_kg"] == 0)]
    phi = float(base["calib_phi_from_ratio_deg"].mean())
    phi_se = t_interval(base["calib_phi_from_ratio_deg"].dropna()).se
    phi_w = float(base["wall_friction_deg"].iloc[0])
    theory_sd = cyclic_uncertainty(phi, phi_w, [[phi_se ** 2, 0.0], [0.0, 0.0]])["beta_cyclic_deg_sd"]
    D = study.runs[0].scene.grains.diameter_m
    strokes = [k * D for k in (1, 2, 3, 4)]
    rate = float(pd.to_numeric(runs["particle_steps_per_s"]).median())
    _, target = target_scene(study, args.h0, strokes, args.cycles, phi, phi_w)
    cost_run_h = target["particle_steps_per_run"] / rate / 3600
    rows = plan(sd, strokes, cost_run_h, theory_sd)
    total = campaign_core_hours(rows)
    summary = {"study": study.name, "runs_read": len(runs), "alpha": ALPHA, "power": POWER,
               "spreads": {k: {"sd": v[0], "dof": v[1]} for k, v in sd.items()},
               "phi_deg": phi, "phi_se_deg": phi_se, "phi_w_deg": phi_w, "beta_cyclic_sd_deg": theory_sd,
               "target": {**target, "h0_m": args.h0, "strokes_m": strokes, "cycles": args.cycles},
               "particle_steps_per_s": rate, "core_hours_per_run": cost_run_h,
               "questions": rows, "core_hours_total": total, "budget_core_hours": args.budget}
    args.out.with_suffix(".json").write_text(json.dumps(jsonable(summary), indent=1) + "\n")
    print(markdown(summary))


def markdown(s: dict) -> str:
    """The plan as a Markdown table, for the report."""
    t = s["target"]
    lines = [f"Spreads from {s['runs_read']} runs of `{s['study']}`; target pile h0 = {t['h0_m']:g} m, "
             f"L = {t['length_m']:g} m (the cyclic wedge needs {t['wedge_m']:.3g} m at the largest stroke), "
             f"about {t['grains']} grains, E = {t['youngs_modulus_pa']:.2g} Pa, {t['steps_per_cycle']:.0f} steps "
             f"per cycle, {t['cycles']} cycles per run: {s['core_hours_per_run']:.2f} core-hours per run at "
             f"{s['particle_steps_per_s']:.3g} particle-steps/s. Strokes "
             + ", ".join(f"{x * 1e3:g}" for x in t["strokes_m"]) + " mm.", "",
             "| question | test | spread (SD, dof) | runs per setting | settings | runs | core-hours | note |",
             "|---|---|---|---:|---:|---:|---:|---|"]
    for r in s["questions"]:
        n = "not resolvable" if r["runs_per_setting"] is None else str(r["runs_per_setting"])
        ch = "" if r["core_hours"] is None else f"{r['core_hours']:.1f}"
        lines.append(f"| {r['question']} | {r['test']} | {r['spread']:.3g} ({r['spread_dof']}) | {n} | "
                     f"{r['settings']} | {r['runs'] if r['runs'] is not None else ''} | {ch} | {r['note']} |")
    lines += ["", f"In all: {s['core_hours_total']:.1f} core-hours against a budget of {s['budget_core_hours']:g} "
              "(the speed and the roll flux of question 2 come from the same runs and count once; the local "
              "exponents and the questions without a resolvable plan are left out)."]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
