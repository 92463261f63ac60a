"""The report's answers to the open questions: the verdicts on prescribed measurements, and what
would close an open one, against the power calculations they rest on."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from analysis.physics.design import runs_for_difference, runs_for_exponent, theory_sd_for_equivalence
from analysis.physics.statistics import compare_to_theory, equivalence_to_theory
from analysis.reports.answers import Answer, close_against_theory, close_difference, close_exponent, cost
from analysis.reports.context import Context, Measured
from analysis.reports.document import SUMMARY_MARK, Doc
from analysis.reports.scaling import _exponent_decision
from analysis.reports.slope import _slope_answer


def test_what_closes_a_difference_is_the_two_sample_runs_at_the_pooled_spread_and_their_cost():
    a, b = [0.0, 2.0, 4.0], [1.0, 3.0, 5.0]   # SD 2 in each
    n = runs_for_difference(2.0, 2.0, two_sample=True)
    assert n == 17
    text = close_difference([a, b], 2.0, 3600.0)
    assert text == (f"to resolve 2 at the pooled SD 2 (4 dof): {n} runs per ensemble "
                    f"({2 * n - 6} more in all, about {2 * n - 6} core-hours)")
    # where the runs made already reach the plan, the test's own dof fell short: one more a side
    assert cost(2, 2, 1800.0, have=4).endswith("one more run per ensemble (2 more in all, about 1 core-hours)")
    assert "no spread measured" in close_difference([[1.0], [2.0]], 1.0, 60.0)


def test_a_theory_too_uncertain_for_the_difference_is_said_to_need_a_tighter_theory_not_runs():
    text = close_against_theory([[6.0, 8.0], [7.0, 9.0]], 0.4, 0.8, 1000.0)
    assert text.startswith("no number of runs: the theory's own uncertainty (0.8) is too large to resolve 0.4")
    assert "below 0.14 first" in text
    text = close_against_theory([[6.0, 8.0], [7.0, 9.0]], 3.0, 0.3, 3600.0)
    assert text.startswith("to resolve 3 at the pooled SD 1.4 (2 dof) and the theory's 0.3: ")


def test_a_theory_too_uncertain_to_resolve_a_difference_asks_for_its_calibration_seeds_priced():
    from analysis.reports.answers import close_against_theory

    groups = [[6.0, 8.0], [7.0, 9.0]]
    plain = close_against_theory(groups, 0.28, 0.5, 3600.0)
    assert plain == ("no number of runs: the theory's own uncertainty (0.5) is too large to resolve 0.28; it must "
                     "shrink below 0.1 first")
    # from 20 seeds at SD 0.5, an SD of 0.1 takes 20 (0.5 / 0.1)^2 = 500 seeds: 480 more at 360 core-s each
    priced = close_against_theory(groups, 0.28, 0.5, 3600.0, theory_seeds=20, core_s_per_seed=360.0)
    assert priced == plain + ": 500 calibration seeds (480 more, about 48 core-hours)"


def test_what_shows_a_mean_near_a_theory_is_runs_or_first_the_calibration_seeds_its_uncertainty_asks_for():
    from analysis.physics.design import runs_for_equivalence, theory_sd_for_equivalence
    from analysis.reports.answers import close_equivalence

    groups = [[6.0, 8.0], [7.0, 9.0]]   # pooled SD 1.41
    n = runs_for_equivalence(np.sqrt(2.0), 0.1, 0.5, 2.0)
    assert close_equivalence(groups, 0.5, 2.0, 0.1, 3600.0).startswith(
        f"to show +0.5 within +/- 2 at the pooled SD 1.4 (2 dof) and the theory's 0.1: {n} runs per ensemble")
    assert close_equivalence(groups, 2.5, 2.0, 0.1, 3600.0).startswith("no number of runs at this difference")
    # a theory known to 1 deg cannot show 0.5 within 2 deg: its SD must reach `need` first, and from 30
    # calibration seeds that takes 30 (1 / need)^2 of them; at half `need`, a number of runs
    need = theory_sd_for_equivalence(0.5, 2.0)
    text = close_equivalence(groups, 0.5, 2.0, 1.0, 3600.0, theory_seeds=30)
    runs = runs_for_equivalence(np.sqrt(2.0), need / 2, 0.5, 2.0)
    assert text.startswith(f"no number of runs: the theory's own uncertainty (1) must shrink below {need:.2g} (about "
                           f"{int(np.ceil(30 / need ** 2))} calibration seeds against its 30)")
    seeds = int(np.ceil(30 * 4 / need ** 2))
    assert f"; with {seeds} calibration seeds ({seeds - 30} more), the theory's SD {need / 2:.2g}: {runs} runs" in text
    # each seed's cost, where known, prices the seeds asked for
    priced = close_equivalence(groups, 0.5, 2.0, 1.0, 3600.0, theory_seeds=30, core_s_per_seed=360.0)
    assert f"({seeds - 30} more, about {(seeds - 30) * 0.1:.2g} core-hours)" in priced


def test_what_closes_an_exponent_is_the_runs_per_stroke_at_the_spread_of_the_log():
    x = np.repeat([0.005, 0.01, 0.02], 2)
    y = x ** 2 * np.exp(np.tile([-0.2, 0.2], 3))     # log spread: SD 0.283 at each stroke
    sd = np.std([-0.2, 0.2], ddof=1)
    n = runs_for_exponent(sd, [0.005, 0.01, 0.02], 1.0)
    text = close_exponent(x, y, 0.0)
    assert text.startswith(f"exponents 1 apart over 3 strokes at the spread of the log, {sd:.2g} (3 dof): "
                           f"{n} runs per ensemble")
    assert close_exponent([0.01, 0.01], [1.0, 2.0], 0.0) == "at least two strokes first"


@pytest.mark.parametrize("b, se, verdict, decided", [
    (1.9, 0.1, "2, not 1 (p = ", True),
    (1.5, 0.5, "consistent with 1 (p = ", False),
    (1.5, 0.05, "neither 1 (p = ", True),
])
def test_an_exponent_decides_when_exactly_one_alternative_or_none_survives(b, se, verdict, decided):
    text, ok = _exponent_decision({"exponent": b, "exponent_err": se, "points": 12}, (1, 2))
    assert verdict in text and ok is decided and "(95%, 10 dof)" in text


def test_the_speeds_local_exponents_are_tested_pair_by_pair_and_a_creeping_stroke_only_bounds_its_own(tmp_path):
    from analysis.reports.measurements import power_law
    from analysis.reports.scaling import _scaling_answers

    strokes = np.repeat([0.005, 0.01, 0.02], 6)
    # speed ~ x0^2 up to 10 mm, ~ x0^1 beyond; a tight spread of log speed at 5 and 10 mm, a wide one at 20
    tight, wide = [0.05, -0.05, 0.03, -0.03, 0.0, 0.0], [1.5, -1.5, 1.0, -1.0, 0.0, 0.0]
    speed = np.where(strokes <= 0.01, (strokes / 0.01) ** 2, strokes / 0.01) * np.exp(tight + tight + wide)
    sweep = pd.DataFrame({"amplitude_m": strokes, "speed": speed, "roll_flux": speed, "wall_s": 100.0,
                          "D_xx": speed, "peclet_flowing": 1.0 + 0 * speed})
    fits = {q: power_law(strokes, speed) for q in ("speed", "roll_flux")}
    doc = _doc(tmp_path)
    _scaling_answers(doc, sweep, fits, power_law(speed, speed * 1.0001), None, [])
    (a, _) = doc.answers
    small = power_law(strokes[:12], speed[:12])
    lo_text, lo_ok = _exponent_decision(small, (1, 2))
    assert lo_ok and lo_text.startswith("2.") and f"5 to 10 mm x0^{lo_text}" in a.answer
    hi_text, hi_ok = _exponent_decision(power_law(strokes[6:], speed[6:]), (1, 2))
    assert not hi_ok and f"10 to 20 mm x0^{hi_text}" in a.answer
    assert "between 10 and 20 mm: exponents 1 apart" in a.closes and "between 5 and 10" not in a.closes
    # the 5 mm runs creeping: their speed an upper bound, the exponent above them a lower bound, untested
    doc = _doc(tmp_path)
    _scaling_answers(doc, sweep, fits, power_law(speed, speed * 1.0001), None, [0.005])
    (a, _) = doc.answers
    assert (f"5 to 10 mm x0^{small['exponent']:.2f} (SE {small['exponent_err']:.2f}, 10 dof), a lower bound (the 5 mm "
            "runs still creep") in a.answer and "between 5 and 10 mm: a speed of the creeping stroke" in a.closes
    assert f"10 to 20 mm x0^{hi_text}" in a.answer   # neither stroke creeps


def _starts(betas_by_start):
    rows = [{"initial_slope_deg": s, "seed": k + 1, "beta_steady_deg": b, "wall_s": 600.0, "core_s": 600.0,
             "base_material": True, "beta_initial_deg": s}
            for s, betas in betas_by_start.items() for k, b in enumerate(betas)]
    return pd.DataFrame(rows)


def _tests(starts, targets):
    from analysis.reports.slope import _theory_test

    return [_theory_test(name, s, g["beta_steady_deg"], t, sd) for name, t, sd in targets
            for s, g in starts.groupby("initial_slope_deg")]


def _answer_with_a_shaken_pile(tmp_path, starts, beta_cyclic_sd):
    """Question 1's answer for `starts` against beta_cyclic 9 deg (+/- beta_cyclic_sd), phi 15 deg
    and a shaken pile at 20 deg that every start differs from."""
    shaken = pd.DataFrame({"seed": [1, 2, 3], "beta_initial_deg": [20.0] * 3, "beta_steady_deg": [19.5, 20.5, 20.0],
                           "speed": [1e-7] * 3})
    ctx = Context(starts, starts, starts, starts, {}, {}, {}, shaken, "results/shaken")
    doc = Doc(Measured(starts, {}, {}, "s", "s.toml", "runs/s", []), tmp_path, tmp_path)
    tests = _tests(starts, [("beta_cyclic (9.0 deg)", 9.0, beta_cyclic_sd), ("phi (15.0 deg)", 15.0, 0.3)])
    tests += [{"alternative": "the vibrated repose angle (20.0 deg)", "start": s, "values": g["beta_steady_deg"],
               "difference": g["beta_steady_deg"].mean() - 20.0, "p": 1e-4, "shaken": shaken["beta_steady_deg"]}
              for s, g in starts.groupby("initial_slope_deg")]
    _slope_answer(doc, ctx, starts, tests)
    (a,) = doc.answers
    return a


def test_the_slope_question_is_settled_when_one_alternative_holds_for_every_start_and_the_others_fail(tmp_path):
    starts = _starts({0.0: [8.9, 9.1, 9.0], 20.0: [9.2, 8.8, 9.0]})
    a = _answer_with_a_shaken_pile(tmp_path, starts, beta_cyclic_sd=0.2)
    assert a.settled and "consistent with beta_cyclic (9.0 deg), with no other tested" in a.answer
    assert "phi (15.0 deg): 2 of 2 starts differ" in a.answer and "n = 3/3 per start" in a.test
    anova = stats.f_oneway([8.9, 9.1, 9.0], [9.2, 8.8, 9.0])
    assert (f"; the starts do not differ from one another (one-way ANOVA over 2 starts, 6 runs: "
            f"F = {anova.statistic:.2f}, p = {anova.pvalue:.2g})") in a.answer
    assert "a second friction regime" in a.closes   # the question asks for two; one is measured


def test_an_alternative_no_start_excludes_settles_the_slope_question_only_when_each_start_is_shown_near_it(tmp_path):
    starts = _starts({0.0: [8.9, 9.1, 9.0], 20.0: [9.2, 8.8, 9.0]})
    # beta_cyclic 9 +/- 0.2: each start within +/- 3 deg of it (half its distance to phi, 15)
    a = _answer_with_a_shaken_pile(tmp_path, starts, beta_cyclic_sd=0.2)
    e = equivalence_to_theory([8.9, 9.1, 9.0], 9.0, 0.2, 3.0)
    assert a.settled and e.within
    assert (f"consistent with beta_cyclic (9.0 deg), with no other tested, and within +/- 3 deg of it (half its "
            f"distance to phi (15.0 deg)) at 2 of 2 starts (flat {e.difference:+.2g} ({e.low:+.2g} to {e.high:+.2g}, "
            f"TOST p = {e.p_value:.2g}), 20 deg ") in a.answer
    # beta_cyclic known to 1.5 deg only: no start excludes it, phi is excluded at both, yet the 90% interval
    # of each start's difference (t on 2 dof with the theory's 1.5 in quadrature) reaches past 3 deg
    a = _answer_with_a_shaken_pile(tmp_path, starts, beta_cyclic_sd=1.5)
    e = equivalence_to_theory([8.9, 9.1, 9.0], 9.0, 1.5, 3.0)
    assert not e.within and e.high > 3.0
    assert not a.settled and "at 0 of 2 starts (flat " in a.answer and "tracking beta_cyclic (9.0 deg) is not settled" in a.answer
    assert "beta_cyclic (9.0 deg) within +/- 3 deg at every start (TOST): the flat start: no number of runs: the theory's " \
           "own uncertainty (1.5) must shrink below" in a.closes


def test_starts_whose_steady_slopes_differ_are_said_to_differ():
    from analysis.reports.slope import _starts_agree

    apart, p = _starts_agree(_starts({0.0: [5.0, 5.2, 4.8], 9.0: [5.1, 4.9, 5.0], 25.0: [9.0, 9.2, 8.8]}))
    assert apart.startswith("; the starts differ from one another (one-way ANOVA over 3 starts, 9 runs")
    assert p < 1e-4 and apart.endswith(f"p = {p:.2g})")
    assert _starts_agree(_starts({0.0: [5.0, 5.2], 9.0: [5.1]}))[0] == ""   # one start with a spread


def test_an_alternative_that_holds_start_by_start_does_not_settle_the_question_when_the_starts_differ(tmp_path):
    starts = _starts({0.0: [8.0, 8.2, 7.8], 20.0: [9.9, 10.1, 10.0]})   # both within a wide theory SD of 9
    a = _answer_with_a_shaken_pile(tmp_path, starts, beta_cyclic_sd=1.5)
    assert "beta_cyclic (9.0 deg): 0 of 2 starts differ" in a.answer
    assert not a.settled and "each start consistent with beta_cyclic (9.0 deg)" in a.answer
    assert "whether the starts reach one slope: they differ (p = " in a.closes


def test_the_slope_question_stays_open_without_the_shaken_pile_and_says_what_resolves_the_rest(tmp_path):
    starts = _starts({0.0: [7.0, 9.0, 8.0], 20.0: [6.0, 10.0, 8.0]})
    ctx = Context(starts, starts, starts, starts, {}, {}, {})
    doc = Doc(Measured(starts, {}, {}, "s", "s.toml", "runs/s", []), tmp_path, tmp_path)
    _slope_answer(doc, ctx, starts, _tests(starts, [("beta_cyclic (9.0 deg)", 9.0, 0.2),
                                                    ("phi (10.0 deg)", 10.0, 0.2)]))
    (a,) = doc.answers
    assert not a.settled and "the vibrated repose angle: not measured" in a.closes
    # phi is 2 deg above every start's mean, unresolved with 3 runs: the runs that resolve 2 deg
    assert "phi (10.0 deg): to resolve 2 at the pooled SD 1.6 (4 dof) and the theory's 0.2: " in a.closes


def _doc(tmp_path):
    return Doc(Measured(pd.DataFrame({"x": [1]}), {}, {}, "s", "s.toml", "runs/s", []), tmp_path, tmp_path)


def test_the_answers_stand_before_the_summary_and_in_the_json(tmp_path):
    m = Measured(pd.DataFrame({"x": [1]}), {}, {}, "s", "s.toml", "runs/s", [])
    doc = Doc(m, tmp_path / "figures", tmp_path)
    doc.lines += ["# title", "", "## Summary", "", SUMMARY_MARK, ""]
    doc.finding("a finding")
    doc.answer(Answer("2. Q", "x0^2 | or 1", "t", True))
    doc.answer(Answer("5. Lid", "none", "Welch", False, "7 runs per ensemble"))
    doc.write(tmp_path / "r.md")
    text = (tmp_path / "r.md").read_text()
    assert text.index("## The answers") < text.index("## Summary") < text.index("- a finding")
    assert "| 2. Q | x0^2 / or 1 | t | settled | - |" in text    # a pipe in a cell cannot break the table
    assert "| 5. Lid | none | Welch | open | 7 runs per ensemble |" in text
    summary = json.loads((tmp_path / "r.json").read_text())
    assert [a["settled"] for a in summary["answers"]] == [True, False]


def test_a_second_regime_with_flat_starts_only_is_tested_against_its_own_beta_cyclic_and_its_box_bounds_the_starts(
        tmp_path):
    from analysis.physics.coulomb import predict
    from analysis.reports.slope import _second_regime

    starts = _starts({0.0: [8.9, 9.1, 9.0], 20.0: [9.2, 8.8, 9.0]})
    strong = pd.DataFrame({"run_id": ["s1", "s2", "s3"], "beta_steady_deg": [18.0, 19.0, 17.0], "drive": "wall",
                           "lid_kg": 0.0, "h0_nominal_m": 0.1, "length_m": 0.44, "steady_from_cycle": 10,
                           "n_cycles": 20, "initial_slope_deg": 0.0})
    per_cycle = {r: {"beta_deg": pd.Series(17.0 + 0.1 * np.arange(20), index=np.arange(20))} for r in strong["run_id"]}
    theory = predict(26.0, 10.0)
    materials = {"base": {"is_base": True, "theory": predict(14.0, 10.0)},
                 "strong": {"is_base": False, "setting": "strong", "phi": 26.0, "phi_err": 1.0, "theory": theory,
                            "beta_cyclic_sd": 0.5, "runs": strong, "starts": strong}}
    ctx = Context(starts, starts, starts, starts, materials, per_cycle, {})
    words, close, decided = _second_regime(_doc(tmp_path), ctx)
    assert decided is None   # no sloped start in another regime: the base alone decides
    p = stats.ttest_1samp([18.0, 19.0, 17.0], theory["beta_cyclic_deg"]).pvalue  # with a theory SD of 0.5: larger
    assert f"strong (phi 26.0 deg): flat start 18 +/- 2.5 (n = 3) deg over cycles 10-20 against its beta_cyclic " \
           f"{theory['beta_cyclic_deg']:.1f} +/- 0.5 (p = " in words
    assert float(words.split("p = ")[1].split(")")[0]) > p
    assert ", drifting 0.1 +/- 0 (n = 3) deg/cycle" in words   # the prescribed 0.1 deg a cycle over the window
    # and against its phi: 8 deg below, SE 0.577 and phi's 1.0 in quadrature, t = 6.93 on 2 dof
    p_phi = 2 * stats.t.sf(8.0 / np.hypot(np.std([18.0, 19.0, 17.0], ddof=1) / np.sqrt(3), 1.0), 2)
    assert f" and its phi 26.0 +/- 1.0 (p = {p_phi:.2g}), drifting" in words and p_phi < 0.05
    # h0 - (L/2) tan(beta) = 0 at atan(2 h0 / L) = 24.4 deg
    assert "no plane start of the same grains is steeper than 24.4 deg" in close
    assert "`geometry.initial_slope_length_m`" in close   # what makes the steeper starts
    # a setting without a cyclic solution: tested against its phi and its joint-fit phi only, no box to close
    edge = strong.assign(run_id=["e1", "e2", "e3"], beta_steady_deg=[30.0, 33.0, 36.0])
    per_cycle.update({r: per_cycle["s1"] for r in edge["run_id"]})
    joint = {"phi_deg": 33.0, "phi_sd_deg": 4.0, "at_bound": False, "n": 6}
    materials["edge"] = {"is_base": False, "setting": "edge", "phi": 25.0, "phi_err": 1.2, "theory": predict(25.0, 42.0),
                         "beta_cyclic_sd": float("nan"), "runs": edge, "starts": edge, "joint": joint}
    assert materials["edge"]["theory"]["cyclic_reason"]
    words, close, _ = _second_regime(_doc(tmp_path), ctx)
    p_joint = 2 * stats.t.sf(0.0 / np.hypot(np.std([30.0, 33.0, 36.0], ddof=1) / np.sqrt(3), 4.0), 2)
    assert ("edge (phi 25.0 deg): flat start 33 +/- 7.5 (n = 3) deg over cycles 10-20 (no beta_cyclic at its mean phi) "
            "against its phi "
            "25.0 +/- 1.2 (p = ") in words
    assert f" and its joint-fit phi 33.0 +/- 4.0 (n = 6; p = {p_joint:.2g}), drifting" in words and p_joint == 1.0
    assert "edge:" not in close and close.count("its box") == 1
    # the figure's groups: the base's starts, then each setting, each with the alternatives it has
    from analysis.reports.slope import _alternatives
    from analysis.views.reproduction import slope_alternatives_figure
    materials["base"].update(setting="base", phi=14.0, phi_err=0.5, beta_cyclic_sd=0.3, runs=starts, starts=starts)
    groups = _alternatives(ctx, starts)
    assert [g[0] for g in groups] == ["flat start", "20 deg start", "strong", "edge"]
    assert set(groups[0][2]) == {"beta_cyclic", "phi (force ratio)"}   # no joint fit, no shaken pile
    assert set(groups[3][2]) == {"phi (force ratio)", "phi (joint fit)"}   # no cyclic solution
    assert groups[3][2]["phi (joint fit)"] == (33.0, 4.0) and list(groups[3][1]) == [30.0, 33.0, 36.0]
    ax = slope_alternatives_figure(groups).get_axes()[0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["flat start", "20 deg start", "strong", "edge"]
    joint["at_bound"] = True
    assert set(_alternatives(ctx, starts)[3][2]) == {"phi (force ratio)"}   # a fit at its bound is not drawn
    assert "its joint-fit phi 33.0 (n = 6, at the fit's bound: untested)" in _second_regime(_doc(tmp_path), ctx)[0]
    del materials["edge"]
    doc = Doc(Measured(starts, {}, {}, "s", "s.toml", "runs/s", []), tmp_path, tmp_path)
    _slope_answer(doc, ctx, starts, _tests(starts, [("beta_cyclic (9.0 deg)", 9.0, 0.2)]))
    (a,) = doc.answers
    assert "the second friction regime, flat starts only: strong" in a.answer
    assert "strong: no sloped start measured; in its box (0.44 m" in a.closes


def test_a_second_regime_with_sloped_starts_is_tested_start_by_start_and_across_its_starts(tmp_path):
    from analysis.physics.coulomb import predict
    from analysis.reports.slope import _alternatives, _second_regime

    starts = _starts({0.0: [8.9, 9.1, 9.0], 20.0: [9.2, 8.8, 9.0]})
    theory = predict(26.0, 10.0)   # beta_cyclic 23.2
    slopes = {0.0: [18.0, 19.0, 17.0, 18.0], 23.0: [18.5, 17.5, 18.0, 19.0], 30.0: [24.0, 25.0, 26.0, 25.0]}
    runs = pd.DataFrame([{"run_id": f"s{s:g}-{k}", "beta_steady_deg": b, "drive": "wall", "lid_kg": 0.0,
                          "h0_nominal_m": 0.1, "length_m": 0.44, "initial_slope_deg": s, "steady_from_cycle": 10,
                          "n_cycles": 20, "wall_s": 1000.0}
                         for s, bs in slopes.items() for k, b in enumerate(bs)])
    # each run's slope a line over its window: the flat start climbing 0.1 deg a cycle, the 30 deg one level
    drift = {"s0-0": 0.10, "s0-1": 0.12, "s0-2": 0.08, "s0-3": 0.10, "s30-0": -0.02, "s30-1": 0.0, "s30-2": 0.02}
    per_cycle = {r: {"beta_deg": pd.Series(18.0 + drift.get(r, 0.0) * np.arange(20), index=np.arange(20))}
                 for r in runs["run_id"]}
    materials = {"base": {"is_base": True, "theory": predict(14.0, 10.0), "setting": "base", "phi": 14.0, "phi_err": 0.5,
                          "beta_cyclic_sd": 0.3, "starts": starts, "runs": starts},
                 "strong": {"is_base": False, "setting": "strong", "phi": 26.0, "phi_err": 1.0, "theory": theory,
                            "beta_cyclic_sd": 0.5, "runs": runs[runs["initial_slope_deg"] == 0], "starts": runs}}
    ctx = Context(starts, starts, starts, starts, materials, per_cycle, {})
    doc = _doc(tmp_path)
    words, close, decided = _second_regime(doc, ctx)
    assert words.startswith("; the second friction regime: strong (phi 26.0 deg): flat start 18 +/- ")
    steep = next(n for n in doc.numbers if n["key"] == "regime[strong].beta_steady_deg.start_30")
    assert steep["values"] == slopes[30.0] and steep["p_against_beta_cyclic"] == pytest.approx(
        compare_to_theory(slopes[30.0], theory["beta_cyclic_deg"], 0.5).p_value)
    p = compare_to_theory(slopes[30.0], theory["beta_cyclic_deg"], 0.5).p_value
    assert f"; 30 deg start 25 +/- 1.3 (n = 4) deg over cycles 10-20 against its beta_cyclic {theory['beta_cyclic_deg']:.1f} +/- 0.5 " \
           f"(p = {p:.2g})" in words
    anova = stats.f_oneway(*slopes.values())
    assert (f"; the starts differ from one another (one-way ANOVA over 3 starts, 12 runs: F = {anova.statistic:.2f}, "
            f"p = {anova.pvalue:.2g})") in words
    # the flat and the 23 deg starts lie below both (p 0.004-0.005); the 30 deg one excludes neither
    # (p 0.069 against beta_cyclic, 0.42 against phi): each is open for one start of three
    assert [compare_to_theory(v, theory["beta_cyclic_deg"], 0.5).p_value < 0.05 for v in slopes.values()] \
        == [True, True, False]
    assert "strong: not excluded: beta_cyclic for 1 of 3 starts; phi for 1 of 3 starts; " in close
    # the starts differ, so the slope depends on its start within its cycles: what is open is whether the
    # flat start (18) reaches the 30 deg one (25), the gap closing at 0.1 - 0 deg a cycle
    test = stats.ttest_ind([0.10, 0.12, 0.08, 0.10], [-0.02, 0.0, 0.02, 0.0], equal_var=False)
    ci = test.confidence_interval(0.95)
    label = (f"the gap closes at 0.1 deg/cycle ({ci.low:.2g} to {ci.high:.2g}, Welch's t on the two starts' drifts "
             "over their windows, n = 4/4)")
    assert ci.low > 0 and f"the flat start 7 deg below the 30 deg start, and closing: {label}" in words
    assert (f"whether the flat start reaches the 30 deg start's slope: {label}, so the 7 deg in about 70 more cycles; "
            "runs that long (`bulldozer.min_cycles`) decide it") in close
    assert "flat start 18 +/- 1.3 (n = 4) deg over cycles 10-20 against" in words
    assert decided is False   # so question 1 is not settled, whatever the base says
    # the flat start level as well: no closing resolved, and its upper bound gives the fewest cycles
    drift.update({"s0-0": 0.01, "s0-1": -0.01, "s0-2": 0.02, "s0-3": -0.02})
    per_cycle.update({r: {"beta_deg": pd.Series(18.0 + drift.get(r, 0.0) * np.arange(20), index=np.arange(20))}
                      for r in runs["run_id"]})
    words, close, _ = _second_regime(_doc(tmp_path), ctx)
    high = stats.ttest_ind([0.01, -0.01, 0.02, -0.02], [-0.02, 0.0, 0.02, 0.0], equal_var=False).confidence_interval().high
    assert "7 deg below the 30 deg start, with no closing resolved: the gap closes at 0 deg/cycle" in words
    assert f"at its upper bound the 7 deg need at least {7 / high:.0f} more cycles" in close
    # every start far below both alternatives, 4 runs each: decided (none of them)
    low = runs.assign(beta_steady_deg=runs["beta_steady_deg"] - runs["initial_slope_deg"].map({0.0: 0, 23.0: 0, 30.0: 7}))
    materials["strong"] = {**materials["strong"], "starts": low}
    assert _second_regime(_doc(tmp_path), ctx)[2] is True
    materials["strong"] = {**materials["strong"], "starts": runs}
    assert "no sloped start measured" not in close and "flat starts only" not in words
    labels = [g[0] for g in _alternatives(ctx, starts)]
    assert labels == ["flat start", "20 deg start", "strong", "strong\n23 deg start", "strong\n30 deg start"]
    # a third regime with flat starts only is not asked for once one other regime has its starts
    flat_only = runs[runs["initial_slope_deg"] == 0].assign(run_id=lambda f: "r" + f["run_id"])
    per_cycle.update({r: per_cycle["s0-0"] for r in flat_only["run_id"]})
    materials["rough"] = {**materials["strong"], "setting": "rough", "runs": flat_only, "starts": flat_only}
    words, close, _ = _second_regime(_doc(tmp_path), ctx)
    assert "rough (phi 26.0 deg): flat start" in words and "rough: no sloped start measured" not in close
    del materials["strong"]
    assert "rough: no sloped start measured" in _second_regime(_doc(tmp_path), ctx)[1]


def test_a_second_regime_whose_alternative_holds_at_every_start_asks_only_to_exclude_the_others(tmp_path):
    from analysis.physics.coulomb import predict
    from analysis.reports.answers import close_difference
    from analysis.reports.slope import _second_regime

    starts = _starts({0.0: [8.9, 9.1, 9.0], 20.0: [9.2, 8.8, 9.0]})
    theory = predict(26.0, 10.0)   # beta_cyclic 23.2

    def regime(slopes, beta_cyclic_sd=0.5):
        runs = pd.DataFrame([{"run_id": f"s{s:g}-{k}", "beta_steady_deg": b, "drive": "wall", "lid_kg": 0.0,
                              "h0_nominal_m": 0.1, "length_m": 0.44, "initial_slope_deg": s,
                              "steady_from_cycle": 10, "n_cycles": 20, "wall_s": 1000.0}
                             for s, bs in slopes.items() for k, b in enumerate(bs)])
        materials = {"base": {"is_base": True, "theory": predict(14.0, 10.0)},
                     "strong": {"is_base": False, "setting": "strong", "phi": 26.0, "phi_err": 1.0, "theory": theory,
                                "beta_cyclic_sd": beta_cyclic_sd, "runs": runs, "starts": runs,
                                "phi_values": np.full(30, 26.0)}}
        per_cycle = {r: {"beta_deg": pd.Series(18.0, index=np.arange(20))} for r in runs["run_id"]}
        doc = _doc(tmp_path)
        out = _second_regime(doc, Context(starts, starts, starts, starts, materials, per_cycle, {}))
        numbers.clear()
        numbers.update({n["key"]: n for n in doc.numbers})
        return out

    numbers = {}

    # beta_cyclic not excluded at any start (p 0.28-0.50); phi excluded at the flat start only (p 0.042),
    # open at the others (0.054, 0.24); the starts do not differ (ANOVA p 0.19)
    slopes = {0.0: [22.0, 22.5, 23.0, 22.5], 23.0: [22.0, 23.0, 22.5, 23.5], 30.0: [22.0, 25.0, 23.0, 26.0]}
    assert [compare_to_theory(v, 26.0, 1.0).p_value < 0.05 for v in slopes.values()] == [True, False, False]
    _, close, decided = regime(slopes)
    assert decided is False
    # beta_cyclic's own gaps (0.04-0.7 deg) are not what is open; phi's smallest (2 deg, the 30 deg start) is
    assert "not excluded: beta_cyclic for 3 of 3 starts, it holds at every start: the others to exclude; " \
           "phi for 2 of 3 starts, no number of runs: the theory's own uncertainty (1) is too large to resolve 2;" \
           in close
    # phi's verdict depends on the start while the starts are not resolved apart: the flat and the 30 deg
    # starts, 1.5 deg apart, with the runs that resolve them
    assert ("whether its starts reach one slope (phi excluded for some starts only, the starts not resolved "
            "apart): the flat and 30 deg starts 1.5 deg apart, "
            + close_difference([slopes[0.0], slopes[30.0]], 1.5, 1000.0)) in close
    # phi excluded at every start as well, beta_cyclic excluded at none: that alone does not decide the
    # regime, each start must be shown within half beta_cyclic's distance to phi of it (TOST)
    near = {s: [22.3, 22.7, 22.5, 22.5] for s in slopes}   # 0.7 below beta_cyclic, 3.5 below phi
    assert all(compare_to_theory(v, 26.0, 1.0).p_value < 0.05 for v in near.values())
    beta_c = theory["beta_cyclic_deg"]
    margin = (26.0 - beta_c) / 2
    wide = equivalence_to_theory(near[0.0], beta_c, 0.5, margin)   # -0.7 +/- 1.19 at 90%: reaches past -1.4
    assert not wide.within and wide.low < -margin
    words, close, decided = regime(near)
    assert decided is False
    assert (f"consistent with beta_cyclic at every start and the others excluded at every start, but shown within "
            f"+/- {margin:.2g} deg of it, half its distance to phi") in words
    assert "at 0 of 3 starts only: tracking beta_cyclic is not settled" in words
    assert close.startswith(f"strong: beta_cyclic within +/- {margin:.2g} deg at every start (TOST): the flat start: ")
    need = theory_sd_for_equivalence(wide.difference, margin)
    assert need < 0.5 and (f"the theory's own uncertainty (0.5) must shrink below {need:.2g} (about "
                           f"{int(np.ceil(30 * (0.5 / need) ** 2))} calibration seeds against its 30)") in close
    entry = numbers["regime[strong].near_beta_cyclic.start_0"]
    assert entry["tost_p_value"] == pytest.approx(wide.p_value) and entry["within"] is False
    # with beta_cyclic known to 0.3 deg, slopes 0.5 below it (3.3 below phi) are within its margin at every
    # start: decided
    nearer = {s: [22.6, 22.8, 22.7, 22.7] for s in slopes}
    tight = equivalence_to_theory(nearer[0.0], beta_c, 0.3, margin)
    assert tight.within and compare_to_theory(nearer[0.0], 26.0, 1.0).p_value < 0.05
    words, close, decided = regime(nearer, beta_cyclic_sd=0.3)
    assert decided is True and close == ""
    assert words.endswith("the others excluded at every start") and "; so beta_cyclic at every start, within" in words
    assert f"flat {tight.difference:+.2g} ({tight.low:+.2g} to {tight.high:+.2g}, TOST p = {tight.p_value:.2g})" in words


def test_a_start_run_longer_than_the_others_is_also_read_over_their_window_and_its_move_tested():
    from analysis.reports.slope import _earlier_window

    # the flat start ran 41 cycles (window 20-41), the sloped one 21 (window 10-21); each flat run's
    # slope a step, 17 deg up to cycle 21 and 17 + k/2 after it: it moved 0.5-2 deg between the windows
    runs = pd.DataFrame([{"run_id": f"f{k}", "initial_slope_deg": 0.0, "steady_from_cycle": 20, "n_cycles": 41,
                          "beta_steady_deg": 17.0 + 0.5 * k} for k in range(1, 5)]
                        + [{"run_id": f"s{k}", "initial_slope_deg": 20.0, "steady_from_cycle": 10, "n_cycles": 21,
                            "beta_steady_deg": 19.0} for k in range(1, 4)])
    cycles = np.arange(42)
    per_cycle = {f"f{k}": {"beta_deg": pd.Series(np.where(cycles <= 21, 17.0, 17.0 + 0.5 * k), index=cycles)}
                 for k in range(1, 5)}
    moved = [0.5, 1.0, 1.5, 2.0]
    p = stats.ttest_1samp(moved, 0.0).pvalue
    assert _earlier_window(runs, 0.0, per_cycle) == (
        f" (over cycles 10-21, as the shortest start: 17 +/- 0 (n = 4) deg; each run moved 1.25 +/- 1 (n = 4) deg "
        f"from that window to its own, paired t p = {p:.2g})")
    assert _earlier_window(runs, 20.0, per_cycle) == ""     # the shortest start itself


def test_a_second_regime_is_tested_against_its_own_shaken_pile_and_the_base_against_its_own(tmp_path):
    """The vibrated repose angle of a regime is its own pile's, shaken at its wall's x(t): Welch's t
    against each start, paired where the shaken runs are a start's own settled piles; the base's
    comparison and the figure keep each pile's shaken runs apart."""
    from analysis.physics.coulomb import predict
    from analysis.reports.slope import VIBRATED, _alternatives, _second_regime, _vibrated_repose

    base = _starts({0.0: [6.0, 6.2, 6.4]}).assign(material="base", amplitude_m=0.02, period_s=1.0, drive="wall",
                                                 speed=7e-4)
    theory = predict(26.0, 10.0)   # beta_cyclic 23.2
    slopes = {0.0: [18.0, 19.0, 17.0, 18.0], 30.0: [19.0, 18.0, 20.0, 19.0]}
    runs = pd.DataFrame([{"run_id": f"s{s:g}-{k}", "seed": k + 1, "beta_steady_deg": b, "beta_initial_deg": s,
                          "drive": "wall", "lid_kg": 0.0, "h0_nominal_m": 0.1, "length_m": 0.44, "initial_slope_deg": s,
                          "steady_from_cycle": 10, "n_cycles": 20, "wall_s": 1000.0, "material": "strong",
                          "amplitude_m": 0.02, "period_s": 1.0}
                         for s, bs in slopes.items() for k, b in enumerate(bs)])
    # the strong pile shaken from its 30 deg start (seeds 1-3, the same settled piles) holds 27-29 deg;
    # the base pile's shaken runs hold 20 deg, and one strong run shaken harder is not the wall's motion
    shaken = pd.DataFrame({"seed": [1, 2, 3, 1, 2, 1], "material": ["strong"] * 3 + ["base"] * 2 + ["strong"],
                           "amplitude_m": [0.02] * 5 + [0.04], "period_s": [1.0] * 5 + [0.5],
                           "beta_initial_deg": [30.0, 30.0, 30.0, 0.0, 0.0, 30.0],
                           "beta_steady_deg": [27.0, 28.0, 29.0, 19.5, 20.5, 5.0], "speed": [1e-7] * 6})
    per_cycle = {r: {"beta_deg": pd.Series(18.0, index=np.arange(20))} for r in runs["run_id"]}
    materials = {"base": {"is_base": True, "theory": predict(14.0, 10.0), "setting": "base", "phi": 14.0,
                          "phi_err": 0.5, "beta_cyclic_sd": 0.3, "starts": base, "runs": base},
                 "strong": {"is_base": False, "setting": "strong", "phi": 26.0, "phi_err": 1.0, "theory": theory,
                            "beta_cyclic_sd": 0.5, "runs": runs[runs["initial_slope_deg"] == 0], "starts": runs,
                            "phi_values": np.full(30, 26.0)}}
    ctx = Context(base, base, base, base, materials, per_cycle, {}, shaken, "results/shaken")
    doc = _doc(tmp_path)
    words, close, decided = _second_regime(doc, ctx)
    welch = stats.ttest_ind(slopes[0.0], [27.0, 28.0, 29.0], equal_var=False).pvalue
    paired = stats.ttest_rel(slopes[30.0][:3], [27.0, 28.0, 29.0]).pvalue
    assert f"its vibrated repose angle 28 +/- 2.5 (n = 3) (Welch p = {welch:.2g})" in words, words
    assert f"its vibrated repose angle 28 +/- 2.5 (n = 3) (the same 3 settled piles, paired: p = {paired:.2g})" in words
    assert welch < 0.05 and paired < 0.05
    steep = {n["key"]: n for n in doc.numbers}["regime[strong].beta_steady_deg.start_30"]
    assert steep["p_against_vibrated_repose_angle"] == pytest.approx(paired)
    # every start below all three alternatives, 4 runs each: decided, none of them
    assert decided is True and "so none of them: each excluded at every start" in words
    # the figure draws each pile's own shaken slope
    groups = {g[0]: g[2] for g in _alternatives(ctx, base)}
    assert groups["strong"][VIBRATED] == pytest.approx((28.0, 1 / np.sqrt(3)))
    assert groups["flat start"][VIBRATED] == pytest.approx((20.0, 0.5))
    # the base's starts against the base pile's shaken runs only
    tests = []
    assert "vibrated repose angle 20 +/- 6.4 (n = 2) deg" in _vibrated_repose(_doc(tmp_path), ctx, base, tests)
    # with the strong pile's shaken runs at its starts' slope, the others excluded, the regime tracks it
    # where each start is shown within half its distance to beta_cyclic (TOST against the shaken pile)
    ctx.repose.loc[:2, "beta_steady_deg"] = [18.5, 19.5, 18.0]
    words, close, decided = _second_regime(doc := _doc(tmp_path), ctx)
    assert decided is True and "so vibrated repose angle at every start, within +/- " in words
    near = {n["key"]: n for n in doc.numbers}["regime[strong].near_vibrated repose angle.start_0"]
    assert near["within"] and near["margin_deg"] == pytest.approx((theory["beta_cyclic_deg"] - 56 / 3) / 2)
    # spread wide, the shaken pile is not excluded and not shown near: runs per ensemble for both sides
    ctx.repose.loc[:2, "beta_steady_deg"] = [14.0, 19.0, 24.0]
    words, close, decided = _second_regime(_doc(tmp_path), ctx)
    assert decided is False and "tracking vibrated repose angle is not settled" in words
    assert "strong: vibrated repose angle within +/- 2.1 deg at every start (TOST): the flat start: no number of " \
           "runs: the shaken pile's own uncertainty (2.9) must shrink" in close
