"""The Coulomb wedge theory (analysis.physics.coulomb), its figures and the `embankment theory` command."""
from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from analysis.physics.coulomb import (InputError, active_force, active_limit, cyclic_root, cyclic_solution,
                              passive_force, passive_limit, to_newtons)
from analysis.views.theory import PAPER_TABLE_1
from liggghts_driver import cli

rad = np.radians


def coulomb_passive(phi, phi_w, beta):
    """Horizontal part of Coulomb's passive thrust, vertical wall, K_p cos(phi_w)."""
    f, d, b = rad(phi), rad(phi_w), rad(beta)
    root = np.sqrt(np.sin(f + d) * np.sin(f + b) / (np.cos(d) * np.cos(b)))
    return np.cos(f) ** 2 / (1 - root) ** 2


def coulomb_active(phi, phi_w, beta):
    """Horizontal part of Coulomb's active thrust, vertical wall, K_a cos(phi_w)."""
    f, d, b = rad(phi), rad(phi_w), rad(beta)
    root = np.sqrt(np.sin(f + d) * np.sin(f - b) / (np.cos(d) * np.cos(b)))
    return np.cos(f) ** 2 / (1 + root) ** 2


# --- limits against closed forms -------------------------------------------------------------

def test_rankine_angles_and_coefficients_without_wall_friction_or_slope():
    phi = np.linspace(5, 60, 12)
    s = np.sin(rad(phi))
    alpha_p, p_p = passive_limit(phi, 0, 0)
    alpha_a, p_a = active_limit(phi, 0, 0)
    np.testing.assert_allclose(alpha_p, 45 - phi / 2, atol=1e-6)
    np.testing.assert_allclose(alpha_a, 45 + phi / 2, atol=1e-6)
    np.testing.assert_allclose(p_p, (1 + s) / (1 - s), rtol=1e-6)
    np.testing.assert_allclose(p_a, (1 - s) / (1 + s), rtol=1e-6)


@pytest.mark.parametrize("phi, phi_w, beta", [
    (20, 10, 0), (30, 20, 0), (30, 30, 0), (40, 30, 0), (35, 5, 30), (30, 10, 28.4),
    (25, 15, 10), (30, 10, -10), (45, 20, 20),
])
def test_wedge_optimum_matches_coulombs_coefficients_with_wall_friction_and_slope(phi, phi_w, beta):
    assert passive_limit(phi, phi_w, beta)[1] == pytest.approx(coulomb_passive(phi, phi_w, beta), rel=1e-6)
    assert active_limit(phi, phi_w, beta)[1] == pytest.approx(coulomb_active(phi, phi_w, beta), rel=1e-6)


def test_limits_are_the_extrema_of_the_force_over_alpha():
    alpha_p, p_p = passive_limit(30, 10, 15)
    alpha_a, p_a = active_limit(30, 10, 15)
    d = np.array([-1e-3, 1e-3, -1.0, 1.0])
    assert np.all(passive_force(alpha_p + d, 30, 10, 15) > p_p)
    assert np.all(active_force(alpha_a + d, 30, 10, 15) < p_a)
    assert passive_force(alpha_p, 30, 10, 15) == pytest.approx(p_p, rel=1e-12)


def test_passive_optimum_falls_on_the_floor_for_a_surface_falling_steeply_away():
    alpha, p = passive_limit(30, 10, -29)
    assert alpha == 0.0
    assert p == pytest.approx(passive_force(0.0, 30, 10, -29), rel=1e-12)
    # the closed form minimises over planes dipping under the floor too, hence lower
    assert p > coulomb_passive(30, 10, -29)


def test_force_formulas_outside_the_failure_range():
    assert passive_force(60, 30, 10, 0) == np.inf  # alpha + phi + phi_w >= 90: the wedge locks
    assert active_force(20, 30, 10, 0) < 0  # alpha < phi: the block stands alone
    assert active_force(30, 30, 10, 0) == pytest.approx(0, abs=1e-15)


# --- the cyclic solution -------------------------------------------------------------------------

