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
