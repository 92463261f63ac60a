"""Speed against error: run a speed-against-error study (an ensemble of seeds per setting; its first
[[runs]] entry is the reference) and compare every setting with the reference, from the study's
result files (`runs/results/<study>/<run id>.json`) alone.

For each observable the error of a setting is the difference of its ensemble mean from the
reference's, in units of the reference's run-to-run standard deviation, with the Student-t 95%
interval of that difference (Welch's degrees of freedom) in the same unit; the cost is the median
LIGGGHTS wall time per run and core-seconds per cycle, its ratio to the reference's, the
particle-steps per second (LIGGGHTS' spheres) and the grain-steps per second (a cylinder of the
`cylinders` model is several spheres). The observables are those of the steady window (the last
half of the cycles, `analysis.reports.measurements.measure_run`). Prints the table (Markdown) and
writes docs/figures/<study>.png and docs/<study>.json (the table, machine-readable).

    .venv/bin/python bench/speed_vs_error.py --study runs/studies/speed-vs-error-1000.toml   # runs what is missing
    .venv/bin/python bench/speed_vs_error.py --study runs/studies/speed-vs-error-1000.toml --no-run
"""
from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy import stats  # noqa: E402

from analysis.io.store import jsonable  # noqa: E402
from analysis.physics.design import pooled_sd  # noqa: E402
from analysis.reports.records import measured_record  # noqa: E402
from liggghts_driver.derived import MAX_OVERLAP  # noqa: E402
from liggghts_driver.flows.postprocess import after_run  # noqa: E402
from liggghts_driver.runfolder import hdf5_path  # noqa: E402
from liggghts_driver.scene import scene_from_dict  # noqa: E402
from liggghts_driver.study import load_study, run_study, study_records, update_records  # noqa: E402

STUDY = Path("runs/studies/speed-vs-error-1000.toml")
OBSERVABLES = {  # measured steady-window column -> label
    "P_max_N_steady": "P max, steady (N)",
    "beta_steady_deg": "steady slope (deg)",
    "speed": "convection speed (m/cycle)",
    "roll_flux": "roll flux (m^2/cycle)",
    "D_xx": "D_xx (m^2/cycle)",
}


# the knobs whose settings trade cost for fidelity, and which way is the more faithful
FAITHFUL = {"numerics.max_overlap": min, "numerics.rayleigh_fraction": min, "bulldozer.period_s": max}


def scene_values(recorded: dict) -> dict:
    """The knobs' values (FAITHFUL and numerics.np) a recorded scene ran with: its defaults where
    it is silent, the default overlap budget where it leaves the budget unset."""
    scene = scene_from_dict(recorded)
    out = {k: getattr(getattr(scene, k.split(".")[0]), k.split(".")[1]) for k in (*FAITHFUL, "numerics.np")}
    out["numerics.max_overlap"] = out["numerics.max_overlap"] or MAX_OVERLAP
    return out


def setting_label(overrides: dict) -> str:
    rest = {k.split(".")[-1]: v for k, v in overrides.items() if k != "model.seed"}
    return ", ".join(f"{k}={v}" for k, v in rest.items()) or "base"


def runs_table(study) -> pd.DataFrame:
    """One row per recorded run: setting, cost and the steady-window observables."""
    records, _ = study_records(study)
    rows = []
    for run_id, rec in records.items():
        cost = rec.get("cost") or {}
        row = {"run_id": run_id, "setting": setting_label(rec["overrides"]), **cost,
               **scene_values(rec["scene"]),
               "cycles": cost.get("cycles"),
               "spheres_per_grain": (rec.get("derived") or {}).get("spheres_per_grain", 1)}
        row.update({k: (np.nan if v is None else v) for k, v in (rec.get("measured") or {}).get("row", {}).items()
                    if k in OBSERVABLES})
        rows.append(row)
    df = pd.DataFrame(rows)
    order = list(dict.fromkeys(setting_label(r.overrides) for r in study.runs))
    df["setting"] = pd.Categorical(df["setting"], categories=order, ordered=True)
    return df.sort_values(["setting", "run_id"])


