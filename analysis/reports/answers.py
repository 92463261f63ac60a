"""The report's answers to the paper's open questions: one row a question, with the test that
decides it and, where it stays open, what would close it.

"What would close it" is computed from the runs' own spread (`analysis.physics.design`): the runs
per ensemble for which a two-sided test at 5% resolves the difference the runs show (or the
difference the question is about) with 80% power, and their cost at the median core-seconds of
the runs of that setting. A difference the runs show is an estimate: the runs it asks for are
what a real difference of that size would need, not a promise that more runs will find it.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import pandas as pd

from analysis.physics.design import (MAX_RUNS, pooled_sd, runs_against_theory, runs_for_difference,
                                     runs_for_equivalence, runs_for_exponent, theory_sd_for_equivalence)


@dataclass(frozen=True)
class Answer:
    question: str   # "1. Slope selection"
    answer: str     # what the runs say, in words
    test: str       # the test that decides it, with n and p
    settled: bool
    closes: str = ""   # what would close it (empty when settled)

    def row(self) -> list[str]:
        return [self.question, self.answer, self.test, "settled" if self.settled else "open",
                self.closes or "-"]

    def as_dict(self) -> dict:
        return asdict(self)


HEADER = ["question", "answer", "test (n, p)", "status", "what would close it"]


def _finite(values) -> np.ndarray:
    v = np.asarray(pd.to_numeric(pd.Series(values, dtype=object), errors="coerce"), dtype=float)
    return v[np.isfinite(v)]


def _hours(core_h: float) -> str:
    return f"{core_h:.2g}" if core_h < 10 else f"{core_h:.0f}"


def cost(runs_per_ensemble: int, ensembles: int, core_s_per_run: float, have: int = 0) -> str:
    """'n runs per ensemble (k more in all, about h core-hours)', `have` the runs already made.
    Where the runs made already reach n and the test still did not resolve the difference (its own
    degrees of freedom, Welch's or n - 1, fall short of the pooled spread's), one more run per
    ensemble is what is asked for."""
    more = runs_per_ensemble * ensembles - have
    head = f"{runs_per_ensemble} runs per ensemble"
    if more <= 0:
        more = ensembles
        head += (", as many as made, yet unresolved by the test's own fewer degrees of freedom: one more run "
                 "per ensemble")
    hours = more * core_s_per_run / 3600
    return f"{head} ({more} more in all" + (f", about {_hours(hours)} core-hours)" if np.isfinite(hours) else ")")


def close_difference(groups, delta: float, core_s_per_run: float, *, ensembles: int = 2) -> str:
    """Runs per ensemble for two-sample t to resolve `delta` at the pooled spread of `groups`
    (iterables of values: the ensembles compared)."""
    groups = [_finite(g) for g in groups]
    sd, dof = pooled_sd(groups)
    if not (np.isfinite(sd) and sd > 0 and np.isfinite(delta) and delta != 0):
        return "no spread measured to plan from (2 runs on each side first)"
    try:
        n = runs_for_difference(sd, abs(delta), two_sample=True)
    except ValueError:
        return f"more than {MAX_RUNS} runs per ensemble: {abs(delta):.2g} is far inside the pooled SD {sd:.2g}"
    return (f"to resolve {abs(delta):.2g} at the pooled SD {sd:.2g} ({dof} dof): "
            + cost(n, ensembles, core_s_per_run, sum(min(len(g), n) for g in groups)))


def close_against_theory(groups, delta: float, theory_sd: float, core_s_per_run: float, *,
                         theory_seeds: int | None = None, core_s_per_seed: float = float("nan")) -> str:
    """Runs per ensemble (each of `groups`, the ensembles tested against one theory value of
    standard uncertainty `theory_sd`) to resolve `delta`; or why none do, with the calibration
    seeds (`theory_seeds` made so far, the SD shrinking as 1/sqrt(seeds), each costing
    `core_s_per_seed`) that would bring the theory's uncertainty down far enough."""
    groups = [_finite(g) for g in groups]
    sd, dof = pooled_sd(groups)
    if not (np.isfinite(sd) and sd > 0 and np.isfinite(delta) and delta != 0):
        return "no spread measured to plan from (2 runs per ensemble first)"
    n = runs_against_theory(sd, theory_sd, abs(delta))
    if n is None:
        need = abs(delta) / 2.8
        seeds = (f": {calibration_seeds(math.ceil(theory_seeds * (theory_sd / need) ** 2), theory_seeds, core_s_per_seed)}"
                 if theory_seeds else "")
        return (f"no number of runs: the theory's own uncertainty ({theory_sd:.2g}) is too large to resolve "
                f"{abs(delta):.2g}; it must shrink below {need:.2g} first{seeds}")
    return (f"to resolve {abs(delta):.2g} at the pooled SD {sd:.2g} ({dof} dof) and the theory's "
            f"{theory_sd:.2g}: " + cost(n, len(groups), core_s_per_run, sum(min(len(g), n) for g in groups)))


