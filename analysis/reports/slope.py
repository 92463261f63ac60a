"""Question 1 of the reproduction report, the slope the pile reaches under cycles from a flatter
and a steeper start: `slope_section` tests each start's steady slope against the alternatives of
question 1 (Coulomb's beta_cyclic, the repose angle phi, and the vibrated repose angle of the same
pile shaken in its box, also against the box's peak acceleration `gamma`), writes the question's
answer, and adds the other friction regimes' starts against their own beta_cyclic.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import stats
from scipy.constants import g as GRAVITY_M_S2

from analysis.errors import InvalidParameter
from analysis.physics.coulomb import predict
from analysis.physics.statistics import compare_to_theory, equivalence_of_means, equivalence_to_theory
from analysis.reports.answers import Answer, close_against_theory, close_difference, close_equivalence
from analysis.reports.context import Context, _core_s, _sem, _slopes, _starts
from analysis.reports.document import Doc, _pm
from analysis.reports.localisation import slope_drift
from analysis.views import reproduction as rf


def slope_section(doc: "Doc", ctx: Context) -> None:
    doc.h2("2. The slope reached under cycles, from a flatter and a steeper start")
    starts = _starts(ctx)
    if starts.empty:
        return
    beta_c = ctx.theory["beta_cyclic_deg"] if ctx.theory else None
    series, steady_from, rows = {}, {}, []
    for slope, g in starts.groupby("initial_slope_deg"):
        label = "flat start" if slope == 0 else f"start at {slope:g} deg"
        series[label] = _slopes(ctx, g)
        steady_from[label] = int(g["steady_from_cycle"].min())
        rows.append([label, len(g), _pm(g["beta_initial_deg"]), _pm(g["beta_steady_deg"]),
                     _pm(g["alpha_push_deg"]), _pm(g["alpha_pull_deg"])])
    doc.figure(rf.slope_starts_figure(series, beta_c, steady_from), "starts.png",
               "Free-surface slope near the wall per cycle (phase 0), mean +/- SD of each start", starts)
    doc.table(["start", "runs", "beta after settling (deg)", "steady beta (deg)",
               "steady alpha push (deg)", "steady alpha pull (deg)"], rows)
    if beta_c is None:
        return
    t = ctx.theory
    doc.p(f"Coulomb's cyclic slope for the calibrated phi = {ctx.base['phi']:.1f} deg, phi_w = "
          f"{ctx.base['phi_w']:g} deg is beta_cyclic = {beta_c:.1f} deg, where the push and pull "
          f"fail on the same plane, alpha_cyclic = {t['alpha_cyclic_deg']:.1f} deg.")
    parts, tests = [], []
    sd = ctx.base["beta_cyclic_sd"]
    phi, phi_se = ctx.base["phi"], ctx.base["phi_err"]
    for slope, g in starts.groupby("initial_slope_deg"):
        v = g["beta_steady_deg"].dropna()
        parts.append(f"{_start_label(slope)} start: {_pm(v)} deg "
                     f"({_against(v, beta_c, sd)})")
        for name, target, target_sd in ((f"beta_cyclic ({beta_c:.1f} deg)", beta_c, sd),
                                        (f"phi ({phi:.1f} deg)", phi, phi_se)):
            tests.append(_theory_test(name, slope, v, target, target_sd))
    doc.number("base.beta_cyclic_deg", value=beta_c, sd=sd, unit="deg", note="Coulomb, at the calibrated phi")
    for slope, g in starts.groupby("initial_slope_deg"):
        v = g["beta_steady_deg"].dropna()
        extra = {}
        if len(v) > 1 and np.isfinite(sd):
            c = compare_to_theory(v, beta_c, sd)
            extra = {"minus_beta_cyclic_deg": c.difference, "p_value": c.p_value}
        doc.number(f"base.beta_steady_deg.start_{slope:g}", v, "deg", **extra)
    unc = f" +/- {sd:.1f} (standard uncertainty from phi's)" if np.isfinite(sd) else ""
    doc.p(f"beta_cyclic carries the uncertainty of the calibrated phi{unc}; phi_w is taken as the "
          "contact wall friction, and moving it by 5 deg moves beta_cyclic by "
          f"{_phi_w_sensitivity(ctx.base):.1f} deg (docs/calibration.md: the joint fit does not pin "
          "phi_w down), so a slope that differs from beta_cyclic here may still agree with it at "
          "another phi_w.")
    repose = []
    for slope, g in starts.groupby("initial_slope_deg"):
        v = g["beta_steady_deg"].dropna()
        repose.append(f"{_start_label(slope)} start {_against(v, phi, phi_se)}")
        if len(v) > 1 and np.isfinite(phi_se):
            c = compare_to_theory(v, phi, phi_se)
            doc.number(f"base.beta_steady_minus_phi_deg.start_{slope:g}", value=c.difference, sd=c.combined_sd,
                       unit="deg", p_value=c.p_value, n=c.n)
    doc.p(f"The other alternative, the angle of repose: in Coulomb's reading the steepest stable slope "
          f"is phi itself (the paper's condition beta < phi), here {phi:.1f} deg (standard error "
          f"{phi_se:.1f}): " + "; ".join(repose) + ".")
    vibrated = _vibrated_repose(doc, ctx, starts, tests)
    doc.figure(rf.slope_alternatives_figure(_alternatives(ctx, starts)), "slope_alternatives.png",
               "Steady slope of each run (dots; squares: mean +/- Student-t 95%) per start and per setting, with "
               "the alternatives of question 1 (+/- their standard uncertainty): beta_cyclic, phi from the force "
               "ratio, phi from the joint fit, and the vibrated repose angle at the wall's x(t)",
               pd.concat([starts] + [_wall_driven(m) for m in ctx.materials.values() if not m["is_base"]]))
    _slope_answer(doc, ctx, starts, tests)
    doc.finding(f"Slope under cycles against beta_cyclic = {beta_c:.1f}{unc} deg: " + "; ".join(parts)
                + f". Against the repose angle phi = {phi:.1f} deg: " + "; ".join(repose) + "." + vibrated)


def _shaken_motion(shaken: pd.DataFrame, starts: pd.DataFrame) -> str:
    """How much the shaken pile's grains move against the bulldozed pile's, in words."""
    speed = shaken["speed"].dropna()
    if speed.empty or "speed" not in starts:
        return ""
    return (f", its grains moving {_pm(speed * 1e3)} mm/cycle over the steady window, against "
            f"{_pm(starts['speed'].dropna() * 1e3)} under the wall (every start)")


def gamma(amplitude_m, period_s):
    """The peak acceleration of x(t) = x0 (1 - cos(2 pi t / T)) / 2, in units of g."""
    return 0.5 * np.asarray(amplitude_m, float) * (2 * np.pi / np.asarray(period_s, float)) ** 2 / GRAVITY_M_S2


VIBRATED = "vibrated repose angle"


def _at_the_walls_motion(shaken: pd.DataFrame, starts: pd.DataFrame) -> pd.DataFrame:
    """The shaken runs of the starts' material whose box moves as the starts' wall does (same
    stroke and period)."""
    return _of_material(shaken, starts)[lambda d: np.isclose(d["amplitude_m"], float(starts["amplitude_m"].iloc[0]))
                                        & np.isclose(d["period_s"], float(starts["period_s"].iloc[0]))]


def _of_material(shaken: pd.DataFrame, starts: pd.DataFrame) -> pd.DataFrame:
    """The shaken runs of the starts' material (`material`, as `flows.reproduce.material_of` keys it)."""
    if "material" not in shaken or "material" not in starts:
        return shaken
    material = starts["material"].iloc[0]
    return shaken[[m == material for m in shaken["material"]]]