def welch(a: pd.Series, b: pd.Series) -> tuple[float, float]:
    """Difference of means a - b and the half-width of its Student-t 95% interval (Welch)."""
    ci = stats.ttest_ind(a.dropna(), b.dropna(), equal_var=False).confidence_interval(0.95)
    return float((ci.low + ci.high) / 2), float((ci.high - ci.low) / 2)


def compare(df: pd.DataFrame, reference: str | None = None, pooled: bool = False) -> pd.DataFrame:
    """Per setting: cost, and per observable the mean, the SD and the error against the reference
    (the first setting, or `reference`) in the reference's SDs (`pooled`: in the SD pooled over
    the settings of `df`, steadier than one ensemble's), with its t 95% half-width."""
    settings = [s for s in df["setting"].cat.categories if (df["setting"] == s).any()]
    ref = df[df["setting"] == (reference or settings[0])]
    spreads = {col: (pooled_sd(g[col] for _, g in df.groupby("setting", observed=True))[0] if pooled
                     else ref[col].std(ddof=1)) for col in OBSERVABLES}
    rows = []
    for name in settings:
        g = df[df["setting"] == name]
        core_per_cycle = g["core_s"] / g["cycles"]
        row = {"setting": name, "runs": len(g), "wall_s": g["wall_s"].median(),
               "core_s_per_cycle": core_per_cycle.median(),
               "particle_steps_per_s": g["particle_steps_per_s"].median(),
               "grain_steps_per_s": (g["particle_steps_per_s"] / g["spheres_per_grain"]).median()}
        for col in OBSERVABLES:
            spread = spreads[col]
            diff, half = welch(g[col], ref[col]) if len(g) > 1 and len(ref) > 1 else (np.nan, np.nan)
            row[col] = g[col].mean()
            row[col + ".sd"] = g[col].std(ddof=1)
            row[col + ".err"] = diff / spread
            row[col + ".err_ci"] = half / spread
        row["max_abs_err"] = max(abs(row[c + ".err"]) for c in OBSERVABLES)
        rows.append(row)
    out = pd.DataFrame(rows)
    out["cost_vs_ref"] = out["core_s_per_cycle"] / out["core_s_per_cycle"].iloc[0]
    return out


def knob_verdicts(df: pd.DataFrame) -> list[dict]:
    """Per knob of FAITHFUL: the settings that move only it from the first setting (that one
    included), each against the most faithful of them (errors in the run-to-run SD pooled over
    them), and the cheapest whose every observable lies within 1 SD of it (the point estimate;
    the t 95% half-width says how well that is resolved)."""
    first = df[df["setting"] == df["setting"].cat.categories[0]].iloc[0]
    out = []
    for knob, most in FAITHFUL.items():
        others = [k for k in (*FAITHFUL, "numerics.np") if k != knob]
        fam = df[np.logical_and.reduce([df[k] == first[k] for k in others])]
        values = sorted(fam[knob].dropna().unique())
        if len(values) < 2:
            continue
        faithful = most(values)
        ref = fam.loc[fam[knob] == faithful, "setting"].iloc[0]
        table = compare(fam.assign(setting=fam["setting"].cat.remove_unused_categories()), reference=ref, pooled=True)
        table["value"] = [fam.loc[fam["setting"] == s, knob].iloc[0] for s in table["setting"]]
        within = table[table["max_abs_err"] <= 1.0]
        choice = within.sort_values("core_s_per_cycle").iloc[0] if len(within) else None
        out.append({"knob": knob, "most_faithful": faithful, "reference_setting": str(ref),
                    "settings": table.astype({"setting": str}).to_dict(orient="records"),
                    "cheapest_within_1_sd": None if choice is None else choice["value"]})
    return out