def calibration_seeds(seeds: int, have: int, core_s_per_seed: float) -> str:
    """'n calibration seeds (k more, about h core-hours)', `have` the seeds made, each costing
    `core_s_per_seed` (NaN: the cost left out)."""
    hours = (seeds - have) * core_s_per_seed / 3600
    return (f"{seeds} calibration seeds ({seeds - have} more"
            + (f", about {_hours(hours)} core-hours)" if np.isfinite(hours) else ")"))


def close_equivalence(groups, difference: float, margin: float, theory_sd: float, core_s_per_run: float, *,
                      theory_seeds: int | None = None, core_s_per_seed: float = float("nan"),
                      reference: str = "the theory") -> str:
    """Runs per ensemble (each of `groups`, the ensembles whose means lie `difference` from one
    theory value of standard uncertainty `theory_sd`) for the TOST to show that difference within
    +/- `margin`; or why none do: a difference at or beyond the margin, or a theory too uncertain,
    with the calibration seeds (`theory_seeds` made so far, its SD shrinking as 1/sqrt(seeds), each
    costing `core_s_per_seed`) that would bring its uncertainty down far enough. `reference` names
    the value (an ensemble's mean taken at its standard error, say) in the words."""
    groups = [_finite(g) for g in groups]
    sd, dof = pooled_sd(groups)
    if not (np.isfinite(sd) and sd > 0 and np.isfinite(difference)):
        return "no spread measured to plan from (2 runs per ensemble first)"
    if abs(difference) >= margin:
        return (f"no number of runs at this difference: {difference:+.2g} lies at or beyond the margin "
                f"{margin:.2g}")
    n = runs_for_equivalence(sd, theory_sd, difference, margin)
    if n is None:
        need = theory_sd_for_equivalence(difference, margin)
        seeds = (f" (about {math.ceil(theory_seeds * (theory_sd / need) ** 2)} calibration seeds against its "
                 f"{theory_seeds})" if theory_seeds and need > 0 else "")
        text = (f"no number of runs: {reference}'s own uncertainty ({theory_sd:.2g}) must shrink below "
                f"{need:.2g}{seeds} before {difference:+.2g} can be shown within +/- {margin:.2g}")
        if theory_seeds and need > 0:   # a plan that can be run: the seeds for half the SD it must reach, then runs
            more_seeds = math.ceil(theory_seeds * (2 * theory_sd / need) ** 2)
            runs = runs_for_equivalence(sd, need / 2, difference, margin)
            if runs is not None:
                text += (f"; with {calibration_seeds(more_seeds, theory_seeds, core_s_per_seed)}, {reference}'s SD "
                         f"{need / 2:.2g}: "
                         + cost(runs, len(groups), core_s_per_run, sum(min(len(g), runs) for g in groups)))
        return text
    text = (f"to show {difference:+.2g} within +/- {margin:.2g} at the pooled SD {sd:.2g} ({dof} dof) and "
            f"{reference}'s {theory_sd:.2g}: " + cost(n, len(groups), core_s_per_run, sum(min(len(g), n) for g in groups)))
    halved = runs_for_equivalence(sd, theory_sd / 2, difference, margin) if theory_seeds and theory_sd > 0 else None
    if halved is not None and n > 10 * max(map(len, groups)):   # the theory's uncertainty is what costs runs
        text += (f"; with {calibration_seeds(4 * theory_seeds, theory_seeds, core_s_per_seed)}, {reference}'s SD "
                 f"halved: {halved} runs per ensemble")
    return text


def close_exponent(x, y, core_s_per_run: float, *, delta: float = 1.0) -> str:
    """Runs per value of x for a least-squares power law through (x, y) to tell two exponents
    `delta` apart, at the pooled within-x spread of log y."""
    frame = pd.DataFrame({"x": pd.to_numeric(pd.Series(x), errors="coerce"),
                          "y": pd.to_numeric(pd.Series(y), errors="coerce")}).dropna()
    frame = frame[(frame["x"] > 0) & (frame["y"] > 0)]
    levels = np.sort(frame["x"].unique())
    if levels.size < 2:
        return "at least two strokes first"
    sd, dof = pooled_sd(np.log(g["y"]) for _, g in frame.groupby("x"))
    if not (np.isfinite(sd) and sd > 0):
        return "no spread measured to plan from (2 runs per stroke first)"
    try:
        n = runs_for_exponent(sd, levels, delta)
    except ValueError:
        return f"more than {MAX_RUNS} runs per stroke at the spread of log y, {sd:.2g}"
    return (f"exponents {delta:g} apart over {levels.size} strokes at the spread of the log, {sd:.2g} ({dof} dof): "
            + cost(n, levels.size, core_s_per_run, int(sum(min(len(g), n) for _, g in frame.groupby("x")))))