@pytest.mark.parametrize("phi", [5, 20, 30, 40, 44])
def test_cyclic_solution_without_wall_friction_is_alpha_45(phi):
    sol = cyclic_solution(phi, 0)
    assert sol.reason is None
    assert sol.alpha_deg == pytest.approx(45, abs=1e-9)
    # Eq. 4b at alpha = 45 deg and phi_w = 0: tan(beta) = 1 - cos(2 phi) = 2 sin^2(phi)
    assert sol.beta_deg == pytest.approx(np.degrees(np.arctan(2 * np.sin(rad(phi)) ** 2)), abs=1e-9)


@pytest.mark.parametrize("phi, phi_w", [(20, 10), (20, 30), (30, 10), (30, 20), (10, 45)])
def test_cyclic_root_solves_the_papers_equations_4a_and_3a(phi, phi_w):
    alpha, beta = cyclic_root(phi, phi_w)
    a, b, f, t = rad(alpha), rad(beta), rad(phi), np.tan(rad(phi_w))
    cot = lambda x: 1 / np.tan(x)  # noqa: E731
    eq_4a = ((1 + cot(a + f) ** 2) * (cot(a - f) + t) - (1 + cot(a - f) ** 2) * (cot(a + f) - t))
    eq_3a = ((1 + np.tan(a) ** 2) / (np.tan(a) - np.tan(b))
             - (1 + cot(a + f) ** 2) / (cot(a + f) - t))
    assert abs(eq_4a) < 1e-9 and abs(eq_3a) < 1e-9


@pytest.mark.parametrize("phi, phi_w", [(20, 0), (20, 30), (30, 10), (30, 20), (40, 0), (5, 45)])
def test_at_beta_cyclic_passive_and_active_failure_share_the_plane(phi, phi_w):
    sol = cyclic_solution(phi, phi_w)
    alpha_p, p_p = passive_limit(phi, phi_w, sol.beta_deg)
    alpha_a, p_a = active_limit(phi, phi_w, sol.beta_deg)
    assert alpha_p == pytest.approx(sol.alpha_deg, abs=1e-6)
    assert alpha_a == pytest.approx(sol.alpha_deg, abs=1e-6)
    assert (p_p, p_a) == (pytest.approx(sol.P_passive, rel=1e-9), pytest.approx(sol.P_active, rel=1e-9))


def test_cyclic_solution_exists_exactly_where_2phi_plus_phi_w_is_below_90():
    for phi in np.arange(1, 80, 1.5):
        for phi_w in np.arange(0, 60, 2.5):
            sol = cyclic_solution(phi, phi_w)
            assert (sol.reason is None) == (2 * phi + phi_w < 90), (phi, phi_w, sol.reason)
            if sol.reason is None:
                assert sol.beta_deg < phi and sol.alpha_deg > sol.beta_deg
                assert sol.P_passive > sol.P_active > 0
            else:
                assert sol.alpha_deg is sol.beta_deg is sol.P_passive is sol.P_active is None


@pytest.mark.parametrize("phi, phi_w, words", [
    (40, 30, "alpha = 28.93 <= beta = 37.63"),
    (30, 30, "2 phi + phi_w = 90 >= 90"),
    (40, 10, "2 phi + phi_w = 90 >= 90"),
    (60, 45, "Eq. 4a has no root"),
])
def test_no_cyclic_solution_says_why(phi, phi_w, words):
    assert words in cyclic_solution(phi, phi_w).reason


# --- the paper's Table 1 ----------------------------------------------------------------------

TABLE = {(row[0], row[1]): row[2:] for row in PAPER_TABLE_1}


@pytest.mark.parametrize("phi, phi_w", [k for k in TABLE if k != (30, 30)])
def test_table_1_horizontal_surface_forces_agree_with_the_paper(phi, phi_w):
    # (30, 30) is left out: the printed row is not a (30, 30) result (docs/theory.md)
    passive, active = TABLE[phi, phi_w][:2]
    assert passive_limit(phi, phi_w)[1] == pytest.approx(passive, rel=0.02)
    assert active_limit(phi, phi_w)[1] == pytest.approx(active, rel=0.02, abs=0.005)


