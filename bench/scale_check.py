"""The campaign's scale check: its pile at the paper's size (`campaign-scale`, 0.5 x 0.23 m) against
the campaign's 0.21 x 0.1 m pile at the same stroke and start (flat, free, base material, 20 mm),
observable by observable, from the two studies' result files alone. Each small-pile ensemble is
given as mean +/- Student-t 95% with n; the paper-size runs one by one, and the difference in units
of the small pile's run-to-run SD (with one paper-size run, that is all a comparison can say:
no interval for the large pile's own scatter).

At the same stroke the two piles differ in x0/h0. The second comparison holds x0/h0 fixed: the small
pile's sweep read at the paper-size pile's x0/h0 (a least-squares line through its runs at the two
strokes around it, against log x0: of log y for a positive magnitude, of y for an angle or a share,
`analysis.reports.scale`), its lengths scaled by the ratio of the depths. Were the pile
self-similar in h0 (the grain size not mattering), the two would agree to within the line's
scatter; what differs measures the grain size's effect at the paper's size.

    .venv/bin/python bench/scale_check.py            # prints the Markdown table
    .venv/bin/python bench/scale_check.py --write    # and writes docs/campaign-scale-check.md (+ .json)
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import matplotlib
import numpy as np
import pandas as pd

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from analysis.io.atomic import atomic_path, write_text_atomic
from analysis.physics.statistics import t_interval
from analysis.reports.lid import OBSERVABLES
from analysis.reports.localisation import slope_drift
from analysis.reports.records import from_record
from analysis.reports.scale import at_relative_stroke
from liggghts_driver.flows.reproduce import roles
from liggghts_driver.study import load_study, study_records
from liggghts_driver.study.results import core_s_all_attempts

STUDIES = Path("liggghts_driver/flows/studies")
DOC = Path("docs/campaign-scale-check.md")
FIGURE = Path("docs/figures/campaign-scale/slope_per_cycle.png")
STROKE_M = 0.02
# the observables compared (names, units and scales: analysis.reports.lid.OBSERVABLES)
COMPARED = ("n_cycles", "beta_steady_deg", "alpha_push_deg", "alpha_pull_deg", "P_max_rel_steady", "speed",
            "roll_flux", "flux_wall", "flux_surface", "flux_band", "bulk_flux_share", "D_xx", "peclet_flowing")


def rows_of(study_name: str) -> tuple[pd.DataFrame, dict]:
    """One row per recorded run of the study's stroke sweep (flat, free, base material: `roles`),
    with its stroke, nominal depth and cost; and each run's per-cycle series by run id."""
    study = load_study(STUDIES / f"{study_name}.toml")
    table = roles(study).set_index("run_id")
    chosen = table.index[table["sweep"]]
    records, _ = study_records(study)
    rows, per_cycle = [], {}
    for run_id, rec in records.items():
        if run_id not in chosen or "measured" not in rec:
            continue
        row, per_cycle[run_id], _ = from_record(rec["measured"])
        rows.append({"run_id": run_id, "amplitude_m": table.at[run_id, "amplitude_m"],
                     "h0_nominal_m": table.at[run_id, "h0_nominal_m"], "grains": rec.get("grains"),
                     "core_s": core_s_all_attempts(rec), **row})
    if not rows:
        raise SystemExit(f"{study_name}: no run of its stroke sweep has a result file under runs/results/{study_name}/")
    table = pd.DataFrame(rows)
    return table.assign(beta_drift_deg_per_cycle=slope_drift(per_cycle, table)), per_cycle