def _shaken_by_acceleration(doc: "Doc", ctx: Context, starts: pd.DataFrame) -> None:
    """The shaken pile's slope against the box's peak acceleration Gamma g, beside Coulomb's sliding
    block: a slope beta under a horizontal Gamma g toward its foot slides once beta + atan(Gamma)
    exceeds the pile's friction angle phi_s, so a pile shaken harder than it can hold relaxes to
    phi_s - atan(Gamma). phi_s of each settled pile (seed) is its steady slope at the wall's own
    motion plus atan of that motion's Gamma; the prediction for a run is the smaller of phi_s -
    atan(Gamma) (at least 0: beyond atan(Gamma) = phi_s both half cycles fail and the surface flows
    flat) and the slope it settled at (a pile already below it does not move). Only where the shaken
    runs hold more than one acceleration."""
    shaken = _of_material(ctx.repose, starts)
    shaken = shaken.assign(gamma=gamma(shaken["amplitude_m"], shaken["period_s"]))
    if shaken["gamma"].round(4).nunique() < 2:
        return
    own = _at_the_walls_motion(shaken, starts)
    phi_s = (own["beta_steady_deg"] + np.degrees(np.arctan(own["gamma"]))).groupby(own["seed"]).mean()
    rows = []
    for (x0, period), g in shaken.groupby(["amplitude_m", "period_s"], sort=False):
        gam = float(g["gamma"].iloc[0])
        known = g[g["seed"].isin(phi_s.index)]
        line = np.maximum(known["seed"].map(phi_s) - np.degrees(np.arctan(gam)), 0.0)
        predicted = np.minimum(known["beta_initial_deg"], line)
        diff = known["beta_steady_deg"] - predicted
        rows.append((gam, [f"{x0 * 1e3:g}", f"{period:g}", f"{gam:.3f}", len(g), _pm(g["beta_initial_deg"]),
                           _pm(g["beta_steady_deg"]), _pm(g["speed"] * 1e3), _pm(predicted), _pm(diff)]))
        doc.number(f"shaken.beta_steady_deg[Gamma={gam:.3f}]", g["beta_steady_deg"], "deg",
                   amplitude_m=float(x0), period_s=float(period), predicted_deg=predicted.tolist())
    doc.table(["x0 (mm)", "T (s)", "Gamma (peak acceleration / g)", "runs", "slope after settling (deg)",
               "steady slope (deg)", "grain speed (mm/cycle)", "Coulomb: phi_s - atan(Gamma) (deg)",
               "measured - Coulomb (deg)"], [r for _, r in sorted(rows, key=lambda t: t[0])])
    bulldozed = starts["beta_steady_deg"].dropna()
    reach = ""
    if len(phi_s) and len(bulldozed):
        need = float(np.tan(np.radians(phi_s.mean() - bulldozed.mean())))
        own_gamma = float(gamma(starts["amplitude_m"].iloc[0], starts["period_s"].iloc[0]))
        reach = (f" Coulomb's line meets the bulldozed steady slope ({bulldozed.mean():.1f} deg, every start) at "
                 f"Gamma = tan(phi_s - beta) = {need:.2f}, {need / own_gamma:.1f} times the wall's own {own_gamma:.3f}.")
    doc.p("The same seeds' piles shaken harder (at another period the timestep, a whole fraction of the half cycle, "
          "differs a little, and so does each settled pile: "
          "compare the slopes after settling): every run of the shaken study by the peak acceleration of its "
          "box. Coulomb's sliding block says a slope beta under a horizontal Gamma g toward its foot slides once "
          "beta + atan(Gamma) exceeds the pile's friction angle phi_s, so a pile shaken beyond what it holds "
          "relaxes to phi_s - atan(Gamma); phi_s of each pile (seed) is its steady slope at the wall's own "
          f"motion plus atan of that motion's Gamma ({', '.join(f'{v:.1f}' for v in phi_s)} deg), a pile "
          "already below the line stays where it settled, and beyond atan(Gamma) = phi_s both half cycles "
          "fail and the surface flows flat (0 deg). The last column is each run's slope less its own "
          "pile's prediction (mean +/- t95, n)." + reach)


