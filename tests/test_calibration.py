"""Calibration: the inversion of Coulomb's wedge, and a real measurement of a packing's angles."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.physics.calibration import angles_from_forces, first_cycle_forces, phi_from_ratio, pile_bulk
from analysis.physics.coulomb import active_limit, passive_limit


@pytest.mark.parametrize("phi,phi_w", [(20.0, 0.0), (24.0, 10.0), (35.0, 20.0)])
def test_phi_from_the_force_ratio_inverts_the_wedge(phi, phi_w):
    ratio = passive_limit(phi, phi_w)[1] / active_limit(phi, phi_w)[1]
    assert phi_from_ratio(ratio, phi_w) == pytest.approx(phi, abs=1e-6)


def test_both_angles_come_back_from_both_forces():
    P_p, P_a = passive_limit(28.0, 12.0)[1], active_limit(28.0, 12.0)[1]
    phi, phi_w = angles_from_forces(P_p, P_a)
    assert phi == pytest.approx(28.0, abs=1e-4) and phi_w == pytest.approx(12.0, abs=1e-4)


def test_an_impossible_ratio_is_an_error_not_an_angle():
    with pytest.raises(ValueError, match="below the wedge"):
        phi_from_ratio(0.5, 10.0)


def test_first_cycle_forces_take_the_tail_of_each_half():
    step = np.arange(0, 201)
    P = np.where(step <= 100, 1.0 + step / 100, 0.2)
    P[95] = 50.0  # one slip spike: the median ignores it
    push, pull = first_cycle_forces(pd.DataFrame({"step": step, "P_N": P}), 100)
    assert push == pytest.approx(1.855, abs=0.01) and pull == pytest.approx(0.2)


def test_pile_bulk_of_a_square_lattice():
    D = 0.005
    ix, iz = np.meshgrid(np.arange(20), np.arange(8), indexing="ij")
    pos = np.stack([(ix.ravel() + 0.5) * D, np.zeros(ix.size), (iz.ravel() + 0.5) * D], axis=1)
    h0, rho_b = pile_bulk(pos, np.full(ix.size, D / 2), 1000.0, D, D)
    assert h0 == pytest.approx(8 * D)
    assert rho_b == pytest.approx(1000.0 * np.pi / 4, rel=1e-9)  # square packing of disks


@pytest.mark.liggghts
def test_contact_friction_half_gives_a_macroscopic_phi_near_24_degrees(tiny_dict, tmp_path):
    from liggghts_driver.flows.calibrate import measure_angles
    from liggghts_driver.scene import apply_overrides, scene_from_dict

    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.amplitude_m": 0.008}))
    m = measure_angles(scene, tmp_path, seeds=3)
    # measured on this 150-grain pile, one seed each: 6.1, 11.4, 17.6, 20.0, 21.6, 22.2 deg (forces
    # normalised by the height at the wall at the end of each half): single small piles scatter by
    # ~6 deg, and plain spheres with contact friction 0.5 stay below 30
    assert all(0 < r["phi_from_ratio_deg"] < 30 for r in m["runs"])
    assert 8 < m["phi_from_ratio_deg"] < 28
    assert 0 < m["phi_from_ratio_deg_err"] < 10
    assert len(m["runs"]) == 3 and all(r["P_passive_N"] > r["P_active_N"] > 0 for r in m["runs"])
    # the result names the pile it calibrates (one cycle, no lid), so a report can match it to its runs
    assert m["scene"]["material"] == scene.to_dict()["material"] and m["scene"]["bulldozer"]["cycles"] == 1
    json.dumps(m, allow_nan=False)


def column_pile(heights_m, D=0.005, x0_m=0.0):
    """Positions and radii of square-packed columns, each as tall as given (from x0 on)."""
    pos = [((i + 0.5) * D + x0_m, 0.0, (k + 0.5) * D) for i, h in enumerate(heights_m) for k in range(round(h / D))]
    return np.array(pos), np.full(len(pos), D / 2)


def synthetic_run(phi, phi_w, rng, noise=0.0, D=0.005, n_half=100):
    """A run whose first push and pull forces follow Coulomb's wedge for (phi, phi_w), each for the
    height at the wall at the end of its half, which differ from the settled pile's."""
    from types import SimpleNamespace

    from analysis.physics.calibration import height_at_wall
    from analysis.physics.wallforce import force_unit_N

    stroke = 2 * D
    settled, r = column_pile([12 * D] * 30, D)
    pushed, _ = column_pile([14 * D] * 4 + [12 * D] * 26, D, stroke)  # a heap against the pushed wall
    pulled, _ = column_pile([11 * D] * 3 + [12 * D] * 27 + [3 * D], D)  # a dip where the wall drew back
    pushed, pulled = pushed[:len(r)], pulled[:len(r)]
    positions = np.stack([settled, pushed, pulled])
    h0, rho_b = pile_bulk(settled, r, 1000.0, D, D)
    unit_push = force_unit_N(rho_b, height_at_wall(pushed, r, stroke, D), D)
    unit_pull = force_unit_N(rho_b, height_at_wall(pulled, r, 0.0, D), D)
    step = np.arange(0, 2 * n_half + 1)
    P = np.where(step <= n_half, passive_limit(phi, phi_w)[1] * unit_push, active_limit(phi, phi_w)[1] * unit_pull)
    P = P * np.exp(noise * rng.normal(size=P.size))
    manifest = {"scene": {"grains": {"density_kg_m3": 1000.0, "diameter_m": D},
                          "bulldozer": {"amplitude_m": stroke}, "material": {"wall_friction_deg": phi_w}},
                "derived": {"steps_per_half_cycle": n_half, "thickness_m": D}}
    return SimpleNamespace(manifest=manifest, force=pd.DataFrame({"step": step, "P_N": P}),
                           positions=positions, radius=r)


