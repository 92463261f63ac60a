"""Transients under cycles: per-cycle series of the free-surface slope and of the peak push force,
and, for an ensemble of runs, the steady value of such a series and the number of cycles it takes
to reach it.

    beta = slope_per_cycle(read_analysis(h5)["surface"]["series"])     # deg, by cycles done
    p = peak_force_per_cycle(read_analysis(h5)["force"])                # N, by cycles done
    table = ensemble({"seed=1": beta1, "seed=2": beta2, ...})           # cycles x runs
    s = steady_state(table, band_sd=1.0, smooth=3)
    s.value, s.value_err, s.n_steady, s.n_steady_range

Every series is indexed by `cycle`, the number of cycles done: the slope at cycle n is that of the
pulled-back frame after n cycles (0 is the settled pile before the wall moves), the peak force at
cycle n is the largest push of the n-th cycle (1, 2, ...). A table holds one column per run.

Definitions used by `steady_state` (n cycles in the table, R runs):

- steady window: the last ceil(steady_fraction * n) cycles;
- steady value: the mean over runs of each run's mean over the steady window; its uncertainty
  is the standard error over runs (SD of the per-run window means / sqrt(R));
- steady-state run-to-run SD, `sd_run`: the SD across runs of the values at one cycle, pooled
  over the steady window (the square root of the mean of the per-cycle variances, ddof 1);
- band: +/- `tolerance` if given, else +/- `band_sd` * sd_run around the steady value;
- cycles to steady state, `n_steady`: the first cycle from which on the ensemble mean (a centred
  running mean over `smooth` cycles of it, partial windows at the ends) stays within the band up
  to the last cycle; the first cycle of the table when it is within from the start (the running
  mean blurs the count by up to (smooth - 1) / 2 cycles, e.g. cycle 0 is averaged with cycle 1);
- reached: n_steady is at or before the start of the steady window and the ensemble mean shows
  no drift over the window: a least-squares trend times the window's length (`drift`) that is
  both larger than the band and larger than twice its standard error means "still moving".
  When not reached, n_steady is NaN and the steady value is only the mean of the last cycles;
- uncertainty of n_steady: runs are resampled with replacement (`n_boot` times, the band kept),
  n_steady recomputed; `n_steady_range` is the 16th and 84th percentiles (inf where more than
  16 % of the resamples never settle).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Iterable, Mapping

import numpy as np
import pandas as pd
from scipy.optimize import curve_fit

CYCLE = "cycle"
STEADY_FRACTION = 0.5
MIN_STEADY_CYCLES = 3


# ---------------------------------------------------------------------------------------------
# per-cycle series of one run

def steady_window(n_cycles: int, fraction: float = STEADY_FRACTION,
                  min_cycles: int = MIN_STEADY_CYCLES) -> int:
    """First cycle of one run's steady window: the last `fraction` of the cycles, at least
    `min_cycles` of them (all of them if the run has fewer)."""
    length = max(min_cycles, int(math.ceil(fraction * n_cycles)))
    return max(0, n_cycles - length)


def slope_per_cycle(surface: pd.DataFrame, phase_rad: float = 0.0,
                    column: str = "beta_deg") -> pd.Series:
    """Free-surface slope beta (deg) after each cycle, from the frames at one phase.

    Parameters
    ----------
    surface : table of `analysis.physics.surface.surface_slope` (columns cycle, phase_rad, beta_deg), one
        row per frame, cycle = frame // frames per cycle; e.g. /analysis/surface/series
    phase_rad : phase of the frames used, rad (0: pulled back, the default; pi: pushed)
    column : beta_deg, or another per-frame column of the table (e.g. h_wall_m, the height at
        the wall)

    Returns
    -------
    Series of that column (beta_deg by default) indexed by `cycle`, the cycles done when the frame was taken (0: the pile
    before the wall moves, with phase 0)
    """
    rows = surface[np.isclose(surface["phase_rad"], phase_rad)]
    beta = rows.set_index(CYCLE)[column].astype(float)
    beta.index = beta.index.astype(int)
    return beta.rename(column)


def peak_force_per_cycle(force: pd.DataFrame, column: str = "P_max_N",
                         complete_only: bool = True) -> pd.Series:
    """Peak push force of each cycle.

    Parameters
    ----------
    force : table of `analysis.physics.wallforce.force_per_cycle`, indexed by cycle or with a `cycle`
        column (0 for the first cycle of the motion); e.g. /analysis/force
    column : P_max_N (N, the default) or P_max_rel (in rho g h0^2 / 2 times the thickness)
    complete_only : leave out cycles whose samples do not span the whole cycle

    Returns
    -------
    Series indexed by `cycle`, the cycles done at its end (1 for the first cycle)
    """
    table = force.set_index(CYCLE) if CYCLE in force.columns else force
    if complete_only and "complete" in table:
        table = table[table["complete"].astype(bool)]
    peak = table[column].astype(float).copy()
    peak.index = peak.index.astype(int) + 1
    peak.index.name = CYCLE
    return peak.rename(column)


def ensemble(series: Mapping[str, pd.Series] | Iterable[pd.Series]) -> pd.DataFrame:
    """Per-cycle series of several runs side by side: index `cycle`, one column per run.

    A mapping names the columns; an iterable numbers them 0, 1, ... Cycles missing from a run
    are NaN; only cycles present in every run are kept (an ensemble mean over a changing set of
    runs would jump).
    """
    if not isinstance(series, Mapping):
        series = dict(enumerate(series))
    if not series:
        raise ValueError("ensemble of no runs")
    table = pd.concat({name: s for name, s in series.items()}, axis=1).sort_index()
    table.index.name = CYCLE
    return table.dropna(how="any")


def ensemble_stats(table: pd.DataFrame) -> pd.DataFrame:
    """Per cycle: mean, sd (across runs, ddof 1), sem (sd / sqrt(runs)) and runs."""
    n = table.notna().sum(axis=1)
    sd = table.std(axis=1, ddof=1)
    return pd.DataFrame({"mean": table.mean(axis=1), "sd": sd, "sem": sd / np.sqrt(n), "runs": n})


# ---------------------------------------------------------------------------------------------
# the steady state of an ensemble

@dataclass(frozen=True)
class SteadyState:
    """What `steady_state` finds; cycles as in the table's index, values in its unit.

    value, value_err: steady value and its standard error over runs; sd_run: steady-state
    run-to-run SD (one cycle); band: half-width of the band; window: (first, last) cycle of the
    steady window; n_steady: cycles to steady state (NaN if not reached); n_steady_range: its
    16th-84th percentile range over run resamples; p_not_reached: fraction of resamples that
    never settle; drift, drift_err: trend of the mean over the window times its length, and its
    standard error; reached; runs: R; cycles: n.
    """

    value: float
    value_err: float
    sd_run: float
    band: float
    window: tuple[int, int]
    n_steady: float
    n_steady_range: tuple[float, float]
    p_not_reached: float
    drift: float
    drift_err: float
    reached: bool
    runs: int
    cycles: int


def steady_state(table: pd.DataFrame, *, steady_fraction: float = 1 / 3, band_sd: float = 1.0,
                 tolerance: float | None = None, smooth: int = 3, n_boot: int = 1000,
                 seed: int = 0) -> SteadyState:
    """Steady value of an ensemble of per-cycle series and the cycles it takes to reach it.

    Parameters
    ----------
    table : index cycle (increasing integers), one column per run, no NaN (`ensemble`)
    steady_fraction : part of the cycles, at the end, that defines the steady state (0, 1)
    band_sd : half-width of the band in steady-state run-to-run SDs (used without `tolerance`)
    tolerance : half-width of the band in the table's unit, instead of band_sd * sd_run
    smooth : length in cycles of the centred running mean applied to the ensemble mean before
        the band test (1: none); it keeps a single noisy cycle from resetting the count
    n_boot : run resamples for the range of n_steady (0: none)
    seed : of the resampling

    The definitions are in the module docstring. Raises ValueError for a table with fewer
    than 2 runs, a NaN, or a steady window of fewer than 3 cycles.
    """
    values = np.asarray(table, dtype=float)
    cycles = np.asarray(table.index, dtype=float)
    if values.ndim != 2 or values.shape[1] < 2:
        raise ValueError("steady_state needs a table of at least 2 runs (columns)")
    if not np.isfinite(values).all():
        raise ValueError("the table holds NaN or inf: keep the cycles present in every run "
                         "(`ensemble` does)")
    if not 0 < steady_fraction < 1:
        raise ValueError(f"steady_fraction = {steady_fraction!r}: must lie within (0, 1)")
    if int(smooth) != smooth or smooth < 1:
        raise ValueError(f"smooth = {smooth!r}: must be an integer >= 1")
    n, runs = values.shape
    width = math.ceil(steady_fraction * n)
    if width < 3:
        raise ValueError(f"a steady window of {width} cycles (of {n}): at least 3 are needed; "
                         "give more cycles or a larger steady_fraction")
    start = n - width

    per_run = values[start:].mean(axis=0)
    value = float(per_run.mean())
    value_err = float(per_run.std(ddof=1) / math.sqrt(runs))
    sd_run = float(math.sqrt(values[start:].var(axis=1, ddof=1).mean()))
    band = float(tolerance) if tolerance is not None else band_sd * sd_run
    if not band >= 0:
        raise ValueError(f"band = {band!r}: tolerance and band_sd must be >= 0")

    mean = values.mean(axis=1)
    drift, drift_err = _drift(cycles[start:], mean[start:])
    drifting = abs(drift) > band and abs(drift) > 2 * drift_err
    first = _first_inside(_smoothed(mean, smooth), value, band)
    reached = first is not None and first <= start and not drifting
    n_steady = float(cycles[first]) if reached else math.nan

    boot = _bootstrap(values, cycles, start, band, smooth, n_boot, seed)
    if len(boot):
        ranked = np.where(np.isnan(boot), np.inf, boot)  # never settling ranks last
        lo = np.percentile(ranked, 16, method="lower")
        hi = np.percentile(ranked, 84, method="higher")
        p_not = float(np.isnan(boot).mean())
    else:
        lo = hi = n_steady
        p_not = math.nan
    return SteadyState(value=value, value_err=value_err, sd_run=sd_run, band=band,
                       window=(int(cycles[start]), int(cycles[-1])), n_steady=n_steady,
                       n_steady_range=(float(lo), float(hi)), p_not_reached=p_not,
                       drift=drift, drift_err=drift_err, reached=bool(reached), runs=runs,
                       cycles=n)


def cycles_to_band(mean, value: float, band: float) -> float:
    """First cycle from which on `mean` (a Series indexed by cycle) stays within value +/- band
    to its end; NaN if its last cycle is outside."""
    mean = pd.Series(mean)
    first = _first_inside(mean.to_numpy(float), value, band)
    return math.nan if first is None else float(mean.index[first])


def fit_exponential(mean: pd.Series, sem: pd.Series | None = None) -> dict:
    """Fit y = steady + amplitude exp(-(cycle - cycle_0) / tau) to an ensemble mean.

    `sem` (per cycle) weights the fit. Returns steady, amplitude, tau (cycles) and their standard
    errors (`_err`), cycle_0; amplitude and tau NaN where the fit fails or the amplitude is
    within 3 standard errors of 0 (then the series shows no transient to time).
    """
    y = np.asarray(mean, dtype=float)
    x = np.asarray(mean.index, dtype=float)
    x0 = x[0]
    nan = {k: math.nan for k in ("steady", "steady_err", "amplitude", "amplitude_err", "tau",
                                 "tau_err")}
    nan["cycle_0"] = x0
    if len(y) < 5:
        return nan
    tail = y[-max(3, len(y) // 3):].mean()
    guess = (tail, y[0] - tail, max(1.0, (x[-1] - x0) / 5))
    sigma = None if sem is None else np.maximum(np.asarray(sem, float), 1e-12)

    def model(c, steady, amplitude, tau):
        return steady + amplitude * np.exp(-(c - x0) / tau)

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p, cov = curve_fit(model, x, y, p0=guess, sigma=sigma, absolute_sigma=False,
                               bounds=([-np.inf, -np.inf, 1e-3], [np.inf, np.inf, 1e4]),
                               maxfev=20000)
    except (RuntimeError, ValueError):
        return nan
    err = np.sqrt(np.diag(cov)) if np.all(np.isfinite(cov)) else np.full(3, np.inf)
    if not abs(p[1]) > 3 * err[1]:
        return nan | {"steady": float(p[0]), "steady_err": float(err[0])}
    return {"steady": float(p[0]), "steady_err": float(err[0]), "amplitude": float(p[1]),
            "amplitude_err": float(err[1]), "tau": float(p[2]), "tau_err": float(err[2]),
            "cycle_0": x0}


# ---------------------------------------------------------------------------------------------
# helpers

def _smoothed(y: np.ndarray, size: int) -> np.ndarray:
    if size == 1:
        return y
    return pd.Series(y).rolling(size, center=True, min_periods=1).mean().to_numpy()


def _first_inside(y: np.ndarray, value: float, band: float) -> int | None:
    """Index from which on |y - value| <= band to the end; None if the last element is outside."""
    outside = np.flatnonzero(np.abs(y - value) > band * (1 + 1e-12) + 1e-300)
    if len(outside) == 0:
        return 0
    last = outside[-1]
    return None if last == len(y) - 1 else int(last + 1)


def _drift(x: np.ndarray, mean: np.ndarray) -> tuple[float, float]:
    """Least-squares trend of the mean over the window times the window's length, and its
    standard error from the scatter of the mean about the line."""
    if len(x) < 3:
        return 0.0, math.inf
    xc = x - x.mean()
    sxx = (xc**2).sum()
    slope = float((xc * (mean - mean.mean())).sum() / sxx)
    resid = mean - mean.mean() - slope * xc
    se = math.sqrt((resid**2).sum() / (len(x) - 2) / sxx)
    length = x[-1] - x[0] + 1
    return slope * length, se * length


def _bootstrap(values, cycles, start, band, smooth, n_boot, seed) -> np.ndarray:
    if not n_boot:
        return np.array([])
    rng = np.random.default_rng(seed)
    n, runs = values.shape
    out = np.empty(n_boot)
    for b in range(n_boot):
        pick = values[:, rng.integers(0, runs, runs)]
        mean = pick.mean(axis=1)
        value = pick[start:].mean()
        first = _first_inside(_smoothed(mean, smooth), value, band)
        drift, drift_err = _drift(cycles[start:], mean[start:])
        drifting = abs(drift) > band and abs(drift) > 2 * drift_err
        out[b] = cycles[first] if first is not None and first <= start and not drifting else np.nan
    return out


def run_steady(series: pd.Series, window: int, *, band_sd: float = 1.0, tolerance: float = 0.0,
               smooth: int = 3) -> dict:
    """Whether one run's per-cycle series is steady over its last `window` cycles.

    The criterion of `steady_state` for a single run, with the run's own scatter standing in for
    the run-to-run SD: `sd` is the SD of the series about its least-squares line over the window
    (ddof 2), the band +/- max(`band_sd` * sd, `tolerance`) around the window's mean `value` (a
    tolerance in the series' unit keeps a nearly noiseless series from counting a negligible
    creep as motion). Steady when the
    series (a centred running mean over `smooth` cycles) stays within the band from the start of
    the window or earlier (`n_steady`, the first cycle from which it does) and the trend over the
    window times its length (`drift`) is not both larger than the band and larger than twice
    its standard error. Returns those values, `window` (first, last cycle) and `steady`; raises
    ValueError for a window of fewer than 3 cycles or a series shorter than it.
    """
    y = np.asarray(series, dtype=float)
    cycles = np.asarray(series.index, dtype=float)
    if window < 3 or len(y) < window or not np.isfinite(y).all():
        raise ValueError(f"run_steady needs a window of at least 3 cycles within a finite series "
                         f"(window {window}, {len(y)} cycles)")
    start = len(y) - window
    tail, x = y[start:], cycles[start:]
    value = float(tail.mean())
    drift, drift_err = _drift(x, tail)
    fit = np.polyfit(x, tail, 1)
    sd = float(np.sqrt(((tail - np.polyval(fit, x)) ** 2).sum() / max(window - 2, 1)))
    band = max(band_sd * sd, tolerance)
    drifting = abs(drift) > band and abs(drift) > 2 * drift_err
    first = _first_inside(_smoothed(y, smooth), value, band)
    steady = first is not None and first <= start and not drifting
    return {"steady": bool(steady), "value": value, "sd": sd, "band": band, "drift": drift,
            "drift_err": drift_err, "n_steady": float(cycles[first]) if first is not None else math.nan,
            "window": (int(cycles[start]), int(cycles[-1]))}