def _same_piles(g: pd.DataFrame, shaken: pd.DataFrame) -> pd.DataFrame | None:
    """The start's runs and the shaken runs side by side by seed (columns `wall`, `shaken`: steady
    slopes), where every shaken run has a run of this start with its seed that settled to its
    slope (to 0.01 deg: the same settled pile); None otherwise."""
    pairs = g[["seed", "beta_initial_deg", "beta_steady_deg"]].merge(shaken, on="seed", suffixes=("", "_shaken"))
    if len(pairs) != len(shaken) or len(pairs) < 2 or \
            not np.allclose(pairs["beta_initial_deg"], pairs["beta_initial_deg_shaken"], atol=0.01):
        return None
    return pd.DataFrame({"wall": pairs["beta_steady_deg"], "shaken": pairs["beta_steady_deg_shaken"]})


def _theory_test(name: str, slope: float, values, target: float, target_sd: float) -> dict:
    """A start's steady slopes against one alternative of question 1 that is a theory value: the
    difference and the p of `compare_to_theory` (NaN where it cannot be made)."""
    v = pd.Series(values, dtype=float).dropna()
    diff, p = float(v.mean() - target) if len(v) else float("nan"), float("nan")
    if len(v) >= 2 and np.isfinite(target_sd):
        c = compare_to_theory(v, target, target_sd)
        diff, p = c.difference, c.p_value
    return {"alternative": name, "start": slope, "values": v, "difference": diff, "p": p,
            "theory_sd": target_sd}


def _vibrated_repose(doc: "Doc", ctx: Context, starts: pd.DataFrame, tests: list) -> str:
    """Each start's steady slope against the vibrated angle of repose (the steady slopes of the
    same pile shaken in its box by the wall's x(t), `Context.repose`): Welch's t, as both sides are
    ensembles of seeds, and a paired t where the shaken runs start from the very piles of a start
    (same seeds, same settled slope); each start's test is appended to `tests` (the paired p where
    there is one). Returns the finding's sentence ("" without such runs)."""
    if ctx.repose is None or ctx.repose.empty:
        doc.p("The angle of repose of the pile under vibration is not measured for this study (no `repose` "
              "results named in its study file).")
        return ""
    own = _at_the_walls_motion(ctx.repose, starts)
    if own.empty:
        doc.p(f"The pile shaken in its box (`{ctx.repose_source}`) has no run at the wall's own x(t) (x0 = "
              f"{starts['amplitude_m'].iloc[0] * 1e3:g} mm, T = {starts['period_s'].iloc[0]:g} s) to compare with.")
        _shaken_by_acceleration(doc, ctx, starts)
        return ""
    v = own["beta_steady_deg"]
    doc.number("base.vibrated_repose_deg", v, "deg", note=f"the pile shaken in its box; {ctx.repose_source}")
    parts = []
    for slope, g in starts.groupby("initial_slope_deg"):
        b = g["beta_steady_deg"].dropna()
        label = _start_label(slope)
        name = f"the vibrated repose angle at the wall's x(t) ({v.mean():.1f} deg)"
        if len(b) < 2 or len(v) < 2:
            parts.append(f"{label} start {b.mean() - v.mean():+.1f} deg (n = {len(b)} and {len(v)}: not settled)")
            tests.append({"alternative": name, "start": slope, "values": b, "difference": float(b.mean() - v.mean()),
                          "p": float("nan"), "shaken": v})
            continue
        test = stats.ttest_ind(b, v, equal_var=False)
        verdict = "differs" if test.pvalue < 0.05 else "not distinguishable"
        text = (f"{label} start {b.mean() - v.mean():+.1f} deg (Welch t = {test.statistic:.2f}, "
                f"p = {test.pvalue:.2g}, {len(b)} and {len(v)} runs: {verdict}")
        extra = {}
        pairs = _same_piles(g, own[["seed", "beta_initial_deg", "beta_steady_deg"]])
        if pairs is not None:
            paired = stats.ttest_rel(pairs["wall"], pairs["shaken"])
            d = pairs["wall"] - pairs["shaken"]
            text += (f"; the same {len(d)} settled piles, paired: {_pm(d)} deg, t = {paired.statistic:.2f}, "
                     f"p = {paired.pvalue:.2g}: {'differs' if paired.pvalue < 0.05 else 'not distinguishable'}")
            extra = {"paired_difference_deg": d.tolist(), "paired_t": float(paired.statistic),
                     "paired_p_value": float(paired.pvalue)}
        tests.append({"alternative": name, "start": slope, "values": b, "difference": float(b.mean() - v.mean()),
                      "p": float(paired.pvalue) if pairs is not None else float(test.pvalue), "shaken": v,
                      "paired": pairs is not None})
        parts.append(text + ")")
        doc.number(f"base.beta_steady_minus_vibrated_repose_deg.start_{slope:g}", value=float(b.mean() - v.mean()),
                   unit="deg", welch_t=float(test.statistic), p_value=float(test.pvalue), n=len(b), **extra)
    doc.p(f"The third alternative, the angle of repose under vibration: the same pile, started steep, its "
          f"whole box shaken by the wall's own x(t) with the wall at rest in it (`bulldozer.drive = "
          f"\"box\"`; results in `{ctx.repose_source}`), has a steady slope of {_pm(v)} deg"
          + _shaken_motion(own, starts) + ". Against it: " + "; ".join(parts) + ".")
    _shaken_by_acceleration(doc, ctx, starts)
    return f" Against the vibrated repose angle {_pm(v)} deg: " + "; ".join(parts) + "."