def test_forces_are_normalised_by_the_height_at_the_wall_of_their_own_instant():
    from analysis.physics.calibration import measure

    m = measure(synthetic_run(28.0, 12.0, np.random.default_rng(0)))
    assert m["h_push_m"] > m["h0_m"] > m["h_pull_m"]
    assert m["P_passive_rel"] == pytest.approx(passive_limit(28.0, 12.0)[1], rel=1e-9)
    assert m["P_active_rel"] == pytest.approx(active_limit(28.0, 12.0)[1], rel=1e-9)
    assert m["phi_from_ratio_deg"] == pytest.approx(28.0, abs=1e-4)
    assert m["phi_deg"] == pytest.approx(28.0, abs=1e-3) and m["phi_w_deg"] == pytest.approx(12.0, abs=1e-3)
    # the frame-0 height would have biased the ratio, and phi with it
    assert abs(phi_from_ratio(m["ratio"], 12.0) - 28.0) > 1.0


def test_joint_fit_over_seeds_recovers_both_angles_within_its_interval():
    from analysis.physics.calibration import fit_angles, measure

    rng = np.random.default_rng(7)
    runs = [measure(synthetic_run(28.0, 12.0, rng, noise=0.1)) for _ in range(5)]
    fit = fit_angles([r["P_passive_rel"] for r in runs], [r["P_active_rel"] for r in runs])
    assert fit["n"] == 5 and not fit["at_bound"]
    assert abs(fit["phi_deg"] - 28.0) < fit["phi_half_width_deg"]
    assert abs(fit["phi_w_deg"] - 12.0) < fit["phi_w_half_width_deg"]
    assert 0 < fit["phi_sd_deg"] < 3 and 0 < fit["phi_w_sd_deg"] < 6


def test_joint_fit_uncertainty_grows_with_the_force_scatter():
    from analysis.physics.calibration import fit_angles

    rng = np.random.default_rng(3)
    z = rng.normal(size=(2, 6))
    P_p, P_a = passive_limit(28.0, 12.0)[1], active_limit(28.0, 12.0)[1]
    small = fit_angles(P_p * np.exp(0.02 * z[0]), P_a * np.exp(0.02 * z[1]))
    large = fit_angles(P_p * np.exp(0.2 * z[0]), P_a * np.exp(0.2 * z[1]))
    assert large["phi_sd_deg"] > 5 * small["phi_sd_deg"]
    one = fit_angles([P_p], [P_a])
    assert one["phi_deg"] == pytest.approx(28.0, abs=1e-4) and one["phi_sd_deg"] is None


