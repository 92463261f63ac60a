"""Boundary fluxes of a roll: grains sampled in prescribed wedge flows with known stream functions."""
import math

import numpy as np
import pytest

from analysis.physics.fluxes import BOUNDARIES, boundary_fluxes, section_flux, section_profile, sections

H0, ALPHA, LAYER, BIN, HALF = 0.08, 45.0, 0.015, 0.0025, 0.005
TAN = math.tan(math.radians(ALPHA))
X_END = H0 / TAN + 0.02
SHAPES = {  # psi / 1e-6 as a function of r = g / g_max in [0, 1]
    "layered": lambda r: np.tanh(6 * r) / np.tanh(6.0),   # the flow in thin layers along the outline
    "linear": lambda r: r,
    "bulk": lambda r: r**4,                                # the flow in the wedge's middle
}


def wedge_psi(x, z, shape):
    """A roll filling the wedge wall / band / flat surface at H0: psi = 1e-6 * SHAPES[shape](g /
    g_max) with g = x (H0 - z) (z - x tan alpha) inside and 0 outside."""
    g = np.clip(x, 0, None) * np.clip(H0 - z, 0, None) * np.clip(z - x * TAN, 0, None)
    g_max = (H0 / 3) ** 3 / TAN  # at x = H0 / (3 tan), z = 2 H0 / 3
    return 1e-6 * SHAPES[shape](g / g_max)


def samples(shape, n, noise_m=0.0, seed=0):
    """Start positions uniform in the pile (0..X_END, 0..H0) and one cycle's step: the prescribed
    flow (u = dpsi/dz, w = -dpsi/dx) plus Gaussian noise of `noise_m` per component; and each
    sample's share of the pile's area."""
    rng = np.random.default_rng(seed)
    start = np.zeros((n, 3))
    start[:, 0], start[:, 2] = rng.uniform(0, X_END, n), rng.uniform(0, H0, n)
    x, z, eps = start[:, 0], start[:, 2], 1e-6
    step = np.zeros((n, 3))
    step[:, 0] = (wedge_psi(x, z + eps, shape) - wedge_psi(x, z - eps, shape)) / (2 * eps)
    step[:, 2] = -(wedge_psi(x + eps, z, shape) - wedge_psi(x - eps, z, shape)) / (2 * eps)
    step[:, [0, 2]] += rng.normal(0, noise_m, (n, 2)) if noise_m else 0.0
    return start, step, X_END * H0 / n


def profile_x():
    x = np.arange(BIN / 2, X_END, BIN)
    return x, np.full(x.size, H0)


def exact(a, e, shape):
    """Q(layer) and max Q(s) of the prescribed psi along the section a -> e."""
    s = np.linspace(0, 1, 4001)[:, None]
    pts = np.asarray(a) + (np.asarray(e) - np.asarray(a)) * s
    psi = wedge_psi(pts[:, 0], pts[:, 1], shape)
    layer = float(np.interp(LAYER, s[:, 0] * math.dist(a, e), psi)) - psi[0]
    return layer, float(psi.max() - psi[0])


@pytest.mark.parametrize("shape", list(SHAPES))
def test_layer_and_section_fluxes_match_the_prescribed_stream_function(shape):
    start, step, weight = samples(shape, 400_000)
    secs = sections(*profile_x(), ALPHA, LAYER)
    assert set(secs) == set(BOUNDARIES)
    (x0, z0), (x1, z1) = secs["wall"]
    assert z0 == pytest.approx(H0 / 2) and x1 == pytest.approx(H0 / 2 / TAN)
    for b, (a, e) in secs.items():
        got = section_flux(section_profile(start, step, weight, a, e, BIN, HALF), BIN, LAYER)
        want_layer, want_section = exact(a, e, shape)
        # counting grains has Poisson noise (the layer's own standard error) on top of the binning's
        assert got["section"] == pytest.approx(want_section, rel=0.08), b
        assert got["layer"] == pytest.approx(want_layer, abs=3 * got["layer_se"] + 0.02 * want_layer), b
    # the band's section goes from the static zone to the surface: a steady roll crosses it net 0
    got = section_flux(section_profile(start, step, weight, *secs["band"], BIN, HALF), BIN, LAYER)
    assert abs(got["net"]) < 0.03 * got["section"]


def test_the_bulk_share_tells_a_layered_roll_from_a_bulk_roll():
    shares = {}
    for shape in ("layered", "bulk"):
        start, step, weight = samples(shape, 400_000)
        out = boundary_fluxes(start, step, weight, *profile_x(), ALPHA, LAYER, BIN, HALF)
        secs = sections(*profile_x(), ALPHA, LAYER)
        want = [exact(*secs[b], shape) for b in BOUNDARIES]
        assert out["bulk_flux_share"] == pytest.approx(1 - min(w[0] for w in want) / max(w[1] for w in want),
                                                       abs=0.07)
        assert out["flux_wall_share"] == pytest.approx(want[0][0] / want[0][1], abs=0.04)
        for b in BOUNDARIES:
            assert out[f"flux_{b}"] > 0, b   # the paper's roll: down the wall, along the surface, up the band
        shares[shape] = out["bulk_flux_share"]
    assert shares["bulk"] - shares["layered"] > 0.2


def test_a_band_layer_going_the_other_way_leaves_the_whole_circulation_to_the_bulk():
    start, step, weight = samples("linear", 200_000)
    x, h = profile_x()
    a, e = sections(x, h, ALPHA, LAYER)["band"]
    t = (np.asarray(e) - np.asarray(a)) / math.dist(a, e)
    across = (start[:, [0, 2]] - a) @ t
    along_band = np.array([t[1], 0.0, -t[0]])
    step[(across > 0) & (across < LAYER) & (np.abs((start[:, [0, 2]] - a) @ [t[1], -t[0]]) < 0.01)] -= 2e-4 * along_band
    out = boundary_fluxes(start, step, weight, x, h, ALPHA, LAYER, BIN, HALF)
    assert out["flux_band"] < 0 < out["flux_wall"]
    assert out["bulk_flux_share"] == 1.0


def test_the_layer_fluxes_standard_error_matches_the_spread_over_draws():
    a, e = sections(*profile_x(), ALPHA, LAYER)["wall"]
    draws = [section_flux(section_profile(*samples("linear", 20_000, noise_m=0.002, seed=k), a, e, BIN, HALF),
                          BIN, LAYER) for k in range(40)]
    assert all(d["net_se"] > d["layer_se"] > 0 for d in draws)
    spread = np.std([d["layer"] for d in draws], ddof=1)
    assert np.median([d["layer_se"] for d in draws]) == pytest.approx(spread, rel=0.3)


def test_no_band_angle_a_band_above_the_surface_or_a_reversed_roll_give_nan():
    start, step, weight = samples("linear", 50_000)
    x, h = profile_x()
    assert math.isnan(boundary_fluxes(start, step, weight, x, h, float("nan"), LAYER, BIN, HALF)["bulk_flux_share"])
    assert sections(x, h + 10.0, ALPHA, LAYER) == {}
    out = boundary_fluxes(start, -step, weight, x, h, ALPHA, LAYER, BIN, HALF)
    assert all(math.isnan(out[f"flux_{b}"]) for b in BOUNDARIES)
