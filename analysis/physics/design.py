"""Design of a simulation campaign from measured spreads: how many runs separate two answers.

Every function takes the run-to-run spread a study has measured and returns the runs needed for a
two-sided test at level `alpha` to tell the alternatives apart with probability `power`:

- `runs_for_difference`: an ensemble mean against a theory value (one-sample t) or two ensembles
  against each other (two-sample t, equal sizes): the noncentral t of statsmodels' power classes;
- `exponent_power` and `runs_for_exponent`: the exponent of a power law y ~ x^b fitted by least
  squares to log y against log x with the same number of runs at each x, where the per-run scatter
  of log y is `sd_log`; the t statistic of the slope follows a noncentral t (scipy).
"""
from __future__ import annotations

import math

import numpy as np
from scipy import optimize, stats

from analysis.errors import InvalidParameter

MAX_RUNS = 10_000


def _positive(name, value):
    if not (np.isfinite(value) and value > 0):
        raise InvalidParameter(name, value, "must be a finite number > 0")


def runs_for_difference(sd: float, delta: float, *, two_sample: bool = False, alpha: float = 0.05,
                        power: float = 0.8) -> int:
    """Runs per ensemble for a two-sided t-test at `alpha` to detect a difference of means `delta`
    (same unit as `sd`, the run-to-run SD) with probability `power`; at least 2."""
    _positive("sd", sd)
    _positive("delta", delta)
    effect = abs(delta) / sd

    def reaches(k):
        # the noncentral t of statsmodels' TTestPower / TTestIndPower (equal sizes), from scipy
        # directly: statsmodels returns NaN where the noncentrality is large
        dof, nc = (2 * k - 2, effect * math.sqrt(k / 2)) if two_sample else (k - 1, effect * math.sqrt(k))
        return _two_sided_power(nc, dof, alpha) >= power

    n = _fewest(reaches)
    if n is None:
        raise InvalidParameter("delta", delta, f"cannot be resolved with at most {MAX_RUNS} runs per ensemble at "
                               f"sd = {sd:g}")
    return n


def _two_sided_power(nc: float, dof: int, alpha: float) -> float:
    """Power of a two-sided t-test at `alpha` whose statistic is noncentral t (`nc`, `dof`).
    scipy's noncentral t gives NaN for the far tail once it is tiny (nc of about 10 and more):
    that tail is then 0, and a NaN near tail falls back to the normal approximation."""
    nc = abs(nc)
    crit = stats.t.ppf(1 - alpha / 2, dof)
    near, far = stats.nct.sf(crit, dof, nc), stats.nct.cdf(-crit, dof, nc)
    if not np.isfinite(near):
        near = stats.norm.sf(crit - nc)
    return float(near + (far if np.isfinite(far) else 0.0))