def test_cyclic_uncertainty_propagates_the_angles_covariance():
    from analysis.physics.calibration import cyclic_uncertainty
    from analysis.physics.coulomb import cyclic_solution

    none = cyclic_uncertainty(24.0, 10.0, [[0.0, 0.0], [0.0, 0.0]])
    assert none["beta_cyclic_deg"] == pytest.approx(cyclic_solution(24.0, 10.0).beta_deg)
    assert none["beta_cyclic_deg_sd"] == 0
    u = cyclic_uncertainty(24.0, 10.0, [[1.0, 0.0], [0.0, 0.0]])  # phi +/- 1 deg alone
    shifted = cyclic_solution(25.0, 10.0).beta_deg - cyclic_solution(23.0, 10.0).beta_deg
    assert u["beta_cyclic_deg_sd"] == pytest.approx(shifted / 2, rel=0.02)


@pytest.mark.liggghts
def test_a_seed_that_cannot_be_measured_is_listed_and_the_others_kept(tiny_dict, tmp_path, monkeypatch):
    from liggghts_driver.flows import calibrate
    from liggghts_driver.scene import apply_overrides, scene_from_dict

    real, calls = calibrate.measure, []

    def measure(run):
        calls.append(run.path)
        if len(calls) == 2:
            raise ValueError("ratio 0.5: no wedge gives it")
        return real(run)

    monkeypatch.setattr(calibrate, "measure", measure)
    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.amplitude_m": 0.008}))
    m = calibrate.measure_angles(scene, tmp_path, seeds=3)
    assert m["n"] == 2 and len(m["runs"]) == 2
    assert [f["seed"] for f in m["failed"]] == [scene.model.seed + 1]
    assert "no wedge" in m["failed"][0]["reason"]
    assert m["phi_from_ratio_deg_n"] == 2 and m["phi_from_ratio_deg_ci95"] > 0


def test_the_joint_fit_reaches_a_wall_friction_beyond_28_deg_and_stops_at_phi():
    from analysis.physics.calibration import fit_angles
    from analysis.physics.coulomb import cyclic_solution

    rng = np.random.default_rng(5)
    z = rng.standard_normal((2, 6))
    # outside the domain of the cyclic solution: 2 phi + phi_w = 100 deg
    P_p, P_a = passive_limit(35.0, 30.0)[1], active_limit(35.0, 30.0)[1]
    fit = fit_angles(P_p * np.exp(0.01 * z[0]), P_a * np.exp(0.01 * z[1]))
    assert not fit["at_bound"] and fit["n"] == 6
    assert fit["phi_deg"] == pytest.approx(35.0, abs=fit["phi_half_width_deg"] + 0.5)
    assert fit["phi_w_deg"] == pytest.approx(30.0, abs=fit["phi_w_half_width_deg"] + 0.5)
    assert cyclic_solution(fit["phi_deg"], fit["phi_w_deg"]).alpha_deg is None
    # forces of a wall rougher than the packing: the fit stops at phi_w = phi and says so
    P_p, P_a = passive_limit(25.0, 40.0)[1], active_limit(25.0, 40.0)[1]
    rough = fit_angles(P_p * np.exp(0.01 * z[0]), P_a * np.exp(0.01 * z[1]))
    assert rough["at_bound"] and rough["phi_w_deg"] == pytest.approx(rough["phi_deg"], abs=1e-6)


def test_calibrate_first_seed_starts_the_realisations_there(tiny_dict, tmp_path, monkeypatch, capsys):
    import json

    from liggghts_driver import cli
    from liggghts_driver.cli import calibrate as cli_calibrate
    from tests.test_study import write_scene

    seen = []

    def fake(scene, out, seeds, progress=None, cluster=None, scheduler=None):
        seen.append((scene.model.seed, seeds, out))
        return {"n": 0}

    monkeypatch.setattr(cli_calibrate, "measure_angles", fake)
    write_scene(tmp_path / "s.toml", tiny_dict)
    assert cli.main(["calibrate", str(tmp_path / "s.toml"), "--seeds", "6", "--first-seed", "7",
                     "--out", str(tmp_path / "c"), "--json"]) == 0
    assert seen == [(7, 6, tmp_path / "c")] and json.loads(capsys.readouterr().out) == {"n": 0}


