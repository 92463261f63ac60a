"""Ensemble statistics with the small-sample corrections a handful of seeds needs.

Intervals use Student's t with n - 1 degrees of freedom (n is always returned); a comparison with
theory combines the ensemble's standard error with the theory's own propagated uncertainty; a fit
on noisy regressors uses orthogonal distance regression (odrpack, ODRPACK95), which weighs the errors of
both variables instead of flattening the slope as least squares on x does.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import odrpack
from scipy import stats

CONFIDENCE = 0.95


@dataclass(frozen=True)
class Interval:
    """mean +/- half_width is the two-sided interval at `confidence`; None when n = 1."""
    mean: float
    half_width: float | None
    n: int
    sd: float | None
    confidence: float = CONFIDENCE

    @property
    def se(self) -> float | None:
        return None if self.sd is None else self.sd / np.sqrt(self.n)

    def __str__(self) -> str:
        if self.half_width is None:
            return f"{self.mean:.4g} (n = 1, no interval)"
        return f"{self.mean:.4g} +/- {self.half_width:.2g} ({self.confidence:.0%}, n = {self.n})"


def _finite_1d(name: str, values) -> np.ndarray:
    x = np.asarray(values, dtype=float).ravel()
    if x.size == 0:
        raise ValueError(f"{name} is empty: an interval needs at least one value")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} = {values!r}: every value must be finite")
    return x


def _check_confidence(confidence: float) -> None:
    if not 0 < confidence < 1:
        raise ValueError(f"confidence = {confidence!r}: must lie within (0, 1)")


def t_interval(values, confidence: float = CONFIDENCE) -> Interval:
    """Mean, half-width t_{n-1} sd / sqrt(n), n and the sample SD (ddof 1) of an ensemble."""
    _check_confidence(confidence)
    x = _finite_1d("values", values)
    n = x.size
    if n == 1:
        return Interval(float(x[0]), None, 1, None, confidence)
    sd = float(np.std(x, ddof=1))
    t = stats.t.ppf(0.5 + confidence / 2, n - 1)
    return Interval(float(x.mean()), float(t * sd / np.sqrt(n)), n, sd, confidence)


@dataclass(frozen=True)
class Comparison:
    """A measured ensemble against a theory value that carries its own uncertainty."""
    difference: float  # measured mean - theory
    combined_sd: float  # sqrt(SE_measured^2 + sd_theory^2)
    n_sd: float  # |difference| / combined_sd
    p_value: float  # two-sided, Student's t with n - 1 degrees of freedom
    n: int

    def __str__(self) -> str:
        return (f"{self.difference:+.3g} = {self.n_sd:.2f} combined SD (p = {self.p_value:.2g}, "
                f"n = {self.n})")


def compare_to_theory(values, theory: float, theory_sd: float = 0.0) -> Comparison:
    """How far an ensemble's mean lies from a theory value with standard uncertainty theory_sd.

    The measured standard error and theory_sd add in quadrature; the p-value uses t_{n-1}, so
    three seeds three combined SDs apart give p ~ 0.1, not the normal 0.003.
    """
    x = _finite_1d("values", values)
    if x.size < 2:
        raise ValueError(f"values has n = {x.size}: a comparison needs at least 2 runs for a spread")
    if not (np.isfinite(theory) and np.isfinite(theory_sd) and theory_sd >= 0):
        raise ValueError(f"theory = {theory!r}, theory_sd = {theory_sd!r}: must be finite, theory_sd >= 0")
    n = x.size
    se = np.std(x, ddof=1) / np.sqrt(n)
    combined = float(np.hypot(se, theory_sd))
    diff = float(x.mean() - theory)
    if combined == 0:
        raise ValueError("the ensemble has no spread and the theory no uncertainty: no comparison")
    n_sd = abs(diff) / combined
    return Comparison(diff, combined, n_sd, float(2 * stats.t.sf(n_sd, n - 1)), n)


@dataclass(frozen=True)
class Equivalence:
    """Whether an ensemble's mean lies within +/- margin of a theory value (two one-sided tests)."""
    difference: float  # measured mean - theory
    combined_sd: float  # sqrt(SE_measured^2 + sd_theory^2)
    margin: float
    low: float  # the difference's two-sided (1 - 2 alpha) interval, the one the TOST reads
    high: float
    p_value: float  # the larger of the two one-sided p's: below alpha, within the margin
    n: int
    alpha: float = 0.05

    @property
    def within(self) -> bool:
        return self.p_value < self.alpha

    def __str__(self) -> str:
        return (f"{self.difference:+.3g} ({self.low:+.3g} to {self.high:+.3g}, {1 - 2 * self.alpha:.0%}) "
                f"{'within' if self.within else 'not shown within'} +/- {self.margin:.3g} "
                f"(TOST p = {self.p_value:.2g}, n = {self.n})")