def verdict_markdown(verdicts: list[dict]) -> str:
    lines = []
    for v in verdicts:
        lines.append(f"\n{v['knob']}: against the most faithful {v['most_faithful']:g} "
                     f"(errors in run-to-run SDs pooled over these settings, Welch t 95%)")
        for r in v["settings"]:
            errs = ", ".join(f"{OBSERVABLES[c].split(' (')[0]} {r[c + '.err']:+.2f} +/- {r[c + '.err_ci']:.2f}"
                             for c in OBSERVABLES)
            lines.append(f"- {r['value']:g}: {r['core_s_per_cycle']:.2f} core-s/cycle, largest |error| "
                         f"{r['max_abs_err']:.2f} ({errs})")
        lines.append(f"- cheapest within 1 SD on every observable: {v['cheapest_within_1_sd']}")
    return "\n".join(lines)


def figure(table: pd.DataFrame, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(9, 5))
    for _, r in table.iterrows():
        errs = [abs(r[c + ".err"]) for c in OBSERVABLES]
        k = int(np.argmax(errs))
        ax.errorbar(r["core_s_per_cycle"], r["max_abs_err"], yerr=r[list(OBSERVABLES)[k] + ".err_ci"],
                    fmt="o", capsize=3)
        ax.annotate(f"{r['setting']} (n = {r['runs']})", (r["core_s_per_cycle"], r["max_abs_err"]),
                    fontsize=7, xytext=(4, 4), textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlim(table["core_s_per_cycle"].min() / 1.5, table["core_s_per_cycle"].max() * 4)
    ax.set_xlabel("median core-seconds per cycle")
    ax.set_ylabel("largest |error| over the observables\n(reference run-to-run SDs, t 95%)")
    ax.axhline(1, color="grey", lw=0.8, ls="--")
    ax.set_title("speed against error (steady window)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def markdown(table: pd.DataFrame) -> str:
    head = ("| setting | runs | wall s (median) | core-s per cycle | cost vs reference | particle-steps/s | "
            + " | ".join(f"{label}: mean, error (SDs, t 95%)" for label in OBSERVABLES.values()) + " |")
    lines = [head, "|" + "---|" * (6 + len(OBSERVABLES))]
    for _, r in table.iterrows():
        cells = [str(r["setting"]), str(r["runs"]), f"{r['wall_s']:.0f}", f"{r['core_s_per_cycle']:.2f}",
                 f"{r['cost_vs_ref']:.2f}", f"{r['particle_steps_per_s']:.3g}"]
        cells += [f"{r[c]:.3g}, {r[c + '.err']:+.2f} +/- {r[c + '.err_ci']:.2f}" for c in OBSERVABLES]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def measure(folder: Path) -> dict:
    """The steady-window numbers of a run (none for a run not post-processed: no HDF5 file)."""
    path = hdf5_path(folder)
    return measured_record(path, figures=False) if path.is_file() else {}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--study", type=Path, default=STUDY)
    ap.add_argument("--no-run", action="store_true", help="only tabulate the recorded runs")
    ap.add_argument("--workers", type=int, help="LIGGGHTS runs at a time (default: the study's [cluster])")
    args = ap.parse_args()
    study = load_study(args.study)
    if args.workers:
        study = dataclasses.replace(study, cluster=dataclasses.replace(study.cluster, workers=args.workers))
    if not args.no_run:
        # ingest and analysis (the measurements read the HDF5 file); every run settles its own pile,
        # so that the runs go in the study's order (runs waiting for a shared pile would go last)
        run_study(study, after=after_run, reuse_packing=False)
    update_records(study, measure=measure)  # finished runs without an HDF5 file are left out
    df = runs_table(study)
    table = compare(df)
    verdicts = knob_verdicts(df)
    figure(table, Path("docs/figures") / f"{study.name}.png")
    summary = {"study": study.name, "study_file": str(args.study), "runs_recorded": len(df),
               "runs_planned": len(study.runs), "reference": str(table["setting"].iloc[0]),
               "errors": "(mean - reference mean) / reference SD, +/- Welch t 95% half-width in the same unit",
               "settings": jsonable(table.astype({"setting": str}).to_dict(orient="records")),
               "knobs": jsonable(verdicts)}
    Path("docs", f"{study.name}.json").write_text(json.dumps(summary, indent=1) + "\n")
    print(f"{study.name}: {len(df)} of {len(study.runs)} runs recorded")
    print(markdown(table))
    print(verdict_markdown(verdicts))


if __name__ == "__main__":
    main()
