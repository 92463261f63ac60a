"""Contact dumps: the reader, the HDF5 layout, and what LIGGGHTS 3.8 writes on a real tiny run."""
from __future__ import annotations

import copy

import h5py
import numpy as np
import pandas as pd
import pytest

from tests.conftest import TINY as CONFTEST_TINY

from analysis.io.contacts import (
    PAIR_COLUMNS,
    PAIR_TABLE_COLUMNS,
    WALL_COLUMNS,
    ContactDumpError,
    iter_contact_dump,
    read_contact_dump,
    read_contacts_h5,
    write_contacts_h5,
)


def _write_dump(path, frames: dict[int, np.ndarray], ncol: int, name: str = "c_contacts") -> None:
    """A `dump local` text file laid out as LIGGGHTS writes it."""
    lines = []
    for step, rows in frames.items():
        lines += ["ITEM: TIMESTEP", str(step), "ITEM: NUMBER OF ENTRIES", str(len(rows)),
                  "ITEM: BOX BOUNDS ff ff ff", "-0.011 0.1055", "-0.0055 0.0055", "-0.0055 0.167",
                  "ITEM: ENTRIES " + " ".join(f"{name}[{k}]" for k in range(1, ncol + 1)) + " "]
        lines += [" ".join(f"{v:g}" for v in row) + " " for row in rows]
    path.write_text("\n".join(lines) + "\n")


def _pair_rows(rng, n: int) -> np.ndarray:
    rows = rng.uniform(0, 0.05, (n, len(PAIR_COLUMNS)))
    rows[:, PAIR_COLUMNS.index("id_i")] = rng.integers(1, 100, n)
    rows[:, PAIR_COLUMNS.index("id_j")] = rng.integers(100, 200, n)
    rows[:, PAIR_COLUMNS.index("periodic")] = 0
    return rows


def test_pair_dump_frames_come_out_by_step_with_named_columns(tmp_path):
    rng = np.random.default_rng(2)
    rows = {0: _pair_rows(rng, 5), 500: _pair_rows(rng, 0), 1000: _pair_rows(rng, 3)}
    _write_dump(tmp_path / "contacts.dump", rows, len(PAIR_COLUMNS))
    frames = read_contact_dump(tmp_path / "contacts.dump", "pair")
    assert list(frames) == [0, 500, 1000]
    assert [len(t) for t in frames.values()] == [5, 0, 3]
    t = frames[1000]
    assert tuple(t.columns) == PAIR_TABLE_COLUMNS
    assert t["id_j"].dtype == np.int64
    np.testing.assert_allclose(t["fz"], rows[1000][:, PAIR_COLUMNS.index("fz")], rtol=1e-5)
    np.testing.assert_array_equal(t["id_i"], rows[1000][:, PAIR_COLUMNS.index("id_i")])


def test_a_dump_with_other_columns_is_refused_naming_the_step(tmp_path):
    rng = np.random.default_rng(2)
    _write_dump(tmp_path / "c.dump", {700: _pair_rows(rng, 2)[:, :10]}, 10)
    with pytest.raises(ContactDumpError, match="step 700 has 10 columns"):
        read_contact_dump(tmp_path / "c.dump", "pair")


def test_a_truncated_frame_is_refused(tmp_path):
    rng = np.random.default_rng(2)
    _write_dump(tmp_path / "c.dump", {0: _pair_rows(rng, 4)}, len(PAIR_COLUMNS))
    text = (tmp_path / "c.dump").read_text()
    (tmp_path / "c.dump").write_text(text[: len(text) - 40])
    with pytest.raises(ContactDumpError, match="incomplete"):
        list(iter_contact_dump(tmp_path / "c.dump", "pair"))


def test_an_unknown_kind_is_refused(tmp_path):
    with pytest.raises(ContactDumpError, match="'floor'"):
        read_contact_dump(tmp_path / "c.dump", "floor")


def test_hdf5_round_trip_keeps_tables_steps_and_times(tmp_path):
    rng = np.random.default_rng(4)
    _write_dump(tmp_path / "w.dump", {0: rng.uniform(0, 1, (3, 19)), 90: rng.uniform(0, 1, (0, 19)),
                                      180: rng.uniform(0, 1, (2, 19))}, len(WALL_COLUMNS), "c_wallcontacts")
    frames = read_contact_dump(tmp_path / "w.dump", "wall")
    path = tmp_path / "run.h5"
    with h5py.File(path, "w") as f:
        write_contacts_h5(f, "wall", frames, timestep_s=1e-4)
    back = read_contacts_h5(path, "wall")
    assert list(back) == [0, 90, 180]
    for step in frames:
        pd.testing.assert_frame_equal(back[step], frames[step])
    with h5py.File(path, "r") as f:
        g = f["contacts/wall"]
        np.testing.assert_allclose(g["time"][:], [0.0, 0.009, 0.018])
        np.testing.assert_array_equal(g["count"][:], [3, 0, 2])
        assert g["frames/000002"].attrs["step"] == 180
        assert list(g.attrs["columns"]) == list(WALL_COLUMNS)
    assert list(read_contacts_h5(path, "wall", steps=[90])) == [90]
    with pytest.raises(ContactDumpError, match=r"\[45\]"):
        read_contacts_h5(path, "wall", steps=[45])
    with pytest.raises(ContactDumpError, match="/contacts/pair"):
        read_contacts_h5(path, "pair")


