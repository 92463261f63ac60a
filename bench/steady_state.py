"""Cycles to the steady state: run the study runs/studies/steady-state.toml (an ensemble of seeds
per initial free-surface slope; finished runs are reused) and, per start, estimate the steady
slope and peak push force with their uncertainties and the cycles it takes to reach them
(analysis.physics.transient.steady_state). Prints Markdown tables and writes docs/figures/steady-state.png.

    .venv/bin/python bench/steady_state.py [--no-run] [--band-sd 1.0] [--smooth 3]
"""
from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from analysis.physics import coulomb  # noqa: E402
from analysis import read_analysis  # noqa: E402
from analysis.physics.transient import (ensemble, ensemble_stats, fit_exponential,  # noqa: E402
                                peak_force_per_cycle, slope_per_cycle, steady_state)
from liggghts_driver.flows.box import bulk_wall_friction  # noqa: E402
from liggghts_driver.runfolder import hdf5_path  # noqa: E402
from liggghts_driver.study import DEFAULT_ROOT, load_study, run_study, summary_table  # noqa: E402

STUDY = Path("runs/studies/steady-state.toml")
FIGURE = Path("docs/figures/steady-state.png")
SEED = "model.seed"
STEADY_FRACTION = 1 / 3
# observable -> (label, series of one run from its /analysis)
OBSERVABLES = {
    "beta": ("slope beta (deg)", lambda a: slope_per_cycle(a["surface"]["series"])),
    "P_max": ("peak push P_max (N)", lambda a: peak_force_per_cycle(a["force"], "P_max_N")),
    "P_rel": ("P_max / (rho g h0^2/2 L)", lambda a: peak_force_per_cycle(a["force"], "P_max_rel")),
    "h0": ("h0 at the wall (m)", lambda a: slope_per_cycle(a["surface"]["series"],
                                                          column="h_wall_m")),
}


def theory(study) -> tuple[float, coulomb.CyclicSolution]:
    """beta_cyclic of analysis.physics.coulomb for the base scene's macroscopic friction angles."""
    scene = study.runs[0].scene
    phi_w = bulk_wall_friction(scene)
    solution = coulomb.cyclic_solution(scene.material.bulk_friction_deg, phi_w)
    return phi_w, solution


def start_of(run) -> tuple[float, float]:
    """(initial slope, deg; initial height at the wall, m) of a run of the study."""
    return run.scene.geometry.initial_slope_deg, run.scene.geometry.height_m


def label(start: tuple[float, float]) -> str:
    return f"{start[0]:g} deg, h0 {1e3 * start[1]:g} mm"


def tables(study, root=DEFAULT_ROOT) -> tuple[dict, pd.DataFrame]:
    """{(slope, height): {observable: table cycles x seeds}} from the finished runs, in the
    study's order, and the summary of the finished runs with their start."""
    summary = summary_table(study, root)
    start = {r.id: start_of(r) for r in study.runs}
    done = summary[summary["status"] == "done"].copy()
    done["start"] = done["run_id"].map(start)
    out: dict = {}
    for _, row in done.iterrows():
        seed = json.loads(row["overrides"])[SEED]
        h5 = hdf5_path(study.directory(root) / row["run_id"])
        analysis = read_analysis(h5)
        for name, (_, get) in OBSERVABLES.items():
            out.setdefault(row["start"], {}).setdefault(name, {})[f"seed={seed}"] = get(analysis)
    return {s: {k: ensemble(v) for k, v in obs.items()} for s, obs in out.items()}, done


