"""The campaign's scale check: its pile at the paper's size (`campaign-scale`, 0.5 x 0.23 m) against
the campaign's 0.21 x 0.1 m pile at the same stroke and start (flat, free, base material, 20 mm),
observable by observable, from the two studies' result files alone. Each small-pile ensemble is
given as mean +/- Student-t 95% with n; the paper-size runs one by one, and the difference in units
of the small pile's run-to-run SD (with one paper-size run, that is all a comparison can say:
no interval for the large pile's own scatter).

    .venv/bin/python bench/scale_check.py            # prints the Markdown table
    .venv/bin/python bench/scale_check.py --write    # and writes docs/campaign-scale-check.md (+ .json)
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import pandas as pd

from analysis.io.atomic import write_text_atomic
from analysis.physics.statistics import t_interval
from analysis.reports.lid import OBSERVABLES
from analysis.reports.localisation import slope_drift
from analysis.reports.records import from_record
from liggghts_driver.flows.reproduce import roles
from liggghts_driver.study import load_study, study_records
from liggghts_driver.study.results import core_s_all_attempts

STUDIES = Path("liggghts_driver/flows/studies")
DOC = Path("docs/campaign-scale-check.md")
STROKE_M = 0.02
# the observables compared (names, units and scales: analysis.reports.lid.OBSERVABLES)
COMPARED = ("n_cycles", "beta_steady_deg", "alpha_push_deg", "alpha_pull_deg", "P_max_rel_steady", "speed",
            "roll_flux", "flux_wall", "flux_surface", "flux_band", "bulk_flux_share", "D_xx", "peclet_flowing")


def rows_of(study_name: str) -> pd.DataFrame:
    """One row per recorded run of the study's stroke sweep (flat, free, base material: `roles`)
    at the stroke, with its cost."""
    study = load_study(STUDIES / f"{study_name}.toml")
    table = roles(study)
    chosen = set(table.loc[table["sweep"] & (table["amplitude_m"] == STROKE_M), "run_id"])
    records, _ = study_records(study)
    rows, per_cycle = [], {}
    for run_id, rec in records.items():
        if run_id not in chosen or "measured" not in rec:
            continue
        row, per_cycle[run_id], _ = from_record(rec["measured"])
        rows.append({"run_id": run_id, "grains": rec.get("grains"), "core_s": core_s_all_attempts(rec), **row})
    table = pd.DataFrame(rows)
    return table.assign(beta_drift_deg_per_cycle=slope_drift(per_cycle, table))


def compare(small: pd.DataFrame, large: pd.DataFrame) -> list[dict]:
    out = []
    for col in COMPARED:
        name, unit, scale = OBSERVABLES[col]
        a = pd.to_numeric(small.get(col, pd.Series(dtype=float)), errors="coerce").dropna().to_numpy() * scale
        b = pd.to_numeric(large.get(col, pd.Series(dtype=float)), errors="coerce").dropna().to_numpy() * scale
        entry = {"observable": name, "column": col, "unit": unit, "small_values": a.tolist(), "large_values": b.tolist(),
                 "small_n": len(a), "small_mean": float(a.mean()) if len(a) else None,
                 "small_ci95_half_width": t_interval(a).half_width if len(a) > 1 else None,
                 "small_sd": float(a.std(ddof=1)) if len(a) > 1 else None}
        entry["large_minus_small_in_sd"] = [float((v - a.mean()) / entry["small_sd"]) for v in b] \
            if entry["small_sd"] else []
        out.append(entry)
    return out


def markdown(entries: list[dict], small: pd.DataFrame, large: pd.DataFrame) -> str:
    def fmt(v):
        return "n/a" if v is None or not math.isfinite(v) else f"{v:.3g}"

    lines = ["| observable | unit | small pile, mean +/- 95% (n) | paper-size run(s) | difference (small pile's SDs) |",
             "|---|---|---|---|---|"]
    for e in entries:
        small_txt = (f"{fmt(e['small_mean'])} +/- {fmt(e['small_ci95_half_width'])} (n = {e['small_n']})"
                     if e["small_n"] > 1 else (f"{fmt(e['small_mean'])} (n = 1)" if e["small_n"] else "n/a"))
        lines.append(f"| {e['observable']} | {e['unit']} | {small_txt} | "
                     f"{', '.join(fmt(v) for v in e['large_values']) or 'n/a'} | "
                     f"{', '.join(f'{d:+.1f}' for d in e['large_minus_small_in_sd']) or 'n/a'} |")
    drift = ("The slope's drift over the steady window (least squares, deg/cycle): small pile "
             + ", ".join(f"{v:+.3f}" for v in small["beta_drift_deg_per_cycle"]) + "; paper size "
             + ", ".join(f"{v:+.3f}" for v in large["beta_drift_deg_per_cycle"])
             + " (a run bound to fewer cycles than its until_steady check needs may still be rising).\n\n")
    cost = drift + (f"Small pile: {len(small)} runs, {int(small['grains'].median()) if len(small) else 0} grains, "
            f"median {small['core_s'].median():.0f} core-s per run; paper size: "
            + ", ".join(f"{int(r.grains)} grains, {r.core_s:.0f} core-s ({r.n_cycles:.0f} cycles)" for r in large.itertuples()))
    return "\n".join(lines) + "\n\n" + cost + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", action="store_true")
    args = ap.parse_args()
    small, large = rows_of("campaign"), rows_of("campaign-scale")
    entries = compare(small, large)
    text = markdown(entries, small, large)
    print(text)
    if args.write:
        head = ("# Scale check: the campaign's pile at the paper's size\n\n"
                "Written by `.venv/bin/python bench/scale_check.py --write` from the result files of the studies "
                "`campaign` (`runs/results/campaign/`) and `campaign-scale` (`runs/results/campaign-scale/`): "
                "the same grains, contact model and numerics (2% overlap budget: the stiffness follows "
                "each pile's depth), stroke 20 mm, flat start, no lid, until steady over 20 cycles (the "
                "paper-size run bound to 21 cycles, one check: `campaign-scale.toml`). "
                "Lengths are in mm: the paper-size pile is 2.3 times deeper, so at the same stroke "
                "x0/h0 is 0.087 against 0.2.\n\n")
        write_text_atomic(DOC, head + text)
        write_text_atomic(DOC.with_suffix(".json"), json.dumps(
            {"small": "campaign", "large": "campaign-scale", "stroke_m": STROKE_M,
             "large_runs": large["run_id"].tolist(), "numbers": entries}, indent=1, default=float) + "\n")
        print(f"written: {DOC}")


if __name__ == "__main__":
    main()