@pytest.mark.parametrize("phi, phi_w", [(20, 0), (20, 10), (20, 30), (30, 0), (30, 10), (30, 20)])
def test_table_1_cyclic_slope_and_forces_at_the_papers_slope(phi, phi_w):
    beta_paper, passive, active = TABLE[phi, phi_w][2:]
    assert cyclic_solution(phi, phi_w).beta_deg == pytest.approx(beta_paper, abs=0.6)
    # the paper's forces are those at its rounded slope; near the lock at (30, 20) the passive
    # force changes by 13 per degree of slope and the printed 79 is not reproduced
    assert active_limit(phi, phi_w, beta_paper)[1] == pytest.approx(active, rel=0.02)
    if (phi, phi_w) != (30, 20):
        assert passive_limit(phi, phi_w, beta_paper)[1] == pytest.approx(passive, rel=0.02)


@pytest.mark.parametrize("phi, phi_w", [(30, 30), (40, 10), (40, 30)])
def test_table_1_pairs_without_a_cyclic_solution(phi, phi_w):
    assert cyclic_solution(phi, phi_w).reason is not None


# --- arrays, units, bad input -------------------------------------------------------------------

def test_limits_broadcast_over_arrays_like_scalar_calls():
    phi = np.array([[20.0], [30.0], [40.0]])
    phi_w = np.array([0.0, 10.0, 20.0, 25.0])
    beta = 5.0
    for limit in (passive_limit, active_limit):
        alpha, p = limit(phi, phi_w, beta)
        assert alpha.shape == p.shape == (3, 4)
        for i, j in np.ndindex(3, 4):
            a_ij, p_ij = limit(float(phi[i, 0]), float(phi_w[j]), beta)
            assert np.ndim(a_ij) == 0
            assert (alpha[i, j], p[i, j]) == (a_ij, p_ij)
    alpha, beta = cyclic_root(np.array([20.0, 30.0, 60.0]), np.array([0.0, 10.0, 45.0]))
    np.testing.assert_allclose(alpha[:2], [45.0, cyclic_solution(30, 10).alpha_deg])
    assert np.isnan(alpha[2]) and np.isnan(beta[2])


def test_to_newtons_multiplies_by_rho_g_h0_squared_over_two_times_thickness():
    newtons = to_newtons(3.0, density_kg_m3=1500.0, h0_m=0.3, thickness_m=0.005)
    assert newtons == pytest.approx(3.0 * 1500.0 * 9.80665 * 0.3**2 / 2 * 0.005, rel=1e-12)
    np.testing.assert_allclose(to_newtons(np.array([1.0, 2.0]), 1000.0, 1.0, 1.0),
                               [4903.325, 9806.65])


@pytest.mark.parametrize("call, name, value, rule", [
    (lambda: passive_limit(0, 10), "phi_deg", 0.0, "(0, 90)"),
    (lambda: active_limit(90, 10), "phi_deg", 90.0, "(0, 90)"),
    (lambda: active_limit([30, -5], 10), "phi_deg", -5.0, "(0, 90)"),
    (lambda: passive_limit(30, -1), "phi_w_deg", -1.0, "[0, 90)"),
    (lambda: active_limit(30, 10, 30), "beta_deg", 30.0, "|beta| < phi"),
    (lambda: active_limit(30, 10, -35), "beta_deg", -35.0, "|beta| < phi"),
    (lambda: passive_limit(float("nan"), 10), "phi_deg", float("nan"), "finite"),
    (lambda: cyclic_solution(30, float("inf")), "phi_w_deg", float("inf"), "finite"),
    (lambda: passive_force(10, 30, 10, 20), "alpha_deg", 10.0, "> beta_deg"),
    (lambda: active_force(95, 30, 10), "alpha_deg", 95.0, "[0, 90)"),
    (lambda: passive_limit(50, 45), "phi_deg + phi_w_deg + max(beta_deg, 0)", 95.0, "finite passive force"),
    (lambda: to_newtons(1.0, 0.0, 0.3, 0.005), "density_kg_m3", 0.0, "> 0"),
])
def test_bad_input_raises_value_error_naming_parameter_value_and_rule(call, name, value, rule):
    with pytest.raises(ValueError) as info:
        call()
    err = info.value
    assert isinstance(err, InputError) and err.parameter == name and rule in err.rule
    assert err.value == value or (np.isnan(value) and np.isnan(err.value))
    assert str(err).startswith(f"{name} = ")


# --- the `embankment theory` command ---------------------------------------------------------------