def steady(per_start: dict, band_sd: float, smooth: int) -> pd.DataFrame:
    rows = []
    for start, obs in per_start.items():
        if obs["beta"].shape[1] < 2:
            print(f"start {label(start)}: fewer than 2 finished runs, left out")
            continue
        row = {"start": start, "label": label(start), "runs": obs["beta"].shape[1]}
        for name, table in obs.items():
            s = steady_state(table, steady_fraction=STEADY_FRACTION, band_sd=band_sd,
                             smooth=smooth, n_boot=2000)
            stats = ensemble_stats(table)
            fit = fit_exponential(stats["mean"], stats["sem"])
            first = table.iloc[0]
            row |= {f"{name}.{k}": v for k, v in (
                ("value", s.value), ("err", s.value_err), ("sd_run", s.sd_run),
                ("band", s.band), ("n", s.n_steady), ("n_lo", s.n_steady_range[0]),
                ("n_hi", s.n_steady_range[1]), ("p_not", s.p_not_reached),
                ("drift", s.drift), ("drift_err", s.drift_err), ("reached", s.reached),
                ("window", s.window), ("tau", fit["tau"]), ("tau_err", fit["tau_err"]),
                ("first", first.mean()), ("first_sd", first.std(ddof=1)),
                ("first_cycle", int(table.index[0])))}
        rows.append(row)
    return pd.DataFrame(rows)


def _pm(v, e, fmt=".3g"):
    return f"{v:{fmt}} +/- {e:{fmt}}"


def _cycles(r, name):
    if not r[f"{name}.reached"]:
        return f"not reached (drift {r[f'{name}.drift']:+.3g} +/- {r[f'{name}.drift_err']:.2g})"
    hi = r[f"{name}.n_hi"]
    hi = "never" if math.isinf(hi) else f"{hi:.0f}"
    return f"{r[f'{name}.n']:.0f} [{r[f'{name}.n_lo']:.0f}, {hi}]"


def _tau(r, name):
    """Time constant of the exponential fit; '-' when the fit finds no significant transient."""
    t, e = r[f"{name}.tau"], r[f"{name}.tau_err"]
    if math.isnan(t):
        return "-"
    return "< 0.5 (within cycle 1)" if t < 0.5 else _pm(t, e, ".2g")