@pytest.mark.liggghts
def test_calibration_seeds_run_side_by_side_as_a_study_that_a_second_call_goes_on_from(tiny_dict, tmp_path):
    from liggghts_driver.flows.calibrate import measure_angles
    from liggghts_driver.runfolder import read_manifest
    from liggghts_driver.scene import apply_overrides, scene_from_dict
    from liggghts_driver.study import ClusterSpec

    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.amplitude_m": 0.008}))
    out = tmp_path / "cal"
    first = measure_angles(scene, out, seeds=2, cluster=ClusterSpec(workers=2))
    seeds = [scene.model.seed, scene.model.seed + 1]
    assert first["n"] == 2 and not first["failed"]
    assert all(r["core_s"] > 0 for r in first["runs"])   # each seed's cost, for a plan that asks for more
    assert all(0 < r["cycle_core_s"] < r["core_s"] for r in first["runs"])   # and its cycle's, fill and settling apart
    started = {s: read_manifest(out / f"seed{s}")["started"] for s in seeds}
    # the study's summary sits beside the seeds' folders, and no result files are written for them
    assert (out / "study.csv").is_file() and not (tmp_path / "results").exists()
    # asked for one more seed, the call runs that one only and measures all three
    again = measure_angles(scene, out, seeds=3, cluster=ClusterSpec(workers=2))
    assert again["n"] == 3 and again["runs"][:2] == first["runs"]
    assert {s: read_manifest(out / f"seed{s}")["started"] for s in seeds} == started
    # a call from a later first seed adds to the folder, and its summary lists every seed in it
    later = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.amplitude_m": 0.008, "model.seed": scene.model.seed + 3}))
    assert measure_angles(later, out, seeds=1, cluster=ClusterSpec(workers=1))["n"] == 1
    summary = pd.read_csv(out / "study.csv")
    assert list(summary["run_id"]) == [f"seed{scene.model.seed + k}" for k in (0, 1, 2, 3)]
    assert set(summary["status"]) == {"done"}


def test_calibrate_names_a_bad_cluster_option_before_anything_runs(tiny_dict, tmp_path, capsys):
    from liggghts_driver import cli
    from tests.test_study import write_scene

    write_scene(tmp_path / "s.toml", tiny_dict)
    assert cli.main(["calibrate", str(tmp_path / "s.toml"), "--workers", "0", "--out", str(tmp_path / "c")]) != 0
    assert "--workers = 0: must be an integer >= 1" in capsys.readouterr().err
    assert not (tmp_path / "c").exists()


@pytest.mark.liggghts
def test_a_seed_whose_run_failed_is_listed_with_its_reason_and_the_others_kept(tiny_dict, tmp_path, monkeypatch):
    from liggghts_driver.flows import calibrate
    from liggghts_driver.runfolder import read_manifest, write_manifest
    from liggghts_driver.scene import apply_overrides, scene_from_dict

    real = calibrate.run_study

    def one_fails(study, root, **options):   # as LIGGGHTS ending in an ERROR leaves its folder
        result = real(study, root, **options)
        folder = Path(root) / study.name / study.runs[1].id
        write_manifest(folder, {**read_manifest(folder), "status": "failed", "reason": "ERROR: Lost atoms: original 150 current 149"})
        return result

    monkeypatch.setattr(calibrate, "run_study", one_fails)
    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.amplitude_m": 0.008}))
    m = calibrate.measure_angles(scene, tmp_path / "cal", seeds=2)
    assert m["n"] == 1 and [f["seed"] for f in m["failed"]] == [scene.model.seed + 1]
    assert m["failed"][0]["reason"] == "run failed: ERROR: Lost atoms: original 150 current 149"