def _slope_answer(doc: "Doc", ctx: Context, starts: pd.DataFrame, tests: list) -> None:
    """Question 1's row of the answers: for each alternative, the starts whose steady slope differs
    from it (p < 0.05); settled when one alternative holds for every start (no start excludes it and
    each is shown near it, `_base_near_every_start`), every other one fails for every start and the
    starts do not differ from one another, or every alternative fails.
    Open alternatives get the runs per start that would resolve the smallest difference still open."""
    table = pd.DataFrame(tests)
    if table.empty:
        return
    core = float(_core_s(starts).median())
    verdicts, holds, fails, closes = [], [], [], []
    for name, g in table.groupby("alternative", sort=False):
        differ = g[g["p"] < 0.05]
        open_ = g[~(g["p"] < 0.05)]
        verdicts.append(f"{name}: {len(differ)} of {len(g)} starts differ")
        if differ.empty and g["p"].notna().all():
            holds.append(name)
        elif open_.empty:
            fails.append(name)
        if open_.empty:
            continue
        delta = float(open_["difference"].abs().min())
        groups = list(open_["values"])
        if "shaken" in g and g["shaken"].notna().any():
            how = close_difference(groups + [open_["shaken"].iloc[0]], delta, core, ensembles=len(open_) + 1)
        else:
            how = close_against_theory(groups, delta, float(g["theory_sd"].iloc[0]), core)
        closes.append(f"{name}: {how}")
    agree, p_agree = _starts_agree(starts)
    mean = "; ".join(f"{_start_label(s)} start {_pm(g['beta_steady_deg'])} deg"
                     for s, g in starts.groupby("initial_slope_deg")) + agree
    n_alt = table["alternative"].nunique()
    one = len(holds) == 1 and len(fails) == n_alt - 1
    apart = one and p_agree < 0.05   # each start agrees with it, yet not with one another
    if apart:
        closes.append(f"whether the starts reach one slope: they differ (p = {p_agree:.2g}), so {holds[0]} holds start "
                      "by start only; more runs per start")
    near, far = (_base_near_every_start(doc, table, holds[0], core, ctx.base or {}) if one and not apart and n_alt > 1
                 else ("", ""))
    if far:
        closes.append(far)
    settled = (one and not apart and not far) or len(fails) == n_alt
    answer = (f"steady slopes {mean}; " + (f"each start consistent with {holds[0]}, with no other tested, but the "
                                           "starts differ from one another" if apart else
                                           f"consistent with {holds[0]}, with no other tested{near}" if one else
                                           "none of them" if settled else
                                           "no alternative is singled out") + f" ({'; '.join(verdicts)})")
    if not any("shaken" in t for t in tests):
        settled = False
        closes.append("the vibrated repose angle: not measured (a study of this pile shaken in its box, "
                      "`bulldozer.drive = \"box\"`, named by the study file's `repose`)")
    words, close, decided = _second_regime(doc, ctx)
    answer += words
    if close:
        closes.append(close)
    if decided is False:   # a second regime's starts measured and not yet decided
        settled = False
    doc.answer(Answer("1. Slope selection: beta_cyclic, the repose angle or the vibrated one?", answer,
                      "each start's ensemble against beta_cyclic and phi with their uncertainty (t, n - 1 dof), "
                      "against the shaken pile by Welch's t (paired where they are the same piles); an alternative "
                      "no start excludes, the others excluded, is tracked only where each start is shown within half "
                      "its distance to the nearest other (two one-sided tests, TOST, at 5%); "
                      f"n = {'/'.join(str(len(g)) for _, g in starts.groupby('initial_slope_deg'))} per start",
                      settled, "; ".join(closes)))


def _base_near_every_start(doc: "Doc", table: pd.DataFrame, sole: str, core_s: float,
                           base: dict) -> tuple[str, str]:
    """The base's counterpart of `_near_every_start`: each start's slope within half the distance
    from the alternative `sole` to the nearest other one (TOST at 5%; against the shaken pile the
    two-sample one, Welch's t); `base` is the base material's calibration (`context.calibrate`),
    whose seeds a plan may ask more of. Returns (the words after "consistent with X, with no other tested",
    what would close it: "" where every start is within)."""
    def centre(g):
        row = g.iloc[0]
        shaken = row.get("shaken")
        return float(np.mean(shaken)) if isinstance(shaken, pd.Series) else float(row["values"].mean() - row["difference"])

    targets = {name: centre(g) for name, g in table.groupby("alternative", sort=False)}
    nearest, margin = _nearest(sole, targets)
    tests, plans = {}, []
    for _, row in table[table["alternative"] == sole].iterrows():
        shaken = row.get("shaken")
        if isinstance(shaken, pd.Series):
            e = equivalence_of_means(row["values"], shaken, margin)
            sd, seeds, reference = float(shaken.std(ddof=1) / math.sqrt(len(shaken))), {}, "the shaken pile"
        else:
            e = equivalence_to_theory(row["values"], targets[sole], row["theory_sd"], margin)
            sd, seeds, reference = float(row["theory_sd"]), _seeds_of(base), "the theory"
        tests[row["start"]] = e
        if not e.within:
            plans.append(f"the {_start_label(row['start'])} start: " + close_equivalence(
                [row["values"]], e.difference, margin, sd, core_s, reference=reference, **seeds))
    _record_near(doc, "base.near", tests, alternative=sole)
    words = (f", {'and' if not plans else 'but'} within +/- {margin:.2g} deg of it (half its distance to {nearest}) "
             f"at {sum(e.within for e in tests.values())} of {len(tests)} starts ({_each_start(tests)})"
             + (f": tracking {sole} is not settled" if plans else ""))
    return words, (f"{sole} within +/- {margin:.2g} deg at every start (TOST): " + "; ".join(plans)) if plans else ""


def _wall_driven(mat) -> pd.DataFrame:
    """A material's free runs of every start (`calibrate`) driven by the wall, not by the box."""
    g = mat["starts"]
    return g[g["drive"] == "wall"]


