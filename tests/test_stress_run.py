"""The stress stage end to end on a real tiny run with contacts: ingest into /contacts (also by
appending), the stored fields and their checks (wall force, overburden, symmetry), figures and
the VTK line set; and synthetic checks of the consistency functions."""
from __future__ import annotations

import shutil

import h5py
import numpy as np
import pandas as pd
import pytest
from scipy.constants import g as GRAVITY

from analysis import load, read_analysis
from analysis.io.contacts import read_contact_dump, read_contacts_h5
from analysis.physics.stress_checks import asymmetry, overburden_profile, wall_force_check

# ------------------------------------------------------------------ synthetic checks

def test_wall_force_check_rates_frames_and_gives_the_relative_error():
    force = pd.DataFrame({"step": [100, 200, 300, 400], "P_N": [2.0, 0.5, 0.01, -1.0]})
    sums = np.array([2.0 * 1.01, 0.5 * 0.97, 0.03, -1.0 * 1.02])
    table = wall_force_check([0, 100, 200, 300, 400], np.r_[9.0, sums], force)
    assert table["step"].tolist() == [100, 200, 300, 400]  # step 0 has no force sample
    np.testing.assert_allclose(table["rel_error"], [0.01, 0.03, 2.0, 0.02], rtol=1e-9)
    # a force below 5% of the largest is not rated: its relative error means nothing
    assert table["rated"].tolist() == [True, True, False, True]


def test_overburden_of_a_uniform_column_is_its_weight():
    rho, top, dz = 900.0, 0.05, 0.001
    x = np.arange(0.0005, 0.1, 0.001)
    z = np.arange(0.0005, 0.07, dz)
    density = np.where(z[:, None] < top, rho, 0.0) * np.ones_like(x)
    sigma_zz = np.where(z[:, None] < top, rho * GRAVITY * (top - z[:, None]), 0.0) * np.ones_like(x)
    profile = overburden_profile(x, z, sigma_zz, density, x, np.full(x.size, top), x_range_m=(0.03, 0.07),
                                 margin_m=0.01, bulk_density_kg_m3=rho)
    assert profile["z_m"].min() >= 0.01 and profile["z_m"].max() <= top - 0.01
    assert (profile["n_cells"] == ((x >= 0.03) & (x <= 0.07)).sum()).all()
    np.testing.assert_allclose(profile["weight_Pa"], profile["sigma_zz_Pa"], rtol=1e-9)
    np.testing.assert_allclose(profile["bulk_weight_Pa"], profile["sigma_zz_Pa"], rtol=1e-9)
    np.testing.assert_allclose(profile["depth_m"], top - profile["z_m"], rtol=1e-9)


def test_asymmetry_is_zero_for_a_symmetric_stress_and_scales_with_the_skew_part():
    rng = np.random.default_rng(1)
    szz = rng.uniform(100, 200, (6, 8))
    sxz = rng.normal(0, 30, (6, 8))
    mask = np.ones((6, 8), bool)
    assert asymmetry(sxz, sxz, szz, mask) == 0.0
    assert asymmetry(sxz + 0.1 * szz.mean(), sxz, szz, mask) == pytest.approx(0.1)
    assert np.isnan(asymmetry(sxz, sxz, szz, np.zeros_like(mask)))


# ------------------------------------------------------------------ the real run

def h5_of(folder):
    from liggghts_driver.runfolder import hdf5_path

    return hdf5_path(folder)


@pytest.fixture(scope="module")
def stored(contact_run):
    return read_analysis(h5_of(contact_run))


@pytest.mark.liggghts
def test_run_folder_contacts_are_ingested_next_to_the_trajectory(contact_run):
    run = load(h5_of(contact_run))
    dt = run.manifest["derived"]["timestep_s"]
    dumps = {"pair": read_contact_dump(contact_run / "contacts.dump", "pair"),
             "wall": read_contact_dump(contact_run / "wall_contacts.dump", "wall")}
    with h5py.File(h5_of(contact_run), "r") as f:
        for kind in ("pair", "wall"):
            g = f[f"contacts/{kind}"]
            np.testing.assert_array_equal(g["step"][:], run.step)
            np.testing.assert_allclose(g["time"][:], run.step * dt)
            assert g["time"].attrs["unit"] == "s"
    for k, step in enumerate(run.step):
        pd.testing.assert_frame_equal(run.contacts(k), dumps["pair"][int(step)])
        pd.testing.assert_frame_equal(run.contacts(k, "wall"), dumps["wall"][int(step)])