def markdown(table: pd.DataFrame, grains: dict) -> str:
    head = ("| start: beta0, h0 | runs | grains | slope at cycle 0 (deg) | steady slope (deg) "
            "| slope: cycles to steady [16-84 %] | slope: tau (cycles) | steady P_max (N) "
            "| P_max: cycles to steady [16-84 %] | P_max: tau (cycles) | steady P_max / "
            "(rho g h0^2/2 L) | steady h0 (mm) |")
    lines = [head, "|" + "---|" * 12]
    for _, r in table.iterrows():
        cells = [r["label"], str(r["runs"]), grains.get(r["start"], "?"),
                 _pm(r["beta.first"], r["beta.first_sd"], ".1f"),
                 f"{_pm(r['beta.value'], r['beta.err'], '.2f')} (SD {r['beta.sd_run']:.2f})",
                 _cycles(r, "beta"), _tau(r, "beta"),
                 f"{_pm(r['P_max.value'], r['P_max.err'], '.3f')} (SD {r['P_max.sd_run']:.3f})",
                 _cycles(r, "P_max"), _tau(r, "P_max"),
                 _pm(r["P_rel.value"], r["P_rel.err"], ".2f"),
                 _pm(1e3 * r["h0.value"], 1e3 * r["h0.err"], ".1f")]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def differences(table: pd.DataFrame) -> str:
    """Steady values of every start against the flat one: difference, its standard error, and
    the difference in flat-start run-to-run SDs."""
    ref = table.iloc[0]
    lines = ["| start: beta0, h0 | steady slope - flat (deg) | in flat SDs | steady P_max - flat (N) "
             "| in flat SDs | P_max / unit - flat | in flat SDs |", "|" + "---|" * 7]
    for _, r in table.iloc[1:].iterrows():
        cells = [r["label"]]
        for name, fmt in (("beta", ".2f"), ("P_max", ".3f"), ("P_rel", ".2f")):
            d = r[f"{name}.value"] - ref[f"{name}.value"]
            se = math.hypot(r[f"{name}.err"], ref[f"{name}.err"])
            cells += [_pm(d, se, fmt), f"{d / ref[f'{name}.sd_run']:+.2f} ({d / se:+.1f} SE)"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def figure(per_start: dict, table: pd.DataFrame, beta_cyclic: float, solution, path: Path) -> None:
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.6))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    panels = (("beta", "slope after n cycles, pulled back (deg)"),
              ("P_max", "peak push force of cycle n (N)"),
              ("P_rel", "peak push / (rho g h0^2/2 L)"))
    for (name, ylabel), ax in zip(panels, axes):
        for i, (start, obs) in enumerate(per_start.items()):
            if label(start) not in set(table["label"]):
                continue
            stats = ensemble_stats(obs[name])
            c = colors[i % len(colors)]
            r = table[table["label"] == label(start)].iloc[0]
            ax.plot(stats.index, stats["mean"], "o-", ms=3, color=c,
                    label=f"start {label(start)} ({int(stats['runs'].iloc[0])} seeds)")
            ax.fill_between(stats.index, stats["mean"] - stats["sd"], stats["mean"] + stats["sd"],
                            color=c, alpha=0.18, lw=0)
            lo, hi = r[f"{name}.window"]
            ax.hlines(r[f"{name}.value"], lo, hi, color=c, lw=2.5)
            if r[f"{name}.reached"]:
                ax.axvline(r[f"{name}.n"], color=c, ls=":", lw=1)
        ax.set_xlabel("cycle n")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].axhline(beta_cyclic, color="k", ls="--", lw=1,
                    label=f"beta_cyclic = {beta_cyclic:.1f} deg (Coulomb)")
    axes[2].axhline(solution.P_passive, color="k", ls="--", lw=1,
                    label=f"Coulomb passive at beta_cyclic: {solution.P_passive:.2f}")
    axes[0].legend(fontsize=7)
    axes[2].legend(fontsize=7)
    fig.suptitle("transient from several initial free surfaces: ensemble mean +/- run-to-run SD; thick "
                 "line: steady value over its window; dotted: cycles to steady state", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-run", action="store_true", help="only tabulate the finished runs")
    ap.add_argument("--band-sd", type=float, default=1.0,
                    help="band half-width in steady-state run-to-run SDs (default 1)")
    ap.add_argument("--smooth", type=int, default=3,
                    help="running mean of the ensemble mean before the band test, cycles (default 3)")
    args = ap.parse_args()
    study = load_study(STUDY)
    phi_w, solution = theory(study)
    beta_cyclic = solution.beta_deg
    starts = sorted({start_of(r)[0] for r in study.runs})
    if not any(abs(s - beta_cyclic) < 0.01 for s in starts):
        raise SystemExit(f"{STUDY}: no start at beta_cyclic = {beta_cyclic:.2f} deg "
                         f"(starts {starts}); update the study file")
    if not args.no_run:
        run_study(study)
    per_start, done = tables(study)
    grains = done.groupby("start")["grains"].agg(lambda g: f"{g.min():.0f}-{g.max():.0f}").to_dict()
    table = steady(per_start, args.band_sd, args.smooth)
    figure(per_start, table, beta_cyclic, solution, FIGURE)
    material = study.runs[0].scene.material
    print(f"Coulomb (phi = {material.bulk_friction_deg:g}, phi_w = {phi_w:g} deg): beta_cyclic = "
          f"{beta_cyclic:.2f} deg, alpha = {solution.alpha_deg:.1f} deg, P_passive = "
          f"{solution.P_passive:.2f} rho g h0^2/2 L")
    print(f"steady window: last third of the cycles; band: +/- {args.band_sd:g} steady-state "
          f"run-to-run SD; ensemble mean smoothed over {args.smooth} cycles\n")
    print(markdown(table, grains))
    print()
    print(differences(table))


if __name__ == "__main__":
    main()
