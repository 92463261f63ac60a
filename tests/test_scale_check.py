"""Two piles compared at the same x0/h0 (`analysis.reports.scale`), on synthetic sweeps whose laws
are known: a self-similar observable is carried onto the deeper pile, one set by the grain size is not."""
from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from analysis.reports.scale import at_relative_stroke


def _pile(strokes_m, h0_m, runs, rng, noise=0.05):
    """Runs whose speed is self-similar (h0 (x0/h0)^2), whose D_xx does not scale with h0 ((x0/h0) alone)
    and whose slope grows with log(x0/h0); each with a log-normal (or normal) scatter of `noise`."""
    rows = []
    for x0 in strokes_m:
        for _ in range(runs):
            r = x0 / h0_m
            rows.append({"amplitude_m": x0, "h0_nominal_m": h0_m,
                         "speed": 0.5 * h0_m * r ** 2 * math.exp(rng.normal(0, noise)),
                         "D_xx": 1e-6 * r * math.exp(rng.normal(0, noise)),
                         "beta_steady_deg": 5.0 + 2.0 * math.log(r) + rng.normal(0, noise)})
    return pd.DataFrame(rows)


@pytest.fixture
def piles():
    rng = np.random.default_rng(3)
    return _pile([0.005, 0.01, 0.015, 0.02], 0.1, 7, rng), _pile([0.02], 0.23, 1, rng, noise=0.0)


def test_a_self_similar_observable_is_carried_onto_the_deeper_pile(piles):
    small, large = piles
    out, where = at_relative_stroke(small, large, 0.02)
    assert where["small_stroke_m"] == pytest.approx(0.02 * 0.1 / 0.23)
    assert where["small_strokes_m"] == [0.005, 0.01]
    speed = next(e for e in out if e["column"] == "speed")
    lo, mid, hi = speed["matching_h0_power"][0]
    assert lo < 1.0 < hi and mid == pytest.approx(1.0, abs=0.1)
    assert speed["small_ci95"][0] < speed["large_values"][0] < speed["small_ci95"][1]
    assert speed["n"] == 14 and abs(speed["large_minus_small_in_sd"][0]) < 2
    beta = next(e for e in out if e["column"] == "beta_steady_deg")
    assert beta["small_ci95"][0] < 5.0 + 2.0 * math.log(0.02 / 0.23) < beta["small_ci95"][1]
    assert beta["matching_h0_power"] == []   # an angle has no power of h0


def test_an_observable_set_by_the_grains_shows_its_own_power_of_h0(piles):
    small, large = piles
    out, _ = at_relative_stroke(small, large, 0.02)
    d = next(e for e in out if e["column"] == "D_xx")
    assert d["h0_power"] == 2
    lo, mid, hi = d["matching_h0_power"][0]
    assert lo < 0.0 < hi and mid == pytest.approx(0.0, abs=0.1)
    assert d["large_minus_small_in_sd"][0] < -10   # far below a D that scaled as h0^2


def test_a_sweep_that_does_not_reach_the_deeper_piles_x0_over_h0_gives_no_comparison(piles):
    small, _ = piles
    rng = np.random.default_rng(4)
    out, where = at_relative_stroke(small, _pile([0.005], 0.23, 1, rng), 0.005)   # 2.2 mm on the small pile
    assert out == [] and "small_strokes_m" not in where