def _alternatives(ctx: Context, starts: pd.DataFrame) -> list[tuple[str, pd.Series, dict]]:
    """(label, steady slopes, {alternative: (deg, standard uncertainty)}) for each start of the base
    and each other setting's flat, free, wall-driven runs, for the figure of question 1."""
    def of(mat) -> dict:
        t, joint, out = mat["theory"], mat.get("joint"), {}
        if t is not None and not t["cyclic_reason"]:
            out["beta_cyclic"] = (t["beta_cyclic_deg"], mat["beta_cyclic_sd"])
        out["phi (force ratio)"] = (mat["phi"], mat["phi_err"])
        if joint is not None and joint["phi_sd_deg"] is not None and not joint["at_bound"]:
            out["phi (joint fit)"] = (joint["phi_deg"], joint["phi_sd_deg"])
        return out

    base = of(ctx.base)
    if (own := _regime_shaken(ctx, starts)) is not None:
        base[VIBRATED] = (float(own["beta_steady_deg"].mean()), _sem(own["beta_steady_deg"]))
    groups = [(f"{_start_label(s)} start", g["beta_steady_deg"].dropna(), base)
              for s, g in starts.groupby("initial_slope_deg")]
    for mat in ctx.materials.values():
        if mat["is_base"] or mat["theory"] is None:
            continue
        alternatives = of(mat)
        if (own := _regime_shaken(ctx, _wall_driven(mat))) is not None:
            alternatives[VIBRATED] = (float(own["beta_steady_deg"].mean()), _sem(own["beta_steady_deg"]))
        for slope, g in _wall_driven(mat).groupby("initial_slope_deg"):
            g = g["beta_steady_deg"].dropna()
            if len(g):
                groups.append((mat["setting"].replace(", ", "\n") + (f"\n{slope:g} deg start" if slope else ""),
                               g, alternatives))
    return groups


def _starts_agree(starts: pd.DataFrame) -> tuple[str, float]:
    """Whether the starts' steady slopes differ from one another: one-way ANOVA over the starts
    (an attractor forgets its start), as words and p; ("", NaN) with fewer than 2 starts of 2 runs."""
    groups = [g["beta_steady_deg"].dropna() for _, g in starts.groupby("initial_slope_deg")]
    groups = [g for g in groups if len(g) >= 2]
    if len(groups) < 2:
        return "", float("nan")
    test = stats.f_oneway(*groups)
    n = sum(map(len, groups))
    return (f"; the starts {'differ' if test.pvalue < 0.05 else 'do not differ'} from one another "
            f"(one-way ANOVA over {len(groups)} starts, {n} runs: F = {test.statistic:.2f}, p = {test.pvalue:.2g})",
            float(test.pvalue))


