"""Questions 2 and 3 of the reproduction report, how convection and diffusion scale with the
stroke: `scaling_section` fits the convection speed and the roll flux against the stroke over the
sweep (over all strokes and over those with a steady roll), D_xx against the speed and the Peclet
number in the flow against the stroke, tabulates the boundary layers' fluxes
(`boundary_flux_table`), and writes the two questions' answers with the runs that would decide what
they leave open.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy import stats

from analysis.reports.answers import Answer, close_exponent
from analysis.reports.context import Context, _core_s
from analysis.reports.document import Doc, _ci, _pm
from analysis.reports.measurements import local_exponents, power_law
from analysis.views import reproduction as rf

DRIFT_SHARE = 0.3  # |mean u| / speed above which a stroke's mean flow is a creep, not a steady roll


def scaling_section(doc: "Doc", ctx: Context) -> None:
    doc.h2("5. Open questions")
    doc.h3("How do convection and diffusion scale with the stroke?")
    sweep = ctx.sweep
    if sweep["amplitude_m"].nunique() < 2:
        return
    sw = sweep.groupby("amplitude_m")[["speed", "roll_flux", "D_xx", "drift_u", "beta_steady_deg",
                                       "calib_phi_from_ratio_deg"]].agg(["mean", "sem", _ci, "count"])
    sw.columns = [a if b == "mean" else f"{a}_{b.strip('_')}" for a, b in sw.columns]
    sw = sw.rename(columns={"speed_count": "n"}).reset_index()
    sw["drift_share"] = sw["drift_u"].abs() / sw["speed"]
    creeping = sw.loc[sw["drift_share"] > DRIFT_SHARE, "amplitude_m"].tolist()
    fits = {q: power_law(sweep["amplitude_m"], sweep[q]) for q in ("speed", "roll_flux")}
    d_fit = power_law(sweep["speed"], sweep["D_xx"])
    doc.figure(rf.scaling_figure(sw, fits, sweep, d_fit), "scaling.png",
               "Convection speed and roll flux against stroke (ensemble mean +/- Student-t 95%), and the "
               "diffusion coefficient against the convection speed, one point per run (steady windows)", sweep)
    h0 = float(sweep["h0_nominal_m"].iloc[0])
    window = sweep.groupby("amplitude_m")[["steady_from_cycle", "n_cycles"]].median()
    doc.table(["x0 (mm)", "x0/h0", "runs", "steady window (cycles, median)", "speed (mm/cycle)", "speed / x0", "|drift u| / speed",
               "roll flux (mm^2/cycle)", "D_xx (mm^2/cycle)", "steady beta (deg)", "phi from cycle 0 (deg)"],
              [[f"{r.amplitude_m * 1e3:g}", f"{r.amplitude_m / h0:.3f}", int(r.n),
                "{:g}-{:g}".format(*window.loc[r.amplitude_m]), f"{r.speed * 1e3:.3g} +/- {r.speed_ci * 1e3:.2g}", f"{r.speed / r.amplitude_m:.3g}",
                f"{r.drift_share:.2f}", f"{r.roll_flux * 1e6:.3g} +/- {r.roll_flux_ci * 1e6:.2g}",
                f"{r.D_xx * 1e6:.3g} +/- {r.D_xx_ci * 1e6:.2g}",
                f"{r.beta_steady_deg:.1f} +/- {r.beta_steady_deg_ci:.1f}",
                f"{r.calib_phi_from_ratio_deg:.1f} +/- {r.calib_phi_from_ratio_deg_ci:.1f}"] for r in sw.itertuples()])
    doc.p("Intervals in this table are Student-t 95% over the seeds of each stroke (n in the "
          "runs column).")
    doc.p("The last two columns: the slope of the steady window, and phi from the first push and "
          "pull of each stroke. A small stroke's first push does not reach full passive failure, "
          "so its force ratio gives a smaller phi: the calibration of section 1 uses the largest "
          "stroke. The steady slope is measured over the steady window whether or not the slope "
          "has stopped rising. Each stroke's window is its runs' last half: where a stroke's runs are asked "
          "to run longer (`bulldozer.min_cycles`), its window lies later, past a transient that would "
          "otherwise count in its speed.")
    if creeping:
        doc.p(f"At x0 = {', '.join(f'{a * 1e3:g}' for a in creeping)} mm the mean flow of the steady window "
              f"is mostly a drift of the whole pile (|drift u| above {DRIFT_SHARE:g} of the speed): the "
              "pile still creeps, so these strokes have not reached a steady roll in this many cycles "
              "and their speeds are upper bounds on the convection. The exponents below are given "
              "over all strokes and, where at least two remain, over the strokes with a steady roll.")
    for a, g in sweep.groupby("amplitude_m"):
        for q, unit in (("speed", "m/cycle"), ("roll_flux", "m^2/cycle"), ("D_xx", "m^2/cycle")):
            doc.number(f"sweep.{q}[x0={a * 1e3:g} mm]", g[q], unit)
    answers = []
    for q, name in (("speed", "convection speed"), ("roll_flux", "roll flux")):
        fit = fits[q]
        doc.number(f"sweep.{q}_exponent", value=fit["exponent"], se=fit["exponent_err"],
                   dof=fit["points"] - 2, unit="", note="power law over all runs of the sweep")
        loc = local_exponents(sw["amplitude_m"], sw[q], sw[q + "_sem"])
        doc.p(f"{name.capitalize()}: a power law through all runs gives x0^{fit['exponent']:.2f} (SE "
              f"{fit['exponent_err']:.2f}, {fit['points'] - 2} dof); between neighbouring strokes the "
              "exponent is "
              + ", ".join(f"{r.exponent:.2f} (SE {r.exponent_err:.2f}, {r.x_from * 1e3:g} to {r.x_to * 1e3:g} mm)"
                          for r in loc.itertuples()) + ".")
        text = (f"{name} ~ x0^{fit['exponent']:.2f} (SE {fit['exponent_err']:.2f}; "
                f"{_verdict(fit['exponent'], fit['exponent_err'], (1, 2), fit['points'] - 2)})"
                if np.isfinite(fit["exponent_err"]) else
                f"{name}: too few runs for an exponent with an error ({fit['points']} points)")
        steady = sweep[~sweep["amplitude_m"].isin(creeping)]
        if creeping and steady["amplitude_m"].nunique() >= 2:
            sfit = power_law(steady["amplitude_m"], steady[q])
            line = (f"x0^{sfit['exponent']:.2f} (SE {sfit['exponent_err']:.2f}) over the strokes with a "
                    f"steady roll ({', '.join(f'{a * 1e3:g}' for a in sorted(steady['amplitude_m'].unique()))} mm; "
                    f"{_verdict(sfit['exponent'], sfit['exponent_err'], (1, 2), sfit['points'] - 2)})")
            doc.p(f"{name.capitalize()}: {line}.")
            text += f", {line}"
        answers.append(text)
    doc.p("The paper predicts an exponent of 2 at small strokes (the shear band does not move to "
          "first order in x0) and 1 at large ones. The roll flux is the largest value of the stream "
          "function, the grain area carried round the roll per cycle (the paper's j).")
    doc.number("sweep.D_xx_vs_speed_exponent", value=d_fit["exponent"], se=d_fit["exponent_err"],
               dof=d_fit["points"] - 2, unit="")
    if "peclet_flowing" in sweep and sweep["peclet_flowing"].notna().sum() >= 3:
        rows = []
        for a, g in sweep.groupby("amplitude_m"):
            doc.number(f"sweep.D_xx_flowing[x0={a * 1e3:g} mm]", g["D_xx_flowing"], "m^2/cycle")
            doc.number(f"sweep.peclet_flowing[x0={a * 1e3:g} mm]", g["peclet_flowing"], "")
            rows.append([f"{a * 1e3:g}", len(g), _pm(g["flowing_cell_share"]), _pm(g["speed_flowing"] * 1e3),
                         _pm(g["D_xx_flowing"] * 1e6), _pm(g["D_xx_static"] * 1e6), _pm(g["peclet_flowing"])])
        pe_fit = power_law(sweep["amplitude_m"], sweep["peclet_flowing"])
        doc.number("sweep.peclet_flowing_exponent", value=pe_fit["exponent"], se=pe_fit["exponent_err"],
                   dof=pe_fit["points"] - 2, unit="")
        doc.table(["x0 (mm)", "runs", "flowing share of the cells", "speed in the flow (mm/cycle)",
                   "D_xx in the flow (mm^2/cycle)", "D_xx where it does not flow", "Peclet in the flow"], rows)
        doc.p("Inside the flow only: the cells of the steady window's mean field whose mean displacement "
              "exceeds 3 standard errors (`analysis.physics.convection.flowing_cells`), D of the grains "
              "whose mean position lies in them, and the Peclet number speed x d / D_xx of that flow (d the "
              "median diameter). Over the sweep Pe ~ x0^"
              f"{pe_fit['exponent']:.2f} (SE {pe_fit['exponent_err']:.2f}; "
              f"{_verdict(pe_fit['exponent'], pe_fit['exponent_err'], (0, 1), pe_fit['points'] - 2)}): "
              "an exponent of 0 is a Peclet number independent of the stroke.")
    if "flux_wall" in sweep and sweep["flux_wall"].notna().sum() >= 2:
        boundary_flux_table(doc, sweep)
    doc.p(f"Diffusion: over the sweep's runs D_xx ~ speed^{d_fit['exponent']:.2f} (SE "
          f"{d_fit['exponent_err']:.2f}, {d_fit['points']} runs; D is the MSD slope of the "
          "displacements about the local mean flow, `analysis.physics.diffusion`). An exponent of 1 means a "
          "Peclet number v D_grain / D independent of the stroke.")
    pe = (power_law(sweep["amplitude_m"], sweep["peclet_flowing"])
          if "peclet_flowing" in sweep and sweep["peclet_flowing"].notna().sum() >= 3 else None)
    _scaling_answers(doc, sweep, fits, d_fit, pe, creeping)
    if creeping:
        answers.append(f"strokes of {', '.join(f'{a * 1e3:g}' for a in creeping)} mm still creep after "
                       f"{int(sweep['n_cycles'].min())} cycles")
    doc.finding(f"Scaling with the stroke ({sw['amplitude_m'].min() * 1e3:g} to "
                f"{sw['amplitude_m'].max() * 1e3:g} mm, x0/h0 = {sw['amplitude_m'].min() / h0:.3f} to "
                f"{sw['amplitude_m'].max() / h0:.3f}): " + "; ".join(answers)
                + (f". Diffusion against convection: D_xx ~ speed^{d_fit['exponent']:.2f} (SE "
                   f"{d_fit['exponent_err']:.2f}; a regression on a measured speed, flattened by that "
                   f"speed's own noise; {_verdict(d_fit['exponent'], d_fit['exponent_err'], (1, 2), d_fit['points'] - 2)})."
                   if np.isfinite(d_fit["exponent_err"]) else "."))


def _creep_bound(lo: float, hi: float, creeping) -> str:
    """What a creeping stroke (its speed an upper bound on the convection) makes of the local
    exponent between `lo` and `hi`: a lower bound when it is the smaller stroke, an upper one when
    the larger, nothing said when both or neither creep."""
    low, high = lo in creeping, hi in creeping
    if low == high:
        return ""
    return (f"a {'lower' if low else 'upper'} bound (the {(lo if low else hi) * 1e3:g} mm runs still creep, "
            "their speed an upper bound on the convection)")


def _exponent_decision(fit: dict, targets) -> tuple[str, bool]:
    """A fitted exponent with its t interval against the alternatives `targets`, in words, and
    whether it decides between them: exactly one consistent (p >= 0.05), or none."""
    b, se, dof = fit["exponent"], fit["exponent_err"], fit["points"] - 2
    if not (np.isfinite(se) and se > 0 and dof >= 1):
        return f"too few runs for an exponent with an error ({fit['points']} points)", False
    p = {t: float(2 * stats.t.sf(abs(b - t) / se, dof)) for t in targets}
    alive = [t for t in targets if p[t] >= 0.05]
    text = (f"{b:.2f} +/- {stats.t.ppf(0.975, dof) * se:.2f} (95%, {dof} dof): "
            + (f"{alive[0]:g}, not " + ", ".join(f"{t:g} (p = {p[t]:.2g})" for t in targets if t != alive[0])
               if len(alive) == 1 else
               "neither " + " nor ".join(f"{t:g} (p = {p[t]:.2g})" for t in targets) if not alive else
               "consistent with " + " and ".join(f"{t:g} (p = {p[t]:.2g})" for t in targets)))
    return text, len(alive) <= 1


def _scaling_answers(doc: "Doc", sweep: pd.DataFrame, fits: dict, d_fit: dict, pe_fit: dict | None,
                     creeping: list) -> None:
    """Questions 2 and 3's rows of the answers: the exponents over the sweep against the paper's
    alternatives, the speed's local exponent between each pair of neighbouring strokes (t on a line
    through their runs, n - 2 dof) against the same, and the runs per stroke that would decide what
    they leave open."""
    core = float(_core_s(sweep).median())
    strokes = np.sort(sweep["amplitude_m"].unique())
    n = "/".join(str(int((sweep["amplitude_m"] == a).sum())) for a in strokes)
    words, decided, closes = [], [], []
    for q, name in (("speed", "convection speed"), ("roll_flux", "roll flux")):
        text, ok = _exponent_decision(fits[q], (1, 2))
        words.append(f"{name} ~ x0^{text}")
        decided.append(ok)
        if not ok:
            closes.append(f"{name}, over all strokes: {close_exponent(sweep['amplitude_m'], sweep[q], core)}")
    layers = [f"{name} ~ x0^{_exponent_decision(power_law(sweep['amplitude_m'], sweep[q]), (1, 2))[0]}"
              for q, name in (("flux_wall", "down the wall"), ("flux_surface", "down the free surface"),
                              ("flux_band", "up the band")) if q in sweep and sweep[q].notna().sum() >= 3]
    if layers:
        words.append("the boundary layers' fluxes (not part of the verdict): " + ", ".join(layers))
    local = []
    for lo, hi in zip(strokes[:-1], strokes[1:]):
        pair = sweep[sweep["amplitude_m"].isin((lo, hi))]
        fit = power_law(pair["amplitude_m"], pair["speed"])
        span = f"{lo * 1e3:g} to {hi * 1e3:g} mm"
        which = f"the local exponent of the speed between {lo * 1e3:g} and {hi * 1e3:g} mm: "
        bound = _creep_bound(lo, hi, creeping)
        if bound and np.isfinite(fit["exponent_err"]):
            local.append(f"{span} x0^{fit['exponent']:.2f} (SE {fit['exponent_err']:.2f}, {fit['points'] - 2} dof), "
                         f"{bound}: not tested against 1 and 2")
            closes.append(which + "a speed of the creeping stroke free of its creep (the roll's own circulation, or "
                          "runs long enough for the creep to stop)")
            continue
        text, ok = _exponent_decision(fit, (1, 2))
        local.append(f"{span} x0^{text}" if not text.startswith("too few") else f"{span}: {text}")
        if not ok:
            closes.append(which + close_exponent(pair["amplitude_m"], pair["speed"], core))
    if local:
        words.append("the speed's local exponents (a line through the runs of two neighbouring strokes): "
                     + ", ".join(local))
    if creeping:
        words.append(f"strokes of {', '.join(f'{a * 1e3:g}' for a in creeping)} mm still creep")
    doc.answer(Answer("2. Convection against stroke: exponent 2 (small strokes) or 1?", "; ".join(words),
                      f"t on the slope of a least-squares line through log x0, log y, one point a run; n = {n} "
                      f"runs at {', '.join(f'{a * 1e3:g}' for a in strokes)} mm", all(decided), "; ".join(closes)))
    d_text, d_ok = _exponent_decision(d_fit, (1, 2))
    if pe_fit is not None:
        text, ok = _exponent_decision(pe_fit, (0, 1))
        closes = "" if ok else close_exponent(sweep["amplitude_m"], sweep["peclet_flowing"], core)
        answer = f"Peclet number in the flow ~ x0^{text}"
    else:
        ok = d_ok
        closes = "" if ok else close_exponent(sweep["speed"], sweep["D_xx"], core)
        answer = f"D_xx ~ speed^{d_text} (D over the whole pile: the flow's own D not measured)"
    doc.answer(Answer("3. Diffusion against convection: does the Peclet number grow with the stroke?",
                      answer + (f"; over the whole pile D_xx ~ speed^{d_text}" if pe_fit is not None else ""),
                      f"t on the slope of the log-log fit over the sweep's runs (n = {n} per stroke)", ok, closes))


def boundary_flux_table(doc: "Doc", sweep: pd.DataFrame) -> None:
    """Per stroke: the flux in the wall, surface and band layers and the share of the circulation
    that passes through the bulk (`analysis.physics.fluxes`), with the local exponents of the
    layer fluxes between neighbouring strokes."""
    names = {"wall": "down the wall", "surface": "down the free surface", "band": "up the band"}
    rows = []
    for a, g in sweep.groupby("amplitude_m"):
        rows.append([f"{a * 1e3:g}", int(g["flux_wall"].notna().sum()), _pm(g["roll_flux"] * 1e6),
                     *(_pm(g[f"flux_{b}"] * 1e6) for b in names), _pm(g["bulk_flux_share"]),
                     _pm(g["flux_band_net"] * 1e6)])
        for b in names:
            doc.number(f"sweep.flux_{b}[x0={a * 1e3:g} mm]", g[f"flux_{b}"], "m^2/cycle")
        doc.number(f"sweep.bulk_flux_share[x0={a * 1e3:g} mm]", g["bulk_flux_share"], "")
    doc.table(["x0 (mm)", "runs with a roll", "roll flux (mm^2/cycle)",
               *(f"{n} (mm^2/cycle)" for n in names.values()), "bulk share of the circulation",
               "net across the band's section (mm^2/cycle)"], rows)
    agg = sweep.groupby("amplitude_m")[[f"flux_{b}" for b in names]].agg(["mean", "sem"])
    parts = []
    for b, n in names.items():
        m = agg[(f"flux_{b}", "mean")]
        loc = local_exponents(m.index, m.to_numpy(), agg[(f"flux_{b}", "sem")].to_numpy()).dropna()
        if len(loc):
            parts.append(f"{n}: " + ", ".join(f"{r.exponent:.2f} (SE {r.exponent_err:.2f}, {r.x_from * 1e3:g} to "
                                              f"{r.x_to * 1e3:g} mm)" for r in loc.itertuples()))
    doc.p("The flux the paper's three localised flows carry, counted from the grains' displacements per "
          "cycle over the steady window through a section of each boundary layer (3 D thick): at half "
          "the height at the wall, halfway between the wall and the band's top under the free surface, "
          "and across the band at its middle (`analysis.physics.fluxes`; > 0 in the paper's sense, "
          "< 0 where the layer's grains go the other way). A run counts when its three sections carry "
          "more flux of the paper's sense than against it; the bulk share is 1 - "
          "max(smallest layer flux, 0) / the largest section flux, the share of the circulation whose "
          "streamlines leave the layers somewhere round the loop. The band's section runs from the static "
          "zone to the free surface, so a steady roll crosses it net 0; its net flux (< 0: toward the "
          "wall) is what the window is short of steady, to compare with the layer fluxes."
          + (" Local exponents of the layer fluxes between neighbouring strokes: " + "; ".join(parts) + "."
             if parts else ""))


def _verdict(value, err, targets, dof) -> str:
    """Which target exponents a fitted one (standard error `err`, `dof` degrees of freedom)
    excludes at 95%: two-sided Student-t p-values."""
    if not (np.isfinite(value) and np.isfinite(err) and err > 0 and dof >= 1):
        return "no error estimate"
    parts = []
    for t in targets:
        p = float(2 * stats.t.sf(abs(value - t) / err, dof))
        parts.append(f"{'excludes' if p < 0.05 else 'consistent with'} {t} (p = {p:.2g})")
    return ", ".join(parts) + f", {dof} dof"