@pytest.fixture
def theory(monkeypatch, capsys):
    """Run `embankment theory ARGS` through liggghts_driver.cli; return (code, stdout, stderr)."""
    assert "theory" in cli.COMMANDS
    # only this subcommand: the others' modules are not needed to parse it
    monkeypatch.setattr(cli, "COMMANDS", ("theory",))

    def run(*args):
        code = cli.main(["theory", *map(str, args)])
        out, err = capsys.readouterr()
        return code, out, err
    return run


def test_cli_json_gives_the_limits_and_the_cyclic_solution(theory):
    code, out, _ = theory("--phi", 30, "--phi-w", 10, "--beta", 5, "--json")
    assert code == 0
    r = json.loads(out)
    sol = cyclic_solution(30, 10)
    assert (r["alpha_passive_deg"], r["P_passive"]) == tuple(float(v) for v in passive_limit(30, 10, 5))
    assert (r["alpha_active_deg"], r["P_active"]) == tuple(float(v) for v in active_limit(30, 10, 5))
    assert (r["beta_cyclic_deg"], r["alpha_cyclic_deg"]) == (sol.beta_deg, sol.alpha_deg)
    assert (r["P_passive_cyclic"], r["P_active_cyclic"]) == (sol.P_passive, sol.P_active)
    assert r["cyclic_reason"] is None


def test_cli_json_without_cyclic_solution_has_null_fields_and_a_reason(theory):
    code, out, _ = theory("--phi", 40, "--phi-w", 30, "--json")
    r = json.loads(out)
    assert code == 0 and r["beta_deg"] == 0.0
    assert r["P_passive"] == pytest.approx(coulomb_passive(40, 30, 0), rel=1e-9)
    assert all(r[k] is None for k in ("beta_cyclic_deg", "alpha_cyclic_deg",
                                      "P_passive_cyclic", "P_active_cyclic"))
    assert "alpha = 28.93 <= beta = 37.63" in r["cyclic_reason"]


def test_cli_prints_a_readable_table(theory):
    code, out, _ = theory("--phi", 30, "--phi-w", 0)
    assert code == 0
    lines = {line.split("  ")[0]: line.split() for line in out.splitlines()}
    assert lines["passive (push)"][-3:] == ["0.00", "30.00", "3"]
    assert lines["cyclic, active"][-3:] == ["26.57", "45.00", "0.5359"]


@pytest.mark.parametrize("args, message", [
    (("--phi", 95, "--phi-w", 10), "--phi = 95.0: must lie within (0, 90)"),
    (("--phi", 30, "--phi-w", -2), "--phi-w = -2.0: must lie within [0, 90)"),
    (("--phi", 30, "--phi-w", 10, "--beta", 31), "--beta = 31.0: must satisfy |beta| < phi"),
    (("--phi", "nan", "--phi-w", 10), "--phi = nan: must be a finite angle"),
    (("--phi", 50, "--phi-w", 45), "--phi + --phi-w + max(--beta, 0) = 95.0: must be < 90"),
    (("--phi", 30), "give both --phi DEG and --phi-w DEG"),
])
def test_cli_bad_input_exits_2_naming_option_value_and_rule(theory, args, message):
    code, out, err = theory(*args)
    assert code == 2 and out == ""
    assert message in err


def test_cli_figures_writes_the_pngs_and_table_1(theory, tmp_path):
    code, out, _ = theory("--figures", tmp_path / "fig")
    assert code == 0
    names = sorted(p.name for p in (tmp_path / "fig").iterdir())
    assert names == ["fig5_cyclic_slope.png", "fig6_forces.png", "table1.csv", "table1.md"]
    assert len(out.splitlines()) == 4
    for png in ("fig5_cyclic_slope.png", "fig6_forces.png"):
        assert (tmp_path / "fig" / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with open(tmp_path / "fig" / "table1.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert [(int(r["phi_deg"]), int(r["phi_w_deg"])) for r in rows] == list(TABLE)
    row = rows[3]  # phi = 30, phi_w = 0: Rankine and the exact cyclic slope atan(1/2)
    assert float(row["P_passive_beta0"]) == pytest.approx(3.0)
    assert float(row["beta_cyclic_deg"]) == pytest.approx(np.degrees(np.arctan(0.5)))
    assert "30; 30 | 8.743 (22.4)" in (tmp_path / "fig" / "table1.md").read_text()
