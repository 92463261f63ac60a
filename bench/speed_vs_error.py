"""Speed against error: run the study runs/studies/speed-vs-error.toml (an ensemble of seeds per
setting) and compare every setting with the most faithful one (its first [[runs]] entry).

For each observable the error of a setting is the difference of its ensemble mean from the
reference's, with the standard error of that difference, both in units of the reference's
run-to-run standard deviation; the cost is the median wall time per run, its ratio to the
default in-plane model's, the particle-steps per second (LIGGGHTS' spheres) and the grain-steps
per second (a cylinder of the `cylinders` model is several spheres). Prints the table (Markdown) and writes docs/figures/speed-vs-error.png.

    .venv/bin/python bench/speed_vs_error.py [--workers 2]
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from liggghts_driver.study import load_study, run_study  # noqa: E402

STUDY = Path("runs/studies/speed-vs-error.toml")
DEFAULT_SETTING = "kind=inplane"  # the cost ratios are to this setting
OBSERVABLES = {  # metric column -> label
    "metrics.P_max_N": "P max, last cycle (N)",
    "metrics.beta_deg": "slope after the last cycle (deg)",
    "metrics.mean_speed": "mean convection (m/cycle)",
    "metrics.D_xx": "D_xx (m^2/cycle)",
}


def setting_label(overrides: dict) -> str:
    rest = {k.split(".")[-1]: v for k, v in overrides.items() if k != "model.seed"}
    return ", ".join(f"{k}={v}" for k, v in rest.items()) or "base"


def compare(df: pd.DataFrame) -> pd.DataFrame:
    df = df[df["status"] == "done"].copy()
    df["setting"] = [setting_label(json.loads(o)) for o in df["overrides"]]
    order = list(dict.fromkeys(df["setting"]))
    ref = df[df["setting"] == order[0]]
    rows = []
    for name in order:
        g = df[df["setting"] == name]
        spheres = g["spheres_per_grain"] if "spheres_per_grain" in g else 1
        row = {"setting": name, "runs": len(g), "wall_s": g["wall_s"].median(),
               "particle_steps_per_s": g["particle_steps_per_s"].median(),
               "grain_steps_per_s": (g["particle_steps_per_s"] / spheres).median()}
        for col, label in OBSERVABLES.items():
            spread = ref[col].std(ddof=1)
            diff = g[col].mean() - ref[col].mean()
            se = math.sqrt(g[col].var(ddof=1) / len(g) + ref[col].var(ddof=1) / len(ref))
            row[col] = g[col].mean()
            row[col + ".sd"] = g[col].std(ddof=1)
            row[col + ".err"] = diff / spread
            row[col + ".err_se"] = se / spread
        row["max_abs_err"] = max(abs(row[c + ".err"]) for c in OBSERVABLES)
        rows.append(row)
    out = pd.DataFrame(rows)
    out["speedup"] = out["wall_s"].iloc[0] / out["wall_s"]
    default = out.loc[out["setting"] == DEFAULT_SETTING, "wall_s"]
    out["cost_vs_default"] = out["wall_s"] / default.iloc[0] if len(default) else float("nan")
    return out


def with_spheres_per_grain(df: pd.DataFrame, study) -> pd.DataFrame:
    """The spheres of one grain of each run (1 for the sphere models), from its manifest."""
    from liggghts_driver.runner import read_manifest

    study_dir = study.directory()
    df = df.copy()
    df["spheres_per_grain"] = [((read_manifest(study_dir / rid) or {}).get("derived") or {}).get("spheres_per_grain", 1)
                               for rid in df["run_id"]]
    return df


def figure(table: pd.DataFrame, path: Path) -> None:
    fig, ax = plt.subplots(figsize=(9, 5))
    for _, r in table.iterrows():
        errs = [abs(r[c + ".err"]) for c in OBSERVABLES]
        k = int(np.argmax(errs))
        ax.errorbar(r["wall_s"], r["max_abs_err"], yerr=r[list(OBSERVABLES)[k] + ".err_se"], fmt="o", capsize=3)
        ax.annotate(r["setting"], (r["wall_s"], r["max_abs_err"]), fontsize=7, xytext=(4, 4),
                    textcoords="offset points")
    ax.set_xscale("log")
    ax.set_xlim(table["wall_s"].min() / 1.5, table["wall_s"].max() * 4)
    ax.set_xlabel("median wall time per run (s)")
    ax.set_ylabel("largest |error| over the observables\n(reference run-to-run SDs)")
    ax.axhline(1, color="grey", lw=0.8, ls="--")
    ax.set_title("speed against error (ensembles of 4 seeds)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def markdown(table: pd.DataFrame) -> str:
    head = ("| setting | runs | wall s (median) | cost vs in-plane | particle-steps/s | grain-steps/s | speedup | "
            + " | ".join(f"{label}: mean, error (SDs)" for label in OBSERVABLES.values()) + " |")
    lines = [head, "|" + "---|" * (7 + len(OBSERVABLES))]
    for _, r in table.iterrows():
        cells = [r["setting"], str(r["runs"]), f"{r['wall_s']:.1f}", f"{r['cost_vs_default']:.2f}",
                 f"{r['particle_steps_per_s']:.3g}", f"{r['grain_steps_per_s']:.3g}", f"{r['speedup']:.2f}"]
        cells += [f"{r[c]:.3g}, {r[c + '.err']:+.2f} +/- {r[c + '.err_se']:.2f}" for c in OBSERVABLES]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--no-run", action="store_true", help="only tabulate the finished runs")
    args = ap.parse_args()
    study = load_study(STUDY)
    if not args.no_run:
        run_study(study)
    from liggghts_driver.study import summary_table

    table = compare(with_spheres_per_grain(summary_table(study), study))
    figure(table, Path("docs/figures/speed-vs-error.png"))
    print(markdown(table))


if __name__ == "__main__":
    main()