def equivalence_to_theory(values, theory: float, theory_sd: float, margin: float,
                          alpha: float = 0.05) -> Equivalence:
    """Two one-sided tests (Schuirmann's TOST) of an ensemble's mean against theory +/- margin,
    on the combined SD of `compare_to_theory` with t_{n-1}: within the margin at level `alpha`
    when both "mean - theory <= -margin" and ">= margin" are rejected, i.e. when the difference's
    (1 - 2 alpha) interval lies inside (-margin, margin). A mean that `compare_to_theory` does not
    tell from the theory is not thereby shown near it: that takes this test."""
    c = compare_to_theory(values, theory, theory_sd)
    if not (np.isfinite(margin) and margin > 0):
        raise ValueError(f"margin = {margin!r}: must be finite and > 0")
    if not 0 < alpha < 0.5:
        raise ValueError(f"alpha = {alpha!r}: must lie within (0, 0.5)")
    dof = c.n - 1
    p_low = stats.t.sf((c.difference + margin) / c.combined_sd, dof)    # against mean - theory <= -margin
    p_high = stats.t.cdf((c.difference - margin) / c.combined_sd, dof)  # against mean - theory >= margin
    half = stats.t.ppf(1 - alpha, dof) * c.combined_sd
    return Equivalence(c.difference, c.combined_sd, float(margin), c.difference - half, c.difference + half,
                       float(max(p_low, p_high)), c.n, alpha)


def equivalence_of_means(values, other, margin: float, alpha: float = 0.05) -> Equivalence:
    """The TOST of `equivalence_to_theory` for two ensembles (mean of `values` less mean of
    `other`), each one-sided test Welch's t (scipy's `ttest_ind`, unequal variances)."""
    a, b = _finite_1d("values", values), _finite_1d("other", other)
    if min(a.size, b.size) < 2:
        raise ValueError(f"values and other have n = {a.size} and {b.size}: each needs at least 2 runs")
    if not (np.isfinite(margin) and margin > 0):
        raise ValueError(f"margin = {margin!r}: must be finite and > 0")
    low = stats.ttest_ind(a + margin, b, equal_var=False, alternative="greater")
    high = stats.ttest_ind(a - margin, b, equal_var=False, alternative="less")
    ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(1 - 2 * alpha)
    diff = float(a.mean() - b.mean())
    se = float(np.hypot(np.std(a, ddof=1) / np.sqrt(a.size), np.std(b, ddof=1) / np.sqrt(b.size)))
    return Equivalence(diff, se, float(margin), float(ci.low), float(ci.high),
                       float(max(low.pvalue, high.pvalue)), a.size, alpha)


def line_at(x, y, x_at: float, confidence: float = CONFIDENCE) -> Interval:
    """The least-squares line through (x, y) read at `x_at`: the line's value there with the
    t interval of that mean (n - 2 degrees of freedom, s sqrt(1/n + (x_at - mean x)^2 / Sxx)), n,
    and as `sd` the residuals' SD (the scatter of one point about the line)."""
    _check_confidence(confidence)
    x, y = _finite_1d("x", x), _finite_1d("y", y)
    if x.size != y.size:
        raise ValueError(f"x and y have {x.size} and {y.size} values: they must pair up")
    if x.size < 3 or np.unique(x).size < 2:
        raise ValueError(f"x = {x.tolist()!r}: a line with an interval needs at least 3 points at 2 or more x")
    if not np.isfinite(x_at):
        raise ValueError(f"x_at = {x_at!r}: must be finite")
    fit = stats.linregress(x, y)
    n = x.size
    s = float(np.sqrt(np.sum((y - fit.intercept - fit.slope * x) ** 2) / (n - 2)))
    se = s * np.sqrt(1 / n + (x_at - x.mean()) ** 2 / np.sum((x - x.mean()) ** 2))
    t = stats.t.ppf(0.5 + confidence / 2, n - 2)
    return Interval(float(fit.intercept + fit.slope * x_at), float(t * se), n, s, confidence)