def _second_regime(doc: "Doc", ctx: Context) -> tuple[str, str, bool | None]:
    """Question 1 in the other friction regimes: (each start's steady slope against its own
    beta_cyclic where it has one, its phi and its joint-fit phi, and whether the starts agree, for
    the answer; what is still open and what would close it, for what would close it; whether the
    regimes with sloped starts are decided as the base is, None where none has them); each start's
    slope and p-values go to the .json summary (`regime[setting].beta_steady_deg.start_S`). A
    regime is decided when every alternative is excluded for every start, or one holds for every
    start (at least 4 runs a start, the starts not differing, each start shown near it:
    `_near_every_start`) and the others are excluded; until then
    an alternative that holds at every start is not asked to be excluded, and one excluded for some
    starts only asks whether the starts reach one slope (`_starts_apart`); where the starts differ,
    the slope depends on its start within its cycles, and whether the lowest start still climbs
    (`_starts_differ`) is what is asked. A plane start
    of equal mass meets the wall at h0 - (L/2) tan(beta), so in a box of length L no plane start is
    steeper than atan(2 h0 / L); a start sloped over a stretch from the wall and level beyond
    (`geometry.initial_slope_length_m`) holds the same grains at a steeper slope."""
    words, closes, unmeasured, sloped, decided = [], [], [], False, []
    for mat in ctx.materials.values():
        t = mat["theory"]
        if mat["is_base"] or t is None:
            continue
        runs = _wall_driven(mat)
        by_start = {s: g["beta_steady_deg"].dropna() for s, g in runs.groupby("initial_slope_deg")}
        by_start = {s: v for s, v in by_start.items() if len(v)}
        if not by_start:
            continue
        sloped |= len(by_start) > 1
        phi, phi_se = mat["phi"], mat["phi_err"]
        cyclic = not t["cyclic_reason"]
        beta_c, sd = (t["beta_cyclic_deg"], mat["beta_cyclic_sd"]) if cyclic else (float("nan"), float("nan"))
        alternatives = ([("beta_cyclic", beta_c, sd)] if cyclic else []) + [("phi", phi, phi_se)]
        own = _regime_shaken(ctx, runs)
        shaken = own["beta_steady_deg"] if own is not None else None
        if shaken is not None:
            alternatives.append((VIBRATED, float(shaken.mean()), _sem(shaken)))
        per_start, tested = [], {name: [] for name, _, _ in alternatives}   # (values, mean - it, its SD, p)
        for slope, v in by_start.items():
            parts = []
            for name, target, target_sd in alternatives:
                if name == VIBRATED:
                    p, said = _against_shaken(v, runs[runs["initial_slope_deg"] == slope], own)
                    tested[name].append((v, float(v.mean() - target), target_sd, p))
                    parts.append(f"{name} {_pm(shaken)}{said}")
                    continue
                p = (compare_to_theory(v, target, target_sd).p_value if len(v) > 1 and np.isfinite(target_sd)
                     else float("nan"))
                tested[name].append((v, float(v.mean() - target), target_sd, p))
                test = (f" (p = {p:.2g})" if np.isfinite(p) else
                        " (untested: phi's interval reaches where no cyclic solution exists)"
                        if name == "beta_cyclic" and len(v) > 1 else "")
                shown = np.isfinite(target_sd) if name == "beta_cyclic" else np.isfinite(p)  # phi's SD with its test
                parts.append(f"{name} {target:.1f}" + (f" +/- {target_sd:.1f}" if shown else "") + test)
            parts += _against_joint(v, mat.get("joint"))
            doc.number(f"regime[{mat['setting']}].beta_steady_deg.start_{slope:g}", v, "deg",
                       beta_cyclic_deg=beta_c if cyclic else None, phi_deg=phi,
                       **{f"p_against_{name.replace(' ', '_')}": (t[-1][3] if np.isfinite(t[-1][3]) else None)
                          for name, t in tested.items()})
            per_start.append(f"{_start_label(slope)} start {_pm(v)} deg{_window(runs, slope)}"
                             + _earlier_window(runs, slope, ctx.per_cycle)
                             + (" (no beta_cyclic at its mean phi)" if not cyclic else "")
                             + " against its " + (", its ".join(parts[:-1]) + " and its " if len(parts) > 1 else "")
                             + parts[-1])
        agree, p_agree = _starts_agree(runs) if len(by_start) > 1 else ("", float("nan"))
        drifts = slope_drift(ctx.per_cycle, runs)
        drift = drifts.dropna()
        differ = _starts_differ(by_start, drifts.groupby(runs["initial_slope_deg"]), p_agree)
        words.append(f"{mat['setting']} (phi {phi:.1f} deg): " + "; ".join(per_start) + agree
                     + (f", drifting {_pm(drift)} deg/cycle over its window" if len(drift) else "")
                     + (f"; {differ[0]}" if differ else ""))
        if len(by_start) > 1:
            core = float(_core_s(runs).median())
            still = {name: open_rows for name, rows in tested.items()   # NaN p: open
                     if (open_rows := [r for r in rows if not r[3] < 0.05])}
            holds = [name for name, rows in tested.items() if all(r[3] >= 0.05 for r in rows)]
            # an alternative holding at every start while others are open is not to be excluded itself
            sole = holds[0] if len(holds) == 1 and len(still) > 1 else None
            # where the starts differ, whether the lowest climbs decides before any alternative's runs
            open_ = [f"{name} for {len(rows)} of {len(tested[name])} starts"
                     + ("" if differ else ", it holds at every start: the others to exclude" if name == sole
                        else ", " + _close_open_starts(rows, core, mat, shaken if name == VIBRATED else None))
                     for name, rows in still.items()]
            few = p_agree >= 0.05 and min(map(len, by_start.values())) < 4
            decided.append(not open_ or (len(holds) == len(open_) == 1 and p_agree >= 0.05 and not few))
            if decided[-1] and open_:   # one holds, the others excluded: is it shown near each start?
                near, far = _near_every_start(doc, mat, holds[0], alternatives, by_start, core, shaken)
                decided[-1] = not far
                words[-1] += f"; {near}"
                if far:
                    closes.append(f"{mat['setting']}: {far}")
                continue
            if decided[-1]:
                words[-1] += "; so none of them: each excluded at every start"
                continue
            apart = ("whether its starts reach one slope: fewer than 4 runs a start" if few else
                     _starts_apart(by_start, still, tested, core) if p_agree >= 0.05 else differ[1])
            parts = ([f"not excluded: {'; '.join(open_)}"] if open_ else []) + ([apart] if apart else [])
            if parts:
                closes.append(f"{mat['setting']}: " + "; ".join(parts))
            continue
        if not cyclic:
            continue
        h0, length = float(runs["h0_nominal_m"].iloc[0]), float(runs["length_m"].iloc[0])
        steepest = math.degrees(math.atan(2 * h0 / length))
        unmeasured.append(f"{mat['setting']}: no sloped start measured; in its box ({length:g} m, for its cyclic wedge) "
                          f"no plane start of the same grains is steeper than {steepest:.1f} deg (it would meet the floor "
                          f"at the wall), against its beta_cyclic {beta_c:.1f}: starts at and above it sloped over a "
                          "stretch from the wall and level beyond (`geometry.initial_slope_length_m`, with the middle "
                          "pivot), as many runs a start")
    if not words:
        return "", ("a second friction regime: no sloped start measured outside the base material (the regime's "
                    "starts at its own beta_cyclic and steeper, with as many runs per start)"), None
    # one other regime with sloped starts is the question's second; the rest then need none
    return ("; the second friction regime" + ("" if sloped else ", flat starts only") + ": " + "; ".join(words),
            "; ".join(closes + ([] if sloped else unmeasured)), all(decided) if decided else None)


def _near_every_start(doc: "Doc", mat, sole: str, alternatives, by_start: dict, core_s: float,
                      shaken: pd.Series | None = None) -> tuple[str, str]:
    """An alternative that no start excludes while every start excludes the others is only
    consistent with the slope; that the slope tracks it takes each start shown within a margin
    of it (`equivalence_to_theory`, TOST at 5%), the margin half its distance to the nearest other
    alternative: a slope within it lies nearer to it than to any other. Returns (the words of the
    verdict, what would close it: "" where every start is within); each start's test goes to the
    .json summary (`regime[setting].near_<alternative>.start_S`)."""
    targets = {name: (target, sd) for name, target, sd in alternatives}
    target, target_sd = targets[sole]
    if len(targets) < 2:   # no other alternative to set a margin by
        return f"so {sole} at every start, the only alternative tested", ""
    nearest, margin = _nearest(sole, {name: t for name, (t, _) in targets.items()})
    tests = {s: (equivalence_of_means(v, shaken, margin) if sole == VIBRATED else
                 equivalence_to_theory(v, target, target_sd, margin)) for s, v in by_start.items()}
    _record_near(doc, f"regime[{mat['setting']}].near_{sole}", tests)
    rule = (f"within +/- {margin:.2g} deg of it, half its distance to {nearest} (each start's mean less {sole}, "
            f"its 90% interval with {sole}'s uncertainty: {_each_start(tests)})")
    far = {s: e for s, e in tests.items() if not e.within}
    if not far:
        return f"so {sole} at every start, {rule}, the others excluded at every start", ""
    against = {"reference": "the shaken pile"} if sole == VIBRATED else _seeds_of(mat)
    plans = "; ".join(f"the {_start_label(s)} start: "
                      + close_equivalence([by_start[s]], e.difference, margin, target_sd, core_s, **against)
                      for s, e in far.items())
    return (f"consistent with {sole} at every start and the others excluded at every start, but shown {rule} at "
            f"{len(tests) - len(far)} of {len(tests)} starts only: tracking {sole} is not settled",
            f"{sole} within +/- {margin:.2g} deg at every start (TOST): {plans}")


