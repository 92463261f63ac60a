"""Reproduce the paper: run a reproduction study (runs/reproduce/<scale>.toml) on Dask and write
a report (Markdown and figures) that compares the simulations with the Coulomb theory and
answers the paper's open questions with error bars.

The study's runs are sorted into ensembles by what they change (stroke, initial slope, lid,
material); seeds make the ensembles. The stroke sweep is the flat-start, free-surface runs of
the base material; the other comparisons are made at the sweep's largest stroke.
"""
from __future__ import annotations

import dataclasses
import math
import os
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

from .pipeline import after_run
from .study import DEFAULT_ROOT, Study, load_study, read_manifest, run_study

SCALES = ("small", "paper")
STUDY_DIR = Path(__file__).resolve().parent.parent / "runs" / "reproduce"
FIGURES = ("starts.png", "hardening.png", "speed_maps.png", "tracks.png", "push_pull.png",
           "scaling.png", "regions.png")


def study_file(scale: str) -> Path:
    return STUDY_DIR / f"{scale}.toml"


@dataclasses.dataclass
class Collected:
    """The measured runs of a study: `runs` one row per run (role columns, measurements),
    `per_cycle` run id -> per-cycle table, `analyses` run id -> {"full", "steady"} Analyses."""

    study: Study
    runs: pd.DataFrame
    per_cycle: dict
    analyses: dict
    missing: list


def reproduce(study: Study, root=DEFAULT_ROOT, report: Path | None = None, *, scheduler=None,
              run: bool = True, progress=None) -> Path:
    """Run the study's missing runs (unless run=False), measure them, write the report (default
    docs/reproduction.md next to the figures in docs/figures/reproduction/); return its path."""
    if run:
        run_study(study, root, scheduler=scheduler, after=after_run, progress=progress)
    data = collect(study, root)
    report = Path(report) if report is not None else Path("docs/reproduction.md")
    write_report(data, report, root)
    return report


def _material(scene) -> tuple:
    m = scene.material
    return (m.friction_deg, m.wall_friction_deg, m.rolling_friction)


def roles(study: Study) -> pd.DataFrame:
    """What each run of the study varies: stroke, initial slope, lid mass, material, seed."""
    rows = []
    for r in study.runs:
        s = r.scene
        rows.append({"run_id": r.id, "amplitude_m": s.bulldozer.amplitude_m,
                     "initial_slope_deg": s.geometry.initial_slope_deg,
                     "lid_kg": s.lid.mass_kg if s.lid is not None else 0.0,
                     "material": _material(s), "seed": s.model.seed,
                     "friction_deg": s.material.friction_deg,
                     "wall_friction_deg": s.material.wall_friction_deg,
                     "rolling_friction": s.material.rolling_friction,
                     "cycles": s.bulldozer.cycles, "model": _model_text(s),
                     "particle_steps_estimate": _estimate(s)})
    table = pd.DataFrame(rows)
    base = Counter(table["material"]).most_common(1)[0][0]
    table["base_material"] = [m == base for m in table["material"]]
    flat_free = table["base_material"] & (table["initial_slope_deg"] == 0) & (table["lid_kg"] == 0)
    table["sweep"] = flat_free
    ref = table.loc[flat_free, "amplitude_m"].max() if flat_free.any() else table["amplitude_m"].max()
    table["at_ref"] = np.isclose(table["amplitude_m"], ref)
    table["setting"] = [_label(r) for r in table.itertuples()]
    return table


def _label(r) -> str:
    parts = [f"x0 = {r.amplitude_m * 1e3:g} mm"]
    if r.initial_slope_deg:
        parts.append(f"start {r.initial_slope_deg:g} deg")
    if r.lid_kg:
        parts.append(f"lid {r.lid_kg * 1e3:g} g")
    if not r.base_material:
        parts.append(f"rolling {r.rolling_friction:g}, wall friction {r.wall_friction_deg:g} deg")
    return ", ".join(parts)


