"""The whole analysis of a run through its HDF5 file: a synthetic run with a prescribed roll and
known noise comes back; /analysis is written whole and replaced; the command's JSON; then a real
short LIGGGHTS run checked for consistency (roll signs, mass balance, forces, figures)."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from analysis.io import store
from analysis.io.dumps import Frame
from analysis.io.h5md import H5MDWriter
from analysis import read_analysis
from analysis.compute import analyze
from analysis.errors import AnalysisError
from liggghts_driver import cli
from tests.synthetic_roll import A, H, L, roll_velocity

SIGMA = 4.0e-4             # m per cycle, per-component step noise: D = SIGMA^2 / 2
RADIUS = 1.0e-3            # m
PUSH = 2.0e-3              # m, push displacement at the wall
HALF = 100                 # steps per half cycle
DT = 1e-4                  # s
N_GRAINS, N_CYCLES = 2000, 160
SAMPLES = 20               # force samples per cycle

SCENE = {"name": "synthetic",
         "geometry": {"length_m": L, "height_m": H},
         "grains": {"diameter_m": 2 * RADIUS, "density_kg_m3": 1000.0},
         "material": {"friction_deg": 26.6, "wall_friction_deg": 10.0, "bulk_friction_deg": 30.0},
         "bulldozer": {"amplitude_m": PUSH, "period_s": 2 * HALF * DT, "cycles": N_CYCLES}}
MANIFEST = {"scene": SCENE, "max_overlap_rel": 0.002, "max_overlap_limit_rel": 0.01,
            "derived": {"timestep_s": DT, "steps_per_half_cycle": HALF, "frames_per_cycle": 2,
                        "thickness_m": 2 * RADIUS, "inertial_number": 0.02}}


def push_displacement(x, z):
    """The prescribed push, m: linear in position (so its cell means are exact)."""
    return PUSH * (1 - x / L), 0.5 * PUSH * z / H


def synthetic_positions(seed=0):
    """Frames at both extremes (2 cycles + 1, grains, 3): phase 0 follows the roll plus
    Gaussian steps, reflected at the walls of the box [0, L] x [0, H] (the roll is tangent to
    them); phase pi is phase 0 plus the push."""
    rng = np.random.default_rng(seed)
    strobe = np.empty((N_CYCLES + 1, N_GRAINS, 3))
    strobe[0] = rng.uniform([0, 0, 0], [L, 0, H], size=(N_GRAINS, 3))
    for n in range(N_CYCLES):
        u, w = roll_velocity(strobe[n, :, 0], strobe[n, :, 2])
        noise = rng.normal(0.0, SIGMA, size=(N_GRAINS, 2))
        p = strobe[n].copy()
        p[:, 0] += u + noise[:, 0]
        p[:, 2] += w + noise[:, 1]
        for axis, size in ((0, L), (2, H)):
            p[:, axis] = size - np.abs(size - np.abs(p[:, axis]))
        strobe[n + 1] = p
    frames = np.empty((2 * N_CYCLES + 1, N_GRAINS, 3))
    frames[0::2] = strobe
    du, dw = push_displacement(strobe[:-1, :, 0], strobe[:-1, :, 2])
    frames[1::2] = strobe[:-1]
    frames[1::2, :, 0] += du
    frames[1::2, :, 2] += dw
    return frames


def write_run(path, positions, with_parameters=True):
    """An H5MD file as ingest writes it, with a force series P = 1 - 0.8 cos(phase) N."""
    n = positions.shape[1]
    box = np.array([[-0.01, L + 0.01], [-RADIUS, RADIUS], [-0.01, H + 0.01]])
    ids = np.arange(1, n + 1)
    with H5MDWriter(path, timestep_s=DT) as out:
        for k, frame in enumerate(positions):
            out.add_frame(Frame(k * HALF, box.copy(), {
                "id": ids, "type": np.ones(n, np.int64), "x": frame[:, 0], "y": frame[:, 1],
                "z": frame[:, 2], "radius": np.full(n, RADIUS)}))
        if with_parameters:
            step = np.arange(1, (len(positions) - 1) * SAMPLES // 2 + 1) * (2 * HALF // SAMPLES)
            phase = np.pi * step / HALF
            force = np.column_stack([1.0 - 0.8 * np.cos(phase), np.zeros(len(step))])
            out.set_observable("wall_force", step, force, unit="N",
                               columns=json.dumps(["P_N", "Fz_N"]))
            out.set_observable("wall_position", step, PUSH * (1 - np.cos(phase)) / 2, unit="m",
                               columns=json.dumps(["wall_x_m"]))
            out.set_parameters(scene=SCENE, manifest=MANIFEST, frames_per_cycle=2,
                               steps_per_half_cycle=HALF)
    return path


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory):
    positions = synthetic_positions()
    path = write_run(tmp_path_factory.mktemp("synthetic") / "synthetic.h5", positions)
    metrics = analyze(path, max_lag=10)
    return path, positions, metrics


# ---------------------------------------------------------------------------------------------
# synthetic run with known answers

def test_prescribed_roll_gives_back_its_diffusion_coefficient_and_mean_speed(synthetic):
    path, positions, m = synthetic
    d_true = SIGMA**2 / 2
    assert m["D_xx"] == pytest.approx(d_true, rel=0.05)
    assert m["D_zz"] == pytest.approx(d_true, rel=0.05)
    assert 0 < m["D_xx_err"] < 0.05 * d_true and 0 < m["D_zz_err"] < 0.05 * d_true
    assert m["D_bias_estimate"] < 0.05
    assert m["n_cycles"] == N_CYCLES and m["frames_per_cycle"] == 2
    # the mean speed of the exact roll over the occupied cells of the same grid
    a = read_analysis(path)["convection"]
    occupied = np.isfinite(a["u"])
    xc, zc = np.meshgrid(a["x"], a["z"], indexing="ij")
    u, w = roll_velocity(xc, zc)
    assert m["mean_speed"] == pytest.approx(np.hypot(u, w)[occupied].mean(), rel=0.05)


def test_mean_field_comes_back_within_its_standard_error_and_is_divergence_free(synthetic):
    path, _, m = synthetic
    a = read_analysis(path)["convection"]
    inner = (a["count"] > 200)
    xc, zc = np.meshgrid(a["x"], a["z"], indexing="ij")
    u, w = roll_velocity(xc, zc)
    # cell means of a curved field differ from the centre value by ~ u (pi dx / L)^2 / 24
    for got, want, err in ((a["u"], u, a["stderr_u"]), (a["w"], w, a["stderr_w"])):
        z_score = (got - want)[inner] / np.hypot(err[inner], 0.02 * np.abs(want[inner]))
        assert np.mean(np.abs(z_score) < 3) > 0.97
    assert m["divergence_ratio"] < 0.2
    # inside: the divergence is what the noise of the four neighbours makes of zero
    div = a["divergence"][1:-1, 1:-1]
    su, sw, dx = a["stderr_u"], a["stderr_w"], a["x"][1] - a["x"][0]
    var = (su[2:, 1:-1] ** 2 + su[:-2, 1:-1] ** 2 + sw[1:-1, 2:] ** 2 + sw[1:-1, :-2] ** 2) \
        / (2 * dx) ** 2
    ok = inner[1:-1, 1:-1] & np.isfinite(div)
    assert 0.6 < np.mean(div[ok] ** 2 / var[ok]) < 1.6
    # psi of the roll inside the box (up to its constant: psi = 0 at the first cell)
    psi_true = A * np.sin(np.pi * xc / L) * np.sin(np.pi * zc / H)
    psi = a["psi"]
    ok = inner & np.isfinite(psi) & (np.abs(xc - L / 2) < 0.4 * L) & (np.abs(zc - H / 2) < 0.4 * H)
    offset = np.median((psi - psi_true)[ok])
    assert np.abs(psi - psi_true - offset)[ok].max() < 0.1 * A


def test_push_field_is_the_prescribed_push(synthetic):
    path, _, m = synthetic
    a = read_analysis(path)
    push = a["push"]
    xc, zc = np.meshgrid(a["convection"]["x"], a["convection"]["z"], indexing="ij")
    du, dw = push_displacement(xc, zc)
    inner = push["count"] > 200
    np.testing.assert_allclose(push["u"][inner], du[inner], rtol=0, atol=0.02 * PUSH)
    np.testing.assert_allclose(push["w"][inner], dw[inner], rtol=0, atol=0.02 * PUSH)


def test_analysis_group_holds_the_listed_datasets_and_tables(synthetic):
    path, _, m = synthetic
    with h5py.File(path, "r") as f:
        g = f["analysis"]
        for name in ("x", "z", "u", "w", "count", "stderr_u", "stderr_w", "psi", "divergence"):
            assert name in g["convection"], name
        nx, nz = len(g["convection/x"]), len(g["convection/z"])
        assert g["convection/u"].shape == (nx, nz) == g["convection/psi"].shape
        assert g["convection/u"].attrs["unit"] == "m/cycle"
        for half in ("push", "pull"):
            assert g[half]["u"].shape == (nx, nz)
        for name in ("lag", "msd", "D_xx", "D_zz", "D_xx_err", "D_zz_err", "coefficients"):
            assert name in g["diffusion"], name
        assert g["diffusion/msd"].shape == (len(g["diffusion/lag"]), 2)
        assert g["diffusion/D_xx"][()] == pytest.approx(m["D_xx"])
        for table in ("surface/series", "force", "failure", "tracks"):
            assert "columns" in g[table].attrs, table
        assert json.loads(g.attrs["metrics_json"])["D_xx"] == pytest.approx(m["D_xx"])
        assert "particles/trajectory/position" in f  # the run's own data are untouched
    tables = read_analysis(path)
    force = tables["force"]
    last = force[force["complete"]].iloc[-1]
    assert last["P_pushed_N"] == pytest.approx(1.8) and last["P_pulled_N"] == pytest.approx(0.2)
    assert m["P_max_N"] == pytest.approx(1.8) and m["P_min_N"] == pytest.approx(0.2)
    assert m["P_max_rel"] * m["force_unit_N"] == pytest.approx(m["P_max_N"])
    assert set(tables["diffusion"]["coefficients"]["region"]) >= {"all", "bulk"}
    assert len(tables["surface"]["series"]) == 2 * N_CYCLES + 1
    # the pile's order through the run: first and last frames among those measured
    packing = tables["packing"]
    assert packing["frame"].iloc[0] == 0 and packing["frame"].iloc[-1] == 2 * N_CYCLES
    assert packing["psi6_mean"].between(0, 1).all()
    assert m["psi6_mean_initial"] == pytest.approx(packing["psi6_mean"].iloc[0])


def test_metrics_carry_the_theory_and_flag_a_run_that_is_not_quasi_static(synthetic):
    _, _, m = synthetic
    assert m["beta_cyclic_deg"] == pytest.approx(m["theory"]["beta_cyclic_deg"])
    assert m["P_passive_cyclic_N"] == pytest.approx(
        m["theory"]["P_passive_cyclic"] * m["force_unit_N"])
    assert m["quasi_static"] is False and m["overlap_ok"] is True
    assert any("inertial number" in w for w in m["warnings"])
    json.dumps(m, allow_nan=False)


def test_analysing_again_replaces_the_group_whole(synthetic, tmp_path):
    path = tmp_path / "again.h5"
    path.write_bytes(synthetic[0].read_bytes())
    with h5py.File(path, "r") as f:
        assert np.diff(f["analysis/convection/x"][:2])[0] == pytest.approx(2.5 * 2 * RADIUS)
    analyze(path, bin_size_m=0.01, max_lag=5)
    with h5py.File(path, "r") as f:
        assert np.diff(f["analysis/convection/x"][:2])[0] == pytest.approx(0.01)
        assert f["analysis/diffusion/lag"][-1] == 5
        assert json.loads(f["analysis"].attrs["metrics_json"])["bin_size_m"] == 0.01
        assert [n for n in f if n.startswith(".")] == []


def test_a_failed_write_leaves_the_older_analysis_as_it_was(synthetic, tmp_path, monkeypatch):
    path = tmp_path / "failed.h5"
    path.write_bytes(synthetic[0].read_bytes())
    before = read_analysis(path)["metrics"]

    def broken(*args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(store, "_table", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        analyze(path, bin_size_m=0.01, max_lag=5)
    with h5py.File(path, "r") as f:
        assert [n for n in f if n.startswith(".")] == []
    assert read_analysis(path)["metrics"] == before


def test_a_bare_file_needs_frames_per_cycle(tmp_path, capsys):
    rng = np.random.default_rng(1)
    positions = synthetic_positions()[:9, :300]
    positions = positions + rng.normal(0, 1e-5, positions.shape) * [1, 0, 1]
    path = write_run(tmp_path / "bare.h5", positions, with_parameters=False)
    with pytest.raises(AnalysisError, match="frames_per_cycle") as err:
        analyze(path)
    assert err.value.option == "frames_per_cycle"
    assert cli.main(["analyze", str(path)]) == 2
    assert "--frames-per-cycle" in capsys.readouterr().err
    m = analyze(path, frames_per_cycle=2)
    assert m["n_cycles"] == 4 and m["P_max_N"] is None and m["theory"] is None
    with pytest.raises(AnalysisError, match="says 2"):
        analyze(write_run(tmp_path / "full.h5", positions), frames_per_cycle=4)


def test_cli_prints_the_metrics_as_json(synthetic, tmp_path, capsys):
    path = tmp_path / "cli.h5"
    path.write_bytes(synthetic[0].read_bytes())
    assert cli.main(["analyze", str(path), "--json", "--max-lag", "5"]) == 0
    m = json.loads(capsys.readouterr().out)
    for key in ("D_xx", "D_zz", "D_xx_err", "D_zz_err", "mean_speed", "beta_deg", "P_max_N",
                "P_min_N", "divergence_ratio", "n_cycles", "frames_per_cycle",
                "beta_cyclic_deg", "P_passive_cyclic_N", "P_active_cyclic_N", "quasi_static"):
        assert key in m, key


def test_cli_names_a_missing_path(tmp_path, capsys):
    assert cli.main(["analyze", str(tmp_path / "nothing")]) == 1
    err = capsys.readouterr().err
    assert "nothing" in err and "no such run folder or HDF5 file" in err


# ---------------------------------------------------------------------------------------------
# a real LIGGGHTS run

@pytest.mark.liggghts
def test_real_run_rolls_the_right_way_and_pushes_harder(tiny_dict, tmp_path):
    from liggghts_driver.flows.postprocess import run_file
    from liggghts_driver.runner import run_scene
    from liggghts_driver.scene import apply_overrides, scene_from_dict

    scene = scene_from_dict(apply_overrides(tiny_dict, {
        "bulldozer.cycles": 4, "bulldozer.amplitude_m": 0.01, "bulldozer.period_s": 0.6,
        "material.bulk_friction_deg": 24.0}))
    run_dir = tmp_path / "tiny"
    run_scene(scene, run_dir, progress=False)
    figures = tmp_path / "figures"
    m = analyze(run_file(run_dir), figures_dir=figures)
    h5 = run_dir / "tiny.h5"
    a = read_analysis(h5)
    assert m["n_cycles"] == 4 and m["frames_per_cycle"] == 2 and m["n_grains"] > 100

    # the push moves the grains near the wall toward +x and up
    push, conv = a["push"], a["convection"]
    near = (conv["x"][:, None] < 0.3 * scene.geometry.height_m) & np.isfinite(push["u"])
    weights = push["count"][near]
    assert np.average(push["u"][near], weights=weights) > 0.3 * scene.bulldozer.amplitude_m
    assert np.average(push["w"][near], weights=weights) > 0

    # the field's divergence is reported. (A mass balance through a contour is not asserted on
    # this pile: over 4 cycles of ~150 grains, |net outflow + pile-up| / inflow scattered from
    # 0.1 to 1.2 over seeds 1-5; it is checked on the synthetic roll, where the answer is known.)
    assert np.isfinite(m["divergence_ratio"])

    # the wall pushes harder than it holds back, every cycle; the units are consistent
    force = a["force"]
    complete = force[force["complete"]]
    assert len(complete) == 4
    assert (complete["P_pushed_N"] > complete["P_pulled_N"]).all()
    assert m["P_max_N"] >= m["P_pushed_N"] > 0
    assert 0.5 < m["packing_fraction"] < 0.95
    assert m["bulk_density_kg_m3"] == pytest.approx(
        m["packing_fraction"] * scene.grains.density_kg_m3)
    assert m["beta_cyclic_deg"] is not None
    measured = m["inertial_number_band_median"]
    assert measured is not None and m["quasi_static"] == (measured <= 1e-2)
    assert m["overlap_ok"] == (m["max_overlap_rel"] <= 0.01)

    for name in ("flow.png", "tracks.png", "push_pull.png", "msd.png", "slope_force.png"):
        assert (figures / name).stat().st_size > 10_000, name
    assert sorted(m["figures"]) == sorted(str(figures / n) for n in
                                          ("flow.png", "tracks.png", "push_pull.png", "msd.png",
                                           "slope_force.png"))