def slope_figure(sweep: pd.DataFrame, large: pd.DataFrame, per_cycle: dict, path: Path = FIGURE) -> Path:
    """The slope per cycle of each paper-size run against the small pile's, mean +/- SD per cycle
    of each stroke over the cycles 3 or more of its runs reached, cycles counted alike (at the same
    x0/h0 a self-similar pile takes as many)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for stroke, group in sweep.groupby("amplitude_m"):
        beta = pd.concat([per_cycle[r]["beta_deg"] for r in group["run_id"]], axis=1)
        beta = beta[beta.notna().sum(axis=1) >= 3]   # the cycles that 3 or more of its runs reached
        mean, sd = beta.mean(axis=1), beta.std(axis=1)
        line, = ax.plot(mean.index, mean, lw=1, label=f"0.21 x 0.1 m, x0 = {stroke * 1e3:g} mm (x0/h0 = "
                        f"{stroke / group['h0_nominal_m'].median():.3g}), mean +/- SD of {len(group)}")
        ax.fill_between(mean.index, mean - sd, mean + sd, color=line.get_color(), alpha=0.15, lw=0)
    for r in large.itertuples():
        beta = per_cycle[r.run_id]["beta_deg"]
        ax.plot(beta.index, beta, "k-", lw=2, label=f"0.5 x 0.23 m, x0 = {r.amplitude_m * 1e3:g} mm (x0/h0 = "
                f"{r.amplitude_m / r.h0_nominal_m:.3g})")
        ax.axvspan(r.steady_from_cycle, beta.index.max(), color="k", alpha=0.06, lw=0)
    ax.set_xlabel("cycle")
    ax.set_ylabel("free-surface slope near the wall (deg)")
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)
    return path


def at_stroke(rows: pd.DataFrame, stroke_m: float = STROKE_M) -> pd.DataFrame:
    return rows[np.isclose(rows["amplitude_m"], stroke_m)].reset_index(drop=True)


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


def relative_markdown(entries: list[dict], where: dict) -> str:
    if not entries:
        return (f"The small pile's sweep does not reach x0/h0 = {where['x0_over_h0']:.3f} "
                f"(x0 = {where['small_stroke_m'] * 1e3:.1f} mm on it): no comparison at the same x0/h0.\n")
    lo, hi = (v * 1e3 for v in where["small_strokes_m"])
    lines = [f"At the same x0/h0 = {where['x0_over_h0']:.3f}: the small pile read at x0 = "
             f"{where['small_stroke_m'] * 1e3:.1f} mm through its runs at {lo:g} and {hi:g} mm, its lengths "
             f"scaled by h0 = {where['h0_large_m'] * 1e3:g} / {where['h0_small_m'] * 1e3:g} mm to the power a pile "
             "self-similar in h0 gives each (speed 1, roll flux and D 2; 1 for the fluxes through the 3 D "
             "layers along the wall, the surface and the band, whose thickness is the grains'); the difference "
             "is in units of the line's residual SD, on log y for a magnitude. The last column is the power of h0 that would carry the small pile's value "
             "onto the paper-size run (95%: the line's interval only; one run has no scatter of its own).", "",
             "| observable | unit | small pile at that x0/h0, scaled (95%, n) | paper-size run(s) | "
             "difference (residual SDs) | h0 power assumed | h0 power that matches |", "|---|---|---|---|---|---|---|"]
    for e in entries:
        lo_v, hi_v = e["small_ci95"]
        matching = ", ".join(f"{m:.2f} ({lo_m:.2f} to {hi_m:.2f})" for lo_m, m, hi_m in e["matching_h0_power"])
        lines.append(f"| {e['observable']} | {e['unit']} | {e['small_at_x0_over_h0']:.3g} ({lo_v:.3g} to "
                     f"{hi_v:.3g}, n = {e['n']}) | {', '.join(f'{v:.3g}' for v in e['large_values']) or 'n/a'} | "
                     f"{', '.join(f'{d:+.1f}' for d in e['large_minus_small_in_sd']) or 'n/a'} | "
                     f"{e['h0_power'] if e['on_log'] else '-'} | "
                     f"{matching or '-'} |")
    return "\n".join(lines) + "\n"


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
    (sweep, small_cycles), (large, large_cycles) = rows_of("campaign"), rows_of("campaign-scale")
    small, large = at_stroke(sweep), at_stroke(large)
    entries = compare(small, large)
    relative, where = at_relative_stroke(sweep, large, STROKE_M)
    text = markdown(entries, small, large) + "\n" + relative_markdown(relative, where)
    print(text)
    if args.write:
        head = ("# Scale check: the campaign's pile at the paper's size\n\n"
                "Written by `.venv/bin/python bench/scale_check.py --write` from the result files of the studies "
                "`campaign` (`runs/results/campaign/`) and `campaign-scale` (`runs/results/campaign-scale/`): "
                "the same grains, contact model and numerics (2% overlap budget: the stiffness follows "
                "each pile's depth), stroke 20 mm, flat start, no lid, until steady over 20 cycles (the "
                "paper-size run within the bound of `campaign-scale.toml`: its cycles are the table's first row). "
                "Lengths are in mm: the paper-size pile is 2.3 times deeper, so at the same stroke "
                "x0/h0 is 0.087 against 0.2.\n\n")
        figure = slope_figure(sweep, large, {**small_cycles, **large_cycles})
        text += (f"\n![The slope per cycle of the paper-size run (black; its steady window shaded) against the "
                 f"small pile's strokes (mean +/- SD per cycle)]({figure.relative_to(DOC.parent)})\n")
        write_text_atomic(DOC, head + text)
        write_text_atomic(DOC.with_suffix(".json"), json.dumps(
            {"small": "campaign", "large": "campaign-scale", "stroke_m": STROKE_M,
             "large_runs": large["run_id"].tolist(), "numbers": entries,
             "same_x0_over_h0": {**where, "numbers": relative}}, indent=1, default=float) + "\n")
        print(f"written: {DOC}")


if __name__ == "__main__":
    main()