def _nearest(sole: str, targets: dict) -> tuple[str, float]:
    """The alternative nearest to `sole` among `targets` (name: deg) and half the distance to it:
    the margin within which a slope lies nearer to `sole` than to any other alternative."""
    nearest = min((n for n in targets if n != sole), key=lambda n: abs(targets[n] - targets[sole]))
    return nearest, abs(targets[nearest] - targets[sole]) / 2


def _each_start(tests: dict) -> str:
    """Each start's TOST in words: 'flat -1.5 (-3 to -0.01, TOST p = 0.36), ...'."""
    return ", ".join(f"{_start_label(s)} {e.difference:+.2g} ({e.low:+.2g} to {e.high:+.2g}, TOST p = {e.p_value:.2g})"
                     for s, e in tests.items())


def _record_near(doc: "Doc", key: str, tests: dict, **extra) -> None:
    """Each start's TOST to the .json summary, `<key>.start_S`."""
    for slope, e in tests.items():
        doc.number(f"{key}.start_{slope:g}", value=e.difference, unit="deg", n=e.n, margin_deg=e.margin,
                   ci90=[e.low, e.high], tost_p_value=e.p_value, within=e.within, **extra)


def _starts_apart(by_start: dict, still: dict, tested: dict, core_s: float) -> str:
    """Where an alternative is excluded for some starts and not for others while the starts do not
    differ, whether they reach one slope decides it: the runs per start that resolve the two
    farthest starts' difference at their pooled spread; "" where the starts' verdicts agree."""
    split = [name for name, rows in still.items() if len(rows) < len(tested[name])]
    if not split:
        return ""
    lo, hi, gap = _farthest_starts(by_start)
    return (f"whether its starts reach one slope ({' and '.join(split)} excluded for some starts only, the starts "
            f"not resolved apart): the {_start_label(lo)} and {_start_label(hi)} starts {gap:.2g} deg apart, "
            + close_difference([by_start[lo], by_start[hi]], gap, core_s))


def _farthest_starts(by_start: dict) -> tuple[float, float, float]:
    """The starts of the lowest and the highest mean steady slope, and the gap between them (deg)."""
    means = {s: float(v.mean()) for s, v in by_start.items()}
    lo, hi = min(means, key=means.get), max(means, key=means.get)
    return lo, hi, means[hi] - means[lo]


def _start_label(slope: float) -> str:
    return "flat" if slope == 0 else f"{slope:g} deg"


def _window(runs: pd.DataFrame, slope: float) -> str:
    """The steady window of a start's runs, in cycles: ' over cycles a-b' (medians over its runs)."""
    g = runs[runs["initial_slope_deg"] == slope]
    return f" over cycles {g['steady_from_cycle'].median():g}-{g['n_cycles'].median():g}" if len(g) else ""


def _earlier_window(runs: pd.DataFrame, slope: float, per_cycle: dict) -> str:
    """For a start whose runs ran longer than the shortest start's: its slope over the shortest
    start's window too (medians of its cycles), and how far each run moved from that window to
    its own (paired t, n - 1 dof); "" for a start of the shortest runs."""
    length = runs.groupby("initial_slope_deg")[["steady_from_cycle", "n_cycles"]].median()
    first, last = length.loc[length["n_cycles"].idxmin()]
    if length.loc[slope, "n_cycles"] <= last:
        return ""
    earlier, moved = [], []
    for _, r in runs[runs["initial_slope_deg"] == slope].iterrows():
        b = per_cycle[r["run_id"]]["beta_deg"]
        then = b[(b.index >= first) & (b.index <= last)].dropna()
        if len(then) and np.isfinite(r["beta_steady_deg"]):
            earlier.append(float(then.mean()))
            moved.append(float(r["beta_steady_deg"]) - earlier[-1])
    if len(moved) < 2:
        return ""
    p = stats.ttest_1samp(moved, 0.0).pvalue
    return (f" (over cycles {first:g}-{last:g}, as the shortest start: {_pm(pd.Series(earlier))} deg; each run moved "
            f"{_pm(pd.Series(moved))} deg from that window to its own, paired t p = {p:.2g})")