def _keep_frames(path, n):
    """Cut a text dump after its first n frames, as a run still going would have left it."""
    data = path.read_bytes()
    starts = [i for i in range(len(data)) if data.startswith(b"ITEM: TIMESTEP", i)]
    path.write_bytes(data[:starts[n]])


@pytest.mark.liggghts
def test_ingest_after_the_run_went_on_appends_the_new_contact_frames(contact_run, tmp_path):
    from liggghts_driver.flows.postprocess import ingest_folder

    folder = tmp_path / "run"
    shutil.copytree(contact_run, folder)
    (folder / h5_of(contact_run).name).rename(folder / h5_of(folder).name)
    names = ("strobe.dump", "contacts.dump", "wall_contacts.dump")
    for name in names:
        _keep_frames(folder / name, 2)
    h5 = ingest_folder(folder, rewrite=True)
    assert len(load(h5).contact_steps["pair"]) == 2
    for name in names:
        shutil.copy(contact_run / name, folder / name)
    ingest_folder(folder)
    fresh = ingest_folder(folder, out=tmp_path / "fresh.h5", rewrite=True)
    for kind in ("pair", "wall"):
        appended, whole = read_contacts_h5(h5, kind), read_contacts_h5(fresh, kind)
        assert list(appended) == list(whole) == list(load(fresh).step)
        for step in whole:
            pd.testing.assert_frame_equal(appended[step], whole[step])


@pytest.mark.liggghts
def test_a_changed_contact_dump_is_ingested_afresh(contact_run, tmp_path):
    from liggghts_driver.flows.postprocess import ingest_folder

    folder = tmp_path / "run"
    shutil.copytree(contact_run, folder)
    h5 = ingest_folder(folder, rewrite=True)
    path = folder / "wall_contacts.dump"
    frames = read_contact_dump(path, "wall")
    last = list(frames)[-1]
    # drop the last frame's last row (and fix its count): the stored frame no longer matches
    lines = path.read_text().splitlines()
    header = max(i for i, line in enumerate(lines) if line == "ITEM: NUMBER OF ENTRIES")
    lines[header + 1] = str(len(frames[last]) - 1)
    path.write_text("\n".join(lines[:-1]) + "\n")
    ingest_folder(folder)
    assert len(read_contacts_h5(h5, "wall", [last])[last]) == len(frames[last]) - 1


@pytest.mark.liggghts
def test_stress_fields_are_stored_per_frame_with_units(contact_run, stored):
    s = stored["stress"]
    n_frames = len(load(h5_of(contact_run)).step)
    shape = (n_frames, len(s["z"]), len(s["x"]))
    with h5py.File(h5_of(contact_run), "r") as f:
        g = f["analysis/stress"]
        for name, unit in (("sigma_xx", "Pa"), ("sigma_zz", "Pa"), ("sigma_xz", "Pa"), ("deviator", "Pa"),
                           ("density", "kg/m^3"), ("phi_mob", "deg")):
            assert g[name].shape == shape and g[name].attrs["unit"] == unit
        phi = g.attrs["phi_deg"]
        dense = g["density"][()] >= g.attrs["min_density_kg_m3"]
    assert phi == 24.0
    assert np.isnan(s["phi_mob"][~dense]).all() and np.isfinite(s["phi_mob"][dense]).mean() > 0.99
    np.testing.assert_array_equal(s["failure"].astype(bool), np.nan_to_num(s["phi_mob"], nan=-1) >= phi)
    # the cell size and kernel width default to half a diameter and one diameter
    d = 2 * np.median(load(h5_of(contact_run)).radius)
    assert s["x"][1] - s["x"][0] == pytest.approx(0.5 * d, rel=1e-6)
    assert stored["metrics"]["stress_width_m"] == pytest.approx(d, rel=1e-6)


@pytest.mark.liggghts
def test_bulldozer_contacts_carry_the_wall_force_within_2_percent(stored):
    m = stored["metrics"]
    assert m["wall_force_contacts_frames"] >= 2  # the pushed and the pulled-back extreme
    assert m["wall_force_contacts_rel_error"] < 0.02
    table = stored["stress"]["wall_force"]
    np.testing.assert_allclose(table["contacts_fx_N"], table["P_N"], rtol=0.02)