def _model_text(scene) -> str:
    from .derived import derive

    d = derive(scene)
    return (f"{scene.model.kind}, E = {scene.material.youngs_modulus_pa:.2g} Pa, "
            f"dt = {d.rayleigh_fraction:.2f} t_Rayleigh, T = {scene.bulldozer.period_s:g} s")


def _estimate(scene) -> float:
    from .derived import derive

    return derive(scene).particle_steps_estimate


def collect(study: Study, root=DEFAULT_ROOT) -> Collected:
    """Measure every finished run of the study (analysis.reproduction.measure_run)."""
    from analysis.reproduction import measure_run

    table = roles(study)
    study_dir = study.directory(root)
    rows, per_cycle, analyses, missing = [], {}, {}, []
    for r in table.itertuples():
        folder = study_dir / r.run_id
        manifest = read_manifest(folder) or {}
        if manifest.get("status") != "done" or not (folder / f"{r.run_id}.h5").is_file():
            missing.append(r.run_id)
            continue
        row, cycles, res = measure_run(folder)
        rows.append({"run_id": r.run_id, **row})
        per_cycle[r.run_id], analyses[r.run_id] = cycles, res
    measured = table.merge(pd.DataFrame(rows), on="run_id", how="inner") if rows else table.iloc[:0]
    return Collected(study, measured, per_cycle, analyses, missing)


# ---------------------------------------------------------------------------------------------
# the report

