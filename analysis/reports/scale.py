"""Two piles of the same grains at different depths, compared at the same x0/h0: the smaller
pile's stroke sweep read at the larger pile's x0/h0 (`at_relative_stroke`), its lengths scaled
by the depths' ratio as they would be in a pile self-similar in h0 (the grain size not mattering).
What differs then measures the grain size's effect; `matching_h0_power` is the power of h0 that
would carry one pile's value onto the other's.
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from analysis.physics.statistics import line_at
from analysis.reports.lid import OBSERVABLES

# the power of h0 each observable scales with in a pile self-similar in h0, and whether it is a
# positive magnitude (read on log y) or an angle or a share (read on y). The boundary fluxes are
# counted through layers of a fixed 3 D (`analysis.physics.fluxes`), so a self-similar flow carries
# speed x 3 D through them, h0^1, while the roll's flux goes as h0^2; the bulk share of the
# circulation, one less their ratio, then grows with h0 by itself and is compared as it is.
SELF_SIMILAR = {"beta_steady_deg": (0, False), "alpha_push_deg": (0, False), "alpha_pull_deg": (0, False),
                "P_max_rel_steady": (0, True), "speed": (1, True), "roll_flux": (2, True), "flux_wall": (1, True),
                "flux_surface": (1, True), "flux_band": (1, True), "bulk_flux_share": (0, False),
                "D_xx": (2, True), "peclet_flowing": (0, True)}


def at_relative_stroke(sweep: pd.DataFrame, large: pd.DataFrame, stroke_m: float) -> tuple[list[dict], dict]:
    """Each SELF_SIMILAR observable of the small pile's `sweep` (one row per run, with
    `amplitude_m` and `h0_nominal_m`, both m) read at the x0/h0 of the `large` runs (stroke
    `stroke_m`), through a least-squares line against log x0 of its runs at the two strokes around
    it (`line_at`), and scaled by the depths' ratio to that observable's power: the line's value
    with its t 95% interval (in the report's units, `OBSERVABLES`), each large run's difference
    in units of the line's residual SD (on log y for a magnitude), and for a magnitude the power of
    h0 that would carry the small pile's value onto each large run, with the line's interval only
    (one large run has no scatter of its own to add). Empty where the sweep does not bracket it."""
    h0_small, h0_large = float(sweep["h0_nominal_m"].median()), float(large["h0_nominal_m"].median())
    target = stroke_m * h0_small / h0_large   # the small pile's stroke at the large one's x0/h0
    strokes = np.sort(sweep["amplitude_m"].unique())
    below, above = strokes[strokes <= target], strokes[strokes >= target]
    where = {"h0_small_m": h0_small, "h0_large_m": h0_large, "x0_over_h0": stroke_m / h0_large,
             "small_stroke_m": target}
    if not (len(below) and len(above)):
        return [], where
    pair = [float(below.max()), float(above.min())]
    where["small_strokes_m"] = pair
    near = sweep[np.isin(sweep["amplitude_m"], pair)]
    x = np.log(near["amplitude_m"].to_numpy(float))
    ln_ratio = math.log(h0_large / h0_small)
    out = []
    for col, (power, magnitude) in SELF_SIMILAR.items():
        if col not in near or col not in large:
            continue
        name, unit, scale = OBSERVABLES[col]
        y = pd.to_numeric(near[col], errors="coerce").to_numpy(float) * scale
        ok = np.isfinite(y) & ((y > 0) if magnitude else True)
        big = pd.to_numeric(large[col], errors="coerce").dropna().to_numpy(float) * scale
        big = big[big > 0] if magnitude else big
        factor = (h0_large / h0_small) ** power
        try:   # line_at refuses fewer than 3 points or a single stroke: no reading of this observable
            iv = line_at(x[ok], np.log(y[ok] * factor) if magnitude else y[ok], math.log(target))
        except ValueError:
            continue
        back = np.exp if magnitude else (lambda v: v)
        read = [float(back(iv.mean + k * iv.half_width)) for k in (-1, 0, 1)]
        diffs = [float(((math.log(v) if magnitude else v) - iv.mean) / iv.sd) for v in big]
        matching = [[float(power + (math.log(v) - iv.mean + k * iv.half_width) / ln_ratio) for k in (-1, 0, 1)]
                    for v in big] if magnitude else []
        out.append({"observable": name, "column": col, "unit": unit, "h0_power": power, "on_log": magnitude,
                    "n": iv.n, "small_at_x0_over_h0": read[1], "small_ci95": [read[0], read[2]],
                    "residual_sd": iv.sd, "large_values": big.tolist(), "large_minus_small_in_sd": diffs,
                    "matching_h0_power": matching})
    return out, where