@pytest.mark.liggghts
def test_settled_pile_carries_its_weight_within_15_percent(stored):
    m = stored["metrics"]
    profile = stored["stress"]["overburden"]
    assert m["overburden_rows"] == len(profile) >= 4
    assert m["overburden_rel_error"] < 0.15
    assert m["overburden_bulk_rel_error"] < 0.15  # against rho_bulk g h with the measured surface
    np.testing.assert_allclose(profile["sigma_zz_Pa"], profile["bulk_weight_Pa"], rtol=0.15)
    assert np.all(np.diff(profile["sigma_zz_Pa"]) < 0)  # it grows with depth


@pytest.mark.liggghts
def test_stress_of_the_pile_at_rest_is_symmetric(stored):
    assert stored["metrics"]["stress_asymmetry_rest"] < 0.05
    asym = stored["stress"]["asymmetry"][0]
    assert np.abs(stored["stress"]["sigma_xz"][0]).mean() > np.abs(asym).mean()  # shear is resolved


@pytest.mark.liggghts
def test_pushed_pile_is_more_mobilised_than_at_rest(stored):
    phi = stored["stress"]["phi_mob"]
    assert np.nanmedian(phi[1]) > np.nanmedian(phi[0])
    assert stored["metrics"]["failure_fraction_pushed"] > 0
    # the failure region of the push reaches down to a plane through the wall's foot, rising
    # into the pile (measured here: 22 deg, beside a kinematic 16 and Coulomb's 26)
    assert 5 < stored["metrics"]["alpha_stress_pushed_deg"] < 60


@pytest.mark.liggghts
def test_stress_figures_are_written_with_the_others(contact_run, stored):
    from matplotlib.image import imread

    written = {p.split("/")[-1] for p in stored["metrics"]["figures"]}
    assert {"stress_maps.png", "force_chains.png", "flow.png"} <= written
    for name in ("stress_maps.png", "force_chains.png"):
        image = imread(contact_run / "figures" / name)
        assert image.shape[0] > 300 and image[..., :3].std() > 0.05  # drawn, not blank


@pytest.mark.liggghts
def test_vtk_contacts_part_is_the_force_network(contact_run, tmp_path):
    import pyvista as pv

    from analysis.views.vtk_export import export_vtk, iter_frame_files

    run = load(h5_of(contact_run))
    pvd = export_vtk(run, tmp_path)
    parts = [(t, p) for t, name, p in iter_frame_files(pvd) if name == "contacts"]
    assert len(parts) == run.n_frames
    k = 1
    lines = pv.read(parts[k][1])
    pairs, walls = run.contacts(k), run.contacts(k, "wall")
    assert lines.n_lines == len(pairs) + len(walls)
    kind = lines.cell_data["kind"]
    assert (kind == 0).sum() == len(pairs) and (kind == 1).sum() == len(walls)
    np.testing.assert_allclose(lines.cell_data["force_normal_N"][kind == 0],
                               np.linalg.norm(pairs[["fnx", "fny", "fnz"]].to_numpy(), axis=1), rtol=1e-12)
    np.testing.assert_allclose(lines.cell_data["force_N"][kind == 1][:, 0].sum(), walls["fx"].sum(), rtol=1e-12)
    # each pair line runs from grain i's centre to grain j's
    ends = lines.points[lines.lines.reshape(-1, 3)[:, 1:]][kind == 0]
    np.testing.assert_allclose(ends[:, 0], pairs[["x_i", "y_i", "z_i"]].to_numpy(), atol=1e-9)
    np.testing.assert_allclose(ends[:, 1], pairs[["x_j", "y_j", "z_j"]].to_numpy(), atol=1e-9)
    assert parts[k][0] == pytest.approx(run.time[k])


@pytest.mark.liggghts
def test_a_file_without_contacts_has_no_stress_stage(contact_run, tmp_path):
    from analysis.compute import analyze
    from analysis.io.ingest import ingest
    from liggghts_driver.runfolder import ingest_inputs

    inputs = ingest_inputs(contact_run)
    h5 = ingest(inputs["dump"], tmp_path / "plain.h5", force=inputs["force"],
                force_columns=inputs["force_columns"], manifest=inputs["manifest"])
    metrics = analyze(h5)
    assert "stress" not in read_analysis(h5)
    assert metrics["stress_frames"] is None and metrics["wall_force_contacts_rel_error"] is None