def write_report(data: Collected, path: Path, root=DEFAULT_ROOT) -> None:
    """Figures into <path's folder>/figures/reproduction/, then the Markdown, each written to a
    temporary name and renamed."""
    from analysis.reproduction import ensemble, local_exponents, passive_curve, power_law
    from analysis.theory_cli import predict
    from analysis import reproduction_figures as rf
    from analysis.figures import push_pull_figure, tracks_figure

    if data.runs.empty:
        raise ValueError(f"study {data.study.name}: no finished run to report on "
                         f"({len(data.missing)} missing)")
    runs = data.runs
    fig_dir = path.parent / "figures" / "reproduction"
    fig_dir.mkdir(parents=True, exist_ok=True)
    rel = os.path.relpath(fig_dir, path.parent)
    out = Report(data, root)
    stats = ensemble(runs)

    def mean(setting, col):
        return stats.loc[setting, ("mean", col)] if setting in stats.index else np.nan

    def sem(setting, col):
        return stats.loc[setting, ("sem", col)] if setting in stats.index else np.nan

    ref = runs[runs["at_ref"]]
    sweep = runs[runs["sweep"]]
    ref_flat = ref[ref["sweep"]]
    base_flat_setting = ref_flat["setting"].iloc[0] if len(ref_flat) else None

    # calibration: the first cycle of each material's flat free runs at the reference stroke
    materials = {}
    for is_base, g in ref[(ref["initial_slope_deg"] == 0) & (ref["lid_kg"] == 0)].groupby("base_material"):
        phi = g["calib_phi_from_ratio_deg"].dropna()
        phi_w = float(g["wall_friction_deg"].iloc[0])
        mean_phi = float(phi.mean()) if len(phi) else float("nan")
        materials[bool(is_base)] = {
            "setting": g["setting"].iloc[0], "phi": mean_phi,
            "phi_err": float(phi.std(ddof=1) / math.sqrt(len(phi))) if len(phi) > 1 else float("nan"),
            "phi_w": phi_w, "runs": g,
            "theory": predict(mean_phi, phi_w) if np.isfinite(mean_phi) and 0 < mean_phi < 89 else None}
    base = materials.get(True)
    theory = base["theory"] if base else None
    beta_c = theory["beta_cyclic_deg"] if theory else None

    out.h1(f"Reproduction of Evesque (2005) by simulation: study `{data.study.name}`")
    out.p(f"Written by `embankment reproduce` from the study file `{_display(data.study.path)}` "
          f"({len(runs)} runs measured, {len(data.missing)} missing). Every figure and number below "
          "comes from these runs; an ensemble is the runs of one setting differing only by seed, "
          "reported as mean +/- standard error (SE) unless said otherwise. Forces are in units of "
          "rho_bulk g h0^2/2 times the layer thickness (rho_bulk, h0 measured per run and cycle).")
    out.p("The model's own error (in-plane spheres and the default numerics against the most "
          "faithful setting) is measured in [speed-vs-error.md](speed-vs-error.md); it is "
          "quoted in units of the run-to-run spread, so it adds to the SEs below at most about "
          "the spread of one run.")
    out.runs_table()

    # -- 1. forces at a horizontal surface and failure angles
    out.h2("1. Active and passive force at a horizontal surface, failure angles")
    if base:
        rows = []
        for is_base, m in sorted(materials.items(), reverse=True):
            t, g = m["theory"], m["runs"]
            pp, pa = g["calib_P_passive_rel"], g["calib_P_active_rel"]
            rows.append([m["setting"], f"{m['phi']:.1f} +/- {m['phi_err']:.1f}", f"{m['phi_w']:g}",
                         _pm(pp), f"{t['P_passive']:.2f}" if t else "", _pm(pa),
                         f"{t['P_active']:.2f}" if t else "",
                         _pm(g["alpha_push_first_deg"]), f"{t['alpha_passive_deg']:.1f}" if t else "",
                         _pm(g["alpha_pull_first_deg"]), f"{t['alpha_active_deg']:.1f}" if t else ""])
        out.table(["setting", "phi (deg), calibrated", "phi_w (deg)", "P_passive", "Coulomb",
                   "P_active", "Coulomb", "alpha push (deg)", "Coulomb", "alpha pull (deg)",
                   "Coulomb"], rows)
        out.p("The first push of a flat pile drives it to passive failure and the first pull to "
              "active failure; the forces are the medians over the last 30% of each half cycle "
              "(`analysis.calibration`). phi is calibrated from their ratio with phi_w set to the "
              "contact wall friction, so the *ratio* agrees with Coulomb by construction; the "
              "absolute forces and the failure angles are the test. The failure angle is the "
              "plane through the foot of the wall that best separates the grains that moved "
              "more than a quarter of the stroke (`analysis.surface.failure_angles`).")
        out.caption(ref[(ref["initial_slope_deg"] == 0) & (ref["lid_kg"] == 0)])

    # -- 2. the slope under cycles
    out.h2("2. The slope reached under cycles, from a flatter and a steeper start")
    starts = ref[ref["base_material"] & (ref["lid_kg"] == 0)]
    series, steady_from = {}, {}
    for setting, g in starts.groupby("initial_slope_deg"):
        label = "flat start" if setting == 0 else f"start at {setting:g} deg"
        series[label] = pd.DataFrame({rid: data.per_cycle[rid]["beta_deg"] for rid in g["run_id"]})
        steady_from[label] = int(g["steady_from_cycle"].min())
    if series:
        out.figure(rf.slope_starts_figure(series, beta_c, steady_from), fig_dir / "starts.png", rel,
                   "Free-surface slope near the wall per cycle (phase 0), mean +/- SD of each start",
                   starts)
        rows = [[lab, f"{starts[starts['initial_slope_deg'] == s]['beta_initial_deg'].mean():.1f}",
                 _pm(starts[starts["initial_slope_deg"] == s]["beta_steady_deg"])]
                for lab, s in zip(series, sorted(starts["initial_slope_deg"].unique()))]
        out.table(["start", "beta after settling (deg)", "steady beta (deg)"], rows)
        if beta_c is not None:
            out.p(f"Coulomb's cyclic slope for the calibrated phi = {base['phi']:.1f} deg, phi_w = "
                  f"{base['phi_w']:g} deg is beta_cyclic = {beta_c:.1f} deg "
                  f"(alpha_cyclic = {theory['alpha_cyclic_deg']:.1f} deg).")

    # -- 3. hardening
    out.h2("3. Hardening of the passive force as the slope forms")
    pts = []
    for r in starts.itertuples():
        c = data.per_cycle[r.run_id]
        if "P_max_rel" in c:
            pts.append(pd.DataFrame({"beta_deg": c["beta_deg"], "P_max_rel": c["P_max_rel"],
                                     "label": "flat start" if r.initial_slope_deg == 0 else f"start {r.initial_slope_deg:g} deg"}))
    if pts and theory:
        points = pd.concat(pts).dropna()
        betas = np.linspace(min(points["beta_deg"].min(), 0), max(points["beta_deg"].max(), beta_c or 0) + 2, 120)
        out.figure(rf.hardening_figure(points, betas, passive_curve(base["phi"], base["phi_w"], betas),
                                       {**theory, "phi_deg": base["phi"], "phi_w_deg": base["phi_w"]}),
                   fig_dir / "hardening.png", rel,
                   "Peak push force of every cycle against that cycle's slope; the line is "
                   "Coulomb's passive force P_passive(beta) for the calibrated angles", starts)
        g = ref_flat
        rows = [["first cycle (flat)", _pm(g["P_max_rel_first"]), f"{theory['P_passive']:.2f}"],
                ["steady window", _pm(g["P_max_rel_steady"]),
                 f"{theory['P_passive_cyclic']:.2f} (at beta_cyclic)" if theory["P_passive_cyclic"] else "n/a"]]
        out.table(["flat start, x0 = ref", "P_max measured", "Coulomb P_passive"], rows)
        out.p("Table 1 of the paper predicts that the passive force grows severalfold as the slope "
              "reaches beta_cyclic, while the bulk does not change: the hardening is a change of "
              "shape. The ratio steady / first cycle measured here is "
              f"{_ratio(g['P_max_rel_steady'], g['P_max_rel_first'])}; Coulomb gives "
              f"{theory['P_passive_cyclic'] / theory['P_passive']:.2f}." if theory["P_passive_cyclic"] else "")

    # -- 4. flow pictures
    out.h2("4. The flow: speed maps (Fig. 15), tracks (Fig. 13), push and pull (Fig. 16)")
    amps = sorted(sweep["amplitude_m"].unique())
    if amps:
        first = {a: sweep[sweep["amplitude_m"] == a].sort_values("seed").iloc[0] for a in (amps[0], amps[-1])}
        panels = [(f"x0 = {a * 1e3:g} mm (run {r.run_id}), steady window of {r.n_cycles - r.steady_from_cycle} cycles",
                   data.analyses[r.run_id]["steady"]) for a, r in first.items()]
        out.figure(rf.speed_map_figure(panels), fig_dir / "speed_maps.png", rel,
                   "Mean displacement per cycle over the steady window, smallest and largest "
                   "stroke (one seed each; the ensembles' numbers are in the table below)",
                   pd.DataFrame([r for r in first.values()]))
    lid_runs = ref[ref["lid_kg"] > 0]
    candidates = lid_runs if len(lid_runs) else ref_flat
    if len(candidates):
        track_run = candidates.sort_values("seed").iloc[0]
        out.figure(tracks_figure(data.analyses[track_run.run_id]["full"]), fig_dir / "tracks.png", rel,
                   f"Tracks of grains chosen at fixed points of the pile, {track_run.setting} "
                   f"(run {track_run.run_id}, all {track_run.n_cycles} cycles)", pd.DataFrame([track_run]))
    if len(ref_flat):
        pp_run = ref_flat.sort_values("seed").iloc[0]
        fig = push_pull_figure(data.analyses[pp_run.run_id]["steady"])
        if fig is not None:
            out.figure(fig, fig_dir / "push_pull.png", rel,
                       f"Mean displacement over the push and over the pull, {pp_run.setting} "
                       f"(run {pp_run.run_id}, steady window)", pd.DataFrame([pp_run]))
    rows = []
    for setting, g in runs.groupby("setting", sort=False):
        rows.append([setting, len(g), _pm(g["speed"] * 1e3), _pm(g["w_wall"] * 1e3),
                     _pm(g["u_surface"] * 1e3), _sign_count(g["w_wall"]), _sign_count(g["u_surface"])])
    out.table(["setting", "runs", "speed (mm/cycle)", "w at the wall (mm/cycle)",
               "u at the surface (mm/cycle)", "runs with w_wall < 0", "runs with u_surface < 0"], rows)
    out.p("The paper's roll goes down along the wall (w < 0 in the wall layer, 3 D thick), up "
          "and away from the wall along the shear band, and back toward the wall down the free "
          "surface (u < 0 in the surface layer, 3 D thick). Speeds are means of |mean "
          "displacement per cycle| over the cells of the steady window.")

    # -- 5. open questions
    out.h2("5. Open questions")
    out.h3("How does the convection speed scale with the stroke?")
    if len(amps) >= 2:
        sw = sweep.groupby("amplitude_m")[["speed", "roll_flux", "D_xx"]].agg(["mean", "sem", "count"])
        sw.columns = [a if b == "mean" else f"{a}_{b}" for a, b in sw.columns]
        sw = sw.rename(columns={"speed_count": "n"}).reset_index()
        fits = {q: power_law(sweep["amplitude_m"], sweep[q]) for q in ("speed", "roll_flux")}
        d_fit = power_law(sweep["speed"], sweep["D_xx"])
        out.figure(rf.scaling_figure(sw, fits, sweep, d_fit), fig_dir / "scaling.png", rel,
                   "Convection speed and roll flux against stroke (ensemble mean +/- SE), and the "
                   "diffusion coefficient against the convection speed, one point per run "
                   "(steady windows)", sweep)
        out.table(["x0 (mm)", "x0/h0", "runs", "speed (mm/cycle)", "speed / x0",
                   "roll flux (mm^2/cycle)", "D_xx (mm^2/cycle)"],
                  [[f"{r.amplitude_m * 1e3:g}", f"{r.amplitude_m / _h0(data):.3f}", int(r.n),
                    f"{r.speed * 1e3:.3g} +/- {r.speed_sem * 1e3:.2g}", f"{r.speed / r.amplitude_m:.3g}",
                    f"{r.roll_flux * 1e6:.3g} +/- {r.roll_flux_sem * 1e6:.2g}",
                    f"{r.D_xx * 1e6:.3g} +/- {r.D_xx_sem * 1e6:.2g}"] for r in sw.itertuples()])
        for q, name in (("speed", "convection speed"), ("roll_flux", "roll flux")):
            loc = local_exponents(sw["amplitude_m"], sw[q], sw[q + "_sem"])
            out.p(f"{name.capitalize()}: a power law through all runs gives x0^{fits[q]['exponent']:.2f} +/- "
                  f"{fits[q]['exponent_err']:.2f}; between neighbouring strokes the exponent is "
                  + ", ".join(f"{r.exponent:.2f} +/- {r.exponent_err:.2f} ({r.x_from * 1e3:g} to {r.x_to * 1e3:g} mm)"
                              for r in loc.itertuples()) + ".")
        out.p("The paper predicts an exponent of 2 at small strokes (the shear band does not move "
              "to first order in x0) and 1 at large ones. The speed is the noise-corrected mean "
              "|mean displacement per cycle| over the cells (`analysis.reproduction.cell_speed`); "
              "the roll flux is the largest value of the stream function, the grain area carried "
              "round the roll per cycle (the paper's j).")
        out.h3("How does diffusion scale with the convection speed?")
        out.p(f"Over the sweep's runs D_xx ~ speed^{d_fit['exponent']:.2f} +/- {d_fit['exponent_err']:.2f} "
              f"({d_fit['points']} runs; D is the MSD slope of the displacements about the local "
              "mean flow, `analysis.diffusion`). An exponent of 1 would mean a fixed ratio of "
              "diffusion to convection (a Peclet number independent of the stroke); 2 would mean "
              "each cycle's random step scales with the stroke like the drift.")
    out.h3("Does bulk convection replace localised flow where the theory has no cyclic solution?")
    compare = ref[(ref["initial_slope_deg"] == 0)]
    if compare["setting"].nunique() > 1:
        shares = {}
        for setting, g in compare.groupby("setting", sort=False):
            shares[setting] = {**{f"share_{k}": g[f"share_{k}"].mean() for k in ("wall", "surface", "bulk")},
                               **{f"share_{k}_sem": g[f"share_{k}"].std(ddof=1) / math.sqrt(len(g))
                                  for k in ("wall", "surface", "bulk")}}
        share_table = pd.DataFrame(shares).T
        out.figure(rf.regions_figure(share_table), fig_dir / "regions.png", rel,
                   "Share of the mean flow in the wall layer, the surface layer and the bulk "
                   "(steady window), per setting at the largest stroke", compare)
        rows = []
        for setting, g in compare.groupby("setting", sort=False):
            mat = materials.get(bool(g["base_material"].iloc[0]))
            cyc = ""
            if mat and mat["theory"]:
                cyc = ("none" if mat["theory"]["cyclic_reason"] else f"{mat['theory']['beta_cyclic_deg']:.1f} deg")
            rows.append([setting, f"{mat['phi']:.1f}" if mat else "", cyc, _pm(g["share_bulk"]),
                         _pm(g["speed_bulk"] * 1e3), _pm(g["speed_surface"] * 1e3), _pm(g["beta_steady_deg"])])
        out.table(["setting", "phi (deg)", "beta_cyclic", "bulk share", "bulk speed (mm/cycle)",
                   "surface speed (mm/cycle)", "steady beta (deg)"], rows)
        high = [s for s, m in materials.items() if not s]
        if high and base:
            hm = materials[False]
            from scipy import stats as st
            a = compare[compare["setting"] == base_flat_setting]["share_bulk"]
            b = compare[compare["setting"] == hm["setting"]]["share_bulk"]
            if len(a) > 1 and len(b) > 1:
                t = st.ttest_ind(b, a, equal_var=False)
                out.p(f"Bulk share with no cyclic solution ({hm['setting']}, phi = {hm['phi']:.1f} deg): "
                      f"{b.mean():.2f} +/- {b.std(ddof=1) / math.sqrt(len(b)):.2f}, against "
                      f"{a.mean():.2f} +/- {a.std(ddof=1) / math.sqrt(len(a)):.2f} for the base material "
                      f"(Welch t = {t.statistic:.2f}, p = {t.pvalue:.2g}).")

    out.h2("Cost")
    out.cost()
    out.write(path)