# ---------------------------------------------------------------- a real run
TINY = {**copy.deepcopy(CONFTEST_TINY), "name": "contacts-tiny", "output": {"contacts": True}}


@pytest.mark.parametrize("on", [True, False])
def test_the_deck_dumps_contacts_at_the_strobe_steps_only_when_asked(on):
    from liggghts_driver.deck import render_deck
    from liggghts_driver.runfolder import CONTACTS_FILE, WALL_CONTACTS_FILE
    from liggghts_driver.scene import scene_from_dict

    scene = copy.deepcopy(TINY)
    scene["output"]["contacts"] = on
    deck = render_deck(scene_from_dict(scene))
    lines = [line.split() for line in deck.splitlines()]
    dumps = {words[1]: words for words in lines if words[:1] == ["dump"] and "local" in words}
    if not on:
        assert dumps == {} and "wall/gran/local" not in deck
        return
    assert dumps["contacts"][3:6] == ["local", "${nhalf}", CONTACTS_FILE]
    assert dumps["wallcontacts"][3:6] == ["local", "${nhalf}", WALL_CONTACTS_FILE]
    assert len(dumps["contacts"]) - 6 == len(PAIR_COLUMNS)
    assert len(dumps["wallcontacts"]) - 6 == len(WALL_COLUMNS)


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    from liggghts_driver.runner import run_scene
    from liggghts_driver.scene import scene_from_dict

    out = tmp_path_factory.mktemp("contacts-run")
    manifest = run_scene(scene_from_dict(copy.deepcopy(TINY)), out)
    assert manifest["status"] == "done", manifest
    return out


@pytest.mark.liggghts
def test_contact_dumps_are_written_at_the_strobe_steps(tiny_run):
    from analysis.io.dumps import iter_frames

    strobe = [f.step for f in iter_frames(tiny_run / "strobe.dump")]
    assert list(read_contact_dump(tiny_run / "contacts.dump", "pair")) == strobe
    assert list(read_contact_dump(tiny_run / "wall_contacts.dump", "wall")) == strobe


@pytest.mark.liggghts
def test_pair_force_is_the_force_on_grain_i_and_splits_along_the_line_of_centres(tiny_run):
    for t in read_contact_dump(tiny_run / "contacts.dump", "pair").values():
        branch = t[["x_i", "y_i", "z_i"]].to_numpy() - t[["x_j", "y_j", "z_j"]].to_numpy()
        f = t[["fx", "fy", "fz"]].to_numpy()
        fn = t[["fnx", "fny", "fnz"]].to_numpy()
        # repulsive contacts push i away from j: the normal force points along r_i - r_j
        assert np.mean(np.einsum("ij,ij->i", fn, branch) > 0) > 0.99
        # values carry 6 significant digits (%g)
        np.testing.assert_allclose(fn + t[["ftx", "fty", "ftz"]].to_numpy(), f, rtol=2e-5, atol=1e-6 * np.abs(f).max())
        # the contact point lies between the centres
        lam = np.einsum("ij,ij->i", t[["x_i", "y_i", "z_i"]].to_numpy() - t[["cx", "cy", "cz"]].to_numpy(), branch) \
            / np.einsum("ij,ij->i", branch, branch)
        assert lam.min() > 0.3 and lam.max() < 0.7
        assert (t["overlap_m"] > 0).all() and (t["overlap_m"] < 0.05 * np.linalg.norm(branch, axis=1)).all()


@pytest.mark.liggghts
def test_bulldozer_contact_forces_sum_to_the_stress_module_push(tiny_run):
    force = np.loadtxt(tiny_run / "wall_force.txt", comments="#")
    walls = read_contact_dump(tiny_run / "wall_contacts.dump", "wall")
    checked = 0
    for step, t in walls.items():
        row = force[force[:, 0] == step]
        if len(row) == 0:
            continue  # step 0 is not sampled: the stress module counts its first sample twice
        wall_x, push = row[0, 2], row[0, 3]
        assert t["fx"].sum() == pytest.approx(push, rel=0.02)
        # contact points lie on the wall, grain centres in front of it; all on mesh 0
        np.testing.assert_allclose(t["cx"], wall_x, atol=1e-6)
        assert (t["x"] > wall_x).all() and (t["mesh"] == 0).all()
        checked += 1
    assert checked >= 2


@pytest.mark.liggghts
def test_writing_contacts_leaves_the_run_unchanged(tiny_run, tmp_path):
    from liggghts_driver.runner import run_scene
    from liggghts_driver.scene import scene_from_dict

    plain = copy.deepcopy(TINY)
    plain["output"]["contacts"] = False
    out = tmp_path / "plain"
    assert run_scene(scene_from_dict(plain), out)["status"] == "done"
    assert not (out / "contacts.dump").exists()
    assert (out / "strobe.dump").read_bytes() == (tiny_run / "strobe.dump").read_bytes()
    assert (out / "wall_force.txt").read_bytes() == (tiny_run / "wall_force.txt").read_bytes()


def test_contacts_are_refused_for_cylinders():
    from liggghts_driver.errors import SceneError
    from liggghts_driver.scene import scene_from_dict

    scene = copy.deepcopy(TINY)
    scene["model"] = {"kind": "cylinders", "seed": 3}
    with pytest.raises(SceneError, match=r"\[output\] contacts"):
        scene_from_dict(scene)
    scene["output"]["contacts"] = "yes"
    with pytest.raises(SceneError, match="must be true or false"):
        scene_from_dict(scene)