def _starts_differ(by_start: dict, drifts, p_agree: float) -> tuple[str, str] | None:
    """Where the starts' steady slopes differ (ANOVA p < 0.05): (words, what would close it) for a
    slope that depends on its start within the cycles run. The gap between the lowest and the
    highest start closes at the lowest start's drift over its window less the highest's (Welch's
    t interval, 95%): a rate resolved above 0 gives the cycles it needs; otherwise its upper bound
    gives the fewest further cycles before the gap could close, or none where that bound is not
    above 0. None where the starts do not differ."""
    if not p_agree < 0.05:
        return None
    lo, hi, gap = _farthest_starts(by_start)
    words = (f"its steady slope depends on its start within its cycles: the {_start_label(lo)} start "
             f"{gap:.2g} deg below the {_start_label(hi)} start")
    d_lo, d_hi = (drifts.get_group(s).dropna() if s in drifts.groups else pd.Series(dtype=float) for s in (lo, hi))
    if min(len(d_lo), len(d_hi)) < 2:
        return words, f"whether the gap closes: the {_start_label(lo)} and {_start_label(hi)} starts' drifts not measured"
    test = stats.ttest_ind(d_lo, d_hi, equal_var=False)
    ci = test.confidence_interval(0.95)
    rate, upper = float(d_lo.mean() - d_hi.mean()), float(ci.high)
    label = (f"the gap closes at {rate:.2g} deg/cycle ({ci.low:.2g} to {upper:.2g}, Welch's t on the two starts' "
             f"drifts over their windows, n = {len(d_lo)}/{len(d_hi)})")
    if ci.low > 0:
        return (words + f", and closing: {label}",
                f"whether the {_start_label(lo)} start reaches the {_start_label(hi)} start's slope: {label}, so the "
                f"{gap:.2g} deg in about {gap / rate:.0f} more cycles; runs that long (`bulldozer.min_cycles`) decide it")
    return (words + f", with no closing resolved: {label}",
            f"whether the {_start_label(lo)} and {_start_label(hi)} starts meet later: {label}; "
            + (f"at its upper bound the {gap:.2g} deg need at least {gap / upper:.0f} more cycles, runs extended past "
               "that (`bulldozer.min_cycles`) decide it" if upper > 0 else
               "no closing within its resolution, so more cycles do not decide it; a resolved gap at more cycles "
               "would make the start-dependence a finding"))


def _close_open_starts(rows, core_s: float, mat, shaken: pd.Series | None = None) -> str:
    """The runs per start that would resolve an alternative's smallest difference still open, from
    the starts not yet differing from it: `rows` of (values, mean - alternative, its SD, p); or
    the calibration seeds of `mat` (the regime's material) its uncertainty asks for first. Against
    the shaken pile (`shaken`, its steady slopes) both sides are ensembles: the runs per ensemble."""
    groups, delta = [v for v, _, _, _ in rows], min(abs(d) for _, d, _, _ in rows)
    if shaken is not None:
        return close_difference(groups + [shaken], delta, core_s, ensembles=len(groups) + 1)
    return close_against_theory(groups, delta, rows[0][2], core_s, **_seeds_of(mat))


def _regime_shaken(ctx: Context, runs: pd.DataFrame) -> pd.DataFrame | None:
    """The runs of a regime's own pile shaken in its box at its wall's x(t) (the vibrated repose
    angle of that regime: seed, beta_initial_deg, beta_steady_deg), None with fewer than 2."""
    if ctx.repose is None or ctx.repose.empty:
        return None
    own = _at_the_walls_motion(ctx.repose, runs)[["seed", "beta_initial_deg", "beta_steady_deg"]]
    own = own.dropna(subset=["beta_steady_deg"])
    return own if len(own) >= 2 else None


def _against_shaken(v: pd.Series, start: pd.DataFrame, own: pd.DataFrame) -> tuple[float, str]:
    """A start's steady slopes `v` (its runs `start`) against its regime's shaken runs `own`:
    Welch's t, paired where they are this start's own settled piles (`_same_piles`); (p, its words)."""
    if len(v) < 2:
        return float("nan"), f" (n = {len(v)}: untested)"
    pairs = _same_piles(start, own)
    if pairs is not None:
        test = stats.ttest_rel(pairs["wall"], pairs["shaken"])
        return float(test.pvalue), f" (the same {len(pairs)} settled piles, paired: p = {test.pvalue:.2g})"
    test = stats.ttest_ind(v, own["beta_steady_deg"], equal_var=False)
    return float(test.pvalue), f" (Welch p = {test.pvalue:.2g})"


def _seeds_of(mat) -> dict:
    """A material's calibration (`context.calibrate`) as the plans take it: the seeds made so far
    (None without any) and the core-seconds of one."""
    return {"theory_seeds": len(mat.get("phi_values", ())) or None,
            "core_s_per_seed": mat.get("seed_core_s", math.nan)}


def _against_joint(values, joint: dict | None) -> list[str]:
    """An ensemble of slopes against the joint fit's phi with its standard uncertainty (t, n - 1
    dof), as a list of at most one phrase; untested where the fit sits on its search domain's bound."""
    if joint is None or joint["phi_sd_deg"] is None or len(values) < 2:
        return []
    if joint["at_bound"]:
        return [f"joint-fit phi {joint['phi_deg']:.1f} (n = {joint['n']}, at the fit's bound: untested)"]
    p = compare_to_theory(values, joint["phi_deg"], joint["phi_sd_deg"]).p_value
    return [f"joint-fit phi {joint['phi_deg']:.1f} +/- {joint['phi_sd_deg']:.1f} (n = {joint['n']}; p = {p:.2g})"]


def _phi_w_sensitivity(mat) -> float:
    """|beta_cyclic(phi, phi_w + 5) - beta_cyclic(phi, phi_w - 5)| / 2, deg."""
    betas = []
    for dw in (-5.0, 5.0):
        try:
            betas.append(predict(mat["phi"], max(mat["phi_w"] + dw, 0.0))["beta_cyclic_deg"])
        except InvalidParameter:
            return float("nan")
    return abs(betas[1] - betas[0]) / 2 if None not in betas else float("nan")


def _against(values, target, target_sd=0.0) -> str:
    """How far an ensemble mean is from a theory value with its own standard uncertainty: the
    difference, in combined SDs, with the two-sided p of Student's t (n - 1 dof)."""
    v = pd.Series(values, dtype=float).dropna()
    if len(v) < 2 or not np.isfinite(target_sd):
        return f"{v.mean() - target:+.1f} deg from it, n = {len(v)}: not settled"
    c = compare_to_theory(v, target, target_sd)
    verdict = "differs" if c.p_value < 0.05 else "not distinguishable"
    return (f"{c.difference:+.1f} deg = {c.n_sd:.1f} combined SD, p = {c.p_value:.2g} with n = {c.n}: "
            f"{verdict}")