def _h0(data: Collected) -> float:
    return data.study.runs[0].scene.geometry.height_m


def _pm(values) -> str:
    v = pd.Series(values, dtype=float).dropna()
    if v.empty:
        return "n/a"
    if len(v) == 1:
        return f"{v.iloc[0]:.3g}"
    return f"{v.mean():.3g} +/- {v.std(ddof=1) / math.sqrt(len(v)):.2g}"


def _ratio(a, b) -> str:
    a, b = pd.Series(a, dtype=float), pd.Series(b, dtype=float)
    r = (a / b).dropna()
    return _pm(r)


def _sign_count(values) -> str:
    v = pd.Series(values, dtype=float).dropna()
    return f"{int((v < 0).sum())} of {len(v)}"


def _display(path: Path) -> str:
    try:
        return str(Path(path).resolve().relative_to(Path.cwd().resolve()))
    except ValueError:
        return str(path)


class Report:
    """Markdown lines, figures with their provenance, and the cost section."""

    def __init__(self, data: Collected, root):
        self.data, self.root, self.lines = data, root, []

    def h1(self, text):
        self.lines += [f"# {text}", ""]

    def h2(self, text):
        self.lines += [f"## {text}", ""]

    def h3(self, text):
        self.lines += [f"### {text}", ""]

    def p(self, text):
        if text:
            self.lines += [text, ""]

    def table(self, header, rows):
        self.lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        self.lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
        self.lines.append("")

    def caption(self, runs: pd.DataFrame):
        self.lines += [self._provenance(runs), ""]

    def figure(self, fig, path: Path, rel: str, title: str, runs: pd.DataFrame):
        tmp = path.with_name(path.stem + ".tmp.png")
        fig.savefig(tmp, dpi=120)
        os.replace(tmp, path)
        self.lines += [f"![{title}]({rel}/{path.name})", "", f"*{title}.* {self._provenance(runs)}", ""]

    def _provenance(self, runs: pd.DataFrame) -> str:
        models = "; ".join(sorted(set(runs["model"])))
        wall = pd.to_numeric(runs["wall_s"], errors="coerce")
        settings = ", ".join(dict.fromkeys(runs["setting"]))
        return (f"Runs: {len(runs)} ({settings}; folders under `{_display(self.data.study.directory(self.root))}/`). "
                f"Model: {models}. Error: SE over seeds; model error see speed-vs-error.md. "
                f"Cost: {wall.sum():.0f} s of LIGGGHTS in all, median {wall.median():.0f} s per run.")

    def runs_table(self):
        runs = self.data.runs
        rows = []
        for setting, g in runs.groupby("setting", sort=False):
            wall = pd.to_numeric(g["wall_s"], errors="coerce")
            rows.append([setting, len(g), int(g["n_grains"].median()), int(g["n_cycles"].iloc[0]),
                         int(g["steady_from_cycle"].iloc[0]), f"{wall.median():.0f}",
                         f"{pd.to_numeric(g['particle_steps_per_s']).median():.2g}", g["model"].iloc[0]])
        self.table(["setting", "runs", "grains", "cycles", "steady from cycle", "median wall s",
                    "particle-steps/s", "model"], rows)
        if self.data.missing:
            self.p(f"Not measured (not finished): {len(self.data.missing)} runs: "
                   + ", ".join(f"`{m}`" for m in self.data.missing[:12]))

    def cost(self):
        runs = self.data.runs
        wall = pd.to_numeric(runs["wall_s"], errors="coerce")
        rate = pd.to_numeric(runs["particle_steps_per_s"], errors="coerce").median()
        all_roles = roles(self.data.study)
        total = all_roles["particle_steps_estimate"].sum()
        self.p(f"Measured: {len(runs)} runs took {wall.sum() / 3600:.2f} core-hours of LIGGGHTS "
               f"(median {wall.median():.0f} s per run, {rate:.3g} particle-steps/s per core). "
               f"The whole study is about {total:.3g} particle-steps, i.e. about "
               f"{total / rate / 3600:.2g} core-hours at that rate.")
        for scale in SCALES:
            path = study_file(scale)
            if path.resolve() == Path(self.data.study.path).resolve() or not path.is_file():
                continue
            other = roles(load_study(path))
            est = other["particle_steps_estimate"].sum()
            self.p(f"The `{scale}` study ({len(other)} runs, `{_display(path)}`) is about {est:.3g} "
                   f"particle-steps: about {est / rate / 3600:.3g} core-hours at the same rate "
                   "(grain count estimated from the scene, throughput from the runs above).")

    def write(self, path: Path):
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("\n".join(self.lines).rstrip() + "\n")
        os.replace(tmp, path)