@dataclass(frozen=True)
class Fit:
    """y = a + k x (linear) or y = a x^k (power): the slope or exponent k with its t interval."""
    slope: float  # k
    slope_se: float
    half_width: float  # of k, at `confidence`, t with n - 2 degrees of freedom
    intercept: float  # a: the prefactor for a power law
    intercept_se: float
    n: int
    kind: str
    confidence: float = CONFIDENCE

    def __str__(self) -> str:
        return f"{self.slope:.4g} +/- {self.half_width:.2g} ({self.confidence:.0%}, n = {self.n})"


def _sigma(name: str, s, n: int) -> np.ndarray | None:
    if s is None:
        return None
    s = np.broadcast_to(np.asarray(s, dtype=float), (n,))
    if not np.all(np.isfinite(s) & (s > 0)):
        raise ValueError(f"{name} = {s!r}: standard errors must be finite and > 0")
    return s


def errors_in_variables_fit(x, y, sx=None, sy=None, kind: str = "linear",
                            confidence: float = CONFIDENCE) -> Fit:
    """Orthogonal distance regression of y on x with standard errors sx and sy.

    sx = None treats x as exact (weighted least squares on sy, or plain least squares when sy
    is None too); sx without sy is refused.

    kind = "power": y = a x^k fitted as ln y = ln a + k ln x, with the errors carried to the logs
    (s / value). The interval on k uses t with n - 2 degrees of freedom and ODR's standard error.
    """
    _check_confidence(confidence)
    if kind not in ("linear", "power"):
        raise ValueError(f"kind = {kind!r}: must be 'linear' or 'power'")
    x, y = _finite_1d("x", x), _finite_1d("y", y)
    if x.size != y.size:
        raise ValueError(f"x has {x.size} values and y {y.size}: they must pair up")
    n = x.size
    if n < 3:
        raise ValueError(f"n = {n} points: a fit with an interval needs at least 3")
    sx, sy = _sigma("sx", sx, n), _sigma("sy", sy, n)
    if sx is not None and sy is None:
        raise ValueError("sx is given without sy: give the errors of y too (or neither)")
    if kind == "power":
        if np.any(x <= 0) or np.any(y <= 0):
            raise ValueError("a power-law fit needs x > 0 and y > 0 (it is linear in the logs)")
        sx = None if sx is None else sx / x
        sy = None if sy is None else sy / y
        x, y = np.log(x), np.log(y)
    out = odrpack.odr_fit(_line, x, y, np.polyfit(x, y, 1),
                          weight_x=None if sx is None else 1.0 / sx ** 2,
                          weight_y=None if sy is None else 1.0 / sy ** 2,
                          task="explicit-ODR" if sx is not None else "OLS",  # OLS: exact regressor
                          jac_beta=_line_jac_beta, jac_x=_line_jac_x)
    k, a = out.beta
    se_k, se_a = out.sd_beta  # scaled by the residual variance, matching the t interval
    t = stats.t.ppf(0.5 + confidence / 2, n - 2)
    if kind == "power":
        a, se_a = np.exp(a), np.exp(a) * se_a
    return Fit(float(k), float(se_k), float(t * se_k), float(a), float(se_a), n, kind, confidence)


def _line(x, beta):
    return beta[0] * x + beta[1]


def _line_jac_beta(x, beta):
    return np.vstack([x, np.ones_like(x)])


def _line_jac_x(x, beta):
    return np.full_like(x, beta[0])