def _fewest(reaches, start: int = 2) -> int | None:
    """The fewest n in [start, MAX_RUNS] for which `reaches(n)` holds (it must be monotone in n):
    doubling, then bisection; None if none does. (statsmodels' root finder gives NaN for roots
    below 2 and far above its bracket.)"""
    hi = start
    while not reaches(hi):
        if hi >= MAX_RUNS:
            return None
        hi = min(2 * hi, MAX_RUNS)
    lo = max(start, hi // 2)
    if reaches(lo):
        return lo
    while hi - lo > 1:
        mid = (lo + hi) // 2
        lo, hi = (lo, mid) if reaches(mid) else (mid, hi)
    return hi


def exponent_power(sd_log: float, x, runs_per_x: int, delta: float, alpha: float = 0.05) -> float:
    """Power of the two-sided t-test that tells an exponent b0 from b0 + delta, for a least-squares
    fit of log y on log x over `runs_per_x` runs at each value of `x` (> 0), per-run scatter
    `sd_log` of log y (natural log)."""
    _positive("sd_log", sd_log)
    _positive("delta", delta)
    logx = np.log(np.asarray(x, dtype=float))
    if logx.size < 2 or not np.isfinite(logx).all() or np.ptp(logx) == 0:
        raise InvalidParameter("x", list(np.asarray(x)), "needs at least two distinct values > 0")
    if runs_per_x < 1:
        raise InvalidParameter("runs_per_x", runs_per_x, "must be at least 1")
    xs = np.repeat(logx, runs_per_x)
    dof = xs.size - 2
    if dof < 1:
        return 0.0
    se = sd_log / math.sqrt(float(np.sum((xs - xs.mean()) ** 2)))
    return _two_sided_power(abs(delta) / se, dof, alpha)


def runs_for_exponent(sd_log: float, x, delta: float, *, alpha: float = 0.05, power: float = 0.8) -> int:
    """The fewest runs per value of `x` for which `exponent_power` reaches `power`."""
    n = _fewest(lambda n: exponent_power(sd_log, x, n, delta, alpha) >= power, start=1)
    if n is not None:
        return n
    raise InvalidParameter("delta", delta, f"cannot be resolved with at most {MAX_RUNS} runs per stroke at "
                           f"sd_log = {sd_log:g}")


def pooled_sd(groups) -> tuple[float, int]:
    """The pooled within-group standard deviation of several ensembles (iterables of numbers;
    NaN dropped, groups of fewer than 2 ignored) and its degrees of freedom."""
    ss, dof = 0.0, 0
    for g in groups:
        v = np.asarray(list(g), dtype=float)
        v = v[np.isfinite(v)]
        if v.size >= 2:
            ss += float(np.sum((v - v.mean()) ** 2))
            dof += v.size - 1
    if dof == 0:
        return float("nan"), 0
    return math.sqrt(ss / dof), dof


def runs_against_theory(sd: float, theory_sd: float, delta: float, *, alpha: float = 0.05,
                        power: float = 0.8) -> int | None:
    """Runs for the test of `analysis.physics.statistics.compare_to_theory` (an ensemble mean
    against a theory value of standard uncertainty `theory_sd`, t with n - 1 dof) to detect a
    difference `delta` with probability `power`: the fewest n >= 2 whose noncentral t, of
    noncentrality delta / sqrt(sd^2 / n + theory_sd^2), reaches it. None when no n does: the
    theory's own uncertainty alone keeps the power below `power` (it must shrink first)."""
    _positive("sd", sd)
    _positive("delta", delta)
    if not (np.isfinite(theory_sd) and theory_sd >= 0):
        raise InvalidParameter("theory_sd", theory_sd, "must be a finite number >= 0")
    z = stats.norm.ppf(1 - alpha / 2)
    limit = abs(delta) / theory_sd if theory_sd > 0 else math.inf
    if stats.norm.sf(z - limit) + stats.norm.cdf(-z - limit) < power:
        return None

    def reaches(n):
        return _two_sided_power(abs(delta) / math.sqrt(sd ** 2 / n + theory_sd ** 2), n - 1, alpha) >= power

    return _fewest(reaches)


def runs_for_equivalence(sd: float, theory_sd: float, difference: float, margin: float, *,
                         alpha: float = 0.05, power: float = 0.8) -> int | None:
    """Runs for `analysis.physics.statistics.equivalence_to_theory` to show a mean within
    +/- `margin` of a theory value of standard uncertainty `theory_sd` with probability `power`,
    where the truth lies `difference` from it (|difference| < margin): the fewest n >= 2 for which
    both one-sided t-tests reject, each a noncentral t of noncentrality (margin -/+ difference) /
    sqrt(sd^2 / n + theory_sd^2) (the union bound: the power is at least the sum of the two less 1).
    None when no n does: the difference lies at or beyond the margin, or the theory's own
    uncertainty keeps the power below `power` (it must shrink first)."""
    _positive("sd", sd)
    _positive("margin", margin)
    if not (np.isfinite(theory_sd) and theory_sd >= 0):
        raise InvalidParameter("theory_sd", theory_sd, "must be a finite number >= 0")
    if not np.isfinite(difference):
        raise InvalidParameter("difference", difference, "must be a finite number")
    if abs(difference) >= margin:
        return None

    def one_sided(nc, dof):
        crit = stats.t.ppf(1 - alpha, dof)
        p = stats.nct.sf(crit, dof, nc)
        return float(p) if np.isfinite(p) else float(stats.norm.sf(crit - nc))   # scipy's far-tail NaN

    def tost_power(scale, dof):
        return one_sided((margin + difference) / scale, dof) + one_sided((margin - difference) / scale, dof) - 1.0

    if theory_sd > 0 and _tost_power_known_mean(theory_sd, difference, margin, alpha) < power:
        return None

    def reaches(n):
        return tost_power(math.sqrt(sd ** 2 / n + theory_sd ** 2), n - 1) >= power

    return _fewest(reaches)


def _tost_power_known_mean(theory_sd: float, difference: float, margin: float, alpha: float) -> float:
    """The TOST's power (union bound) with infinitely many runs: only the theory's SD is left."""
    z = stats.norm.ppf(1 - alpha)
    return float(stats.norm.sf(z - (margin + difference) / theory_sd)
                 + stats.norm.sf(z - (margin - difference) / theory_sd) - 1.0)


def theory_sd_for_equivalence(difference: float, margin: float, *, alpha: float = 0.05,
                              power: float = 0.8) -> float:
    """The largest standard uncertainty of the theory value with which some number of runs still
    shows a mean `difference` from it within +/- `margin` at `power` (`runs_for_equivalence`):
    what a theory too uncertain for the test must shrink to first; 0 where |difference| >= margin."""
    _positive("margin", margin)
    if not np.isfinite(difference):
        raise InvalidParameter("difference", difference, "must be a finite number")
    if abs(difference) >= margin:
        return 0.0
    return float(optimize.brentq(lambda s: _tost_power_known_mean(s, difference, margin, alpha) - power,
                                 1e-9 * margin, margin))

