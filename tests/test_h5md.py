"""H5MD files: layout read by MDAnalysis and h5py, appending, crash safety, loaders, CLI."""
from __future__ import annotations

import json
import shutil
import warnings

import h5py
import numpy as np
import pytest

from analysis import load
from analysis.io import dumps
from liggghts_driver import cli
from analysis.io.dumps import Frame
from analysis.io.h5md import H5MDWriter
from analysis.errors import IngestError
from analysis.io.ingest import read_force_series
from liggghts_driver.flows.postprocess import ingest_source as ingest
from test_dumps import STEPS, liggghts_run, make_frame, write_binary, write_text  # noqa: F401

MDAnalysis = pytest.importorskip("MDAnalysis")
from MDAnalysis.coordinates.H5MD import H5MDReader  # noqa: E402

DT = 1e-5
HALF = 100  # steps per half cycle
BOX_EDGES = np.array([0.3, 0.004, 0.2])  # of test_dumps.BOX
SCENE = {"name": "r", "bulldozer": {"period_s": 2 * HALF * DT, "amplitude_m": 0.01},
         "output": {"dump_columns": list(dumps.DEFAULT_COLUMNS)}}


def make_run(folder, n_frames=6, n=40, binary=True, seed=0, force_lines=None):
    """A run folder as the driver writes it, with synthetic frames at each half cycle."""
    folder.mkdir(parents=True, exist_ok=True)
    frames = [make_frame(k * HALF, n=n, seed=seed) for k in range(n_frames)]
    name = "strobe.bin" if binary else "strobe.dump"
    (write_binary if binary else write_text)(folder / name, frames)
    manifest = {"scene": SCENE, "status": "done",
                "derived": {"timestep_s": DT, "steps_per_half_cycle": HALF, "frames_per_cycle": 2,
                            "n_grains": n},
                "files": {"strobe": name, "wall_force": "wall_force.txt"}}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    steps = np.arange(0, n_frames * HALF, 10)
    lines = ["# Fix print output for fix forceout", "# step time_s wall_x_m P_N Fz_N"]
    lines += [f"{s} {s * DT:g} {0.005 * (1 - np.cos(np.pi * s / HALF)):g} {np.sin(s / 50):g} 0.5"
              for s in steps]
    (folder / "wall_force.txt").write_text("\n".join(force_lines or lines) + "\n")
    return frames


def sorted_positions(frames):
    out = []
    for f in frames:
        order = np.argsort(f.columns["id"])
        out.append(np.stack([f.columns[c][order] for c in "xyz"], axis=1))
    return np.array(out)


def trajectory_arrays(path):
    with h5py.File(path, "r") as f:
        t = f["particles/trajectory"]
        return {k: t[f"{k}/value"][()] for k in ("position", "velocity", "id", "species",
                                                   "radius")} | {"step": t["position/step"][()]}


# -------------------------------------------------------------------------------------------
# layout

def test_ingested_file_follows_h5md_with_h5py_alone(tmp_path):
    frames = make_run(tmp_path / "r")
    out = ingest(tmp_path / "r")
    assert out == tmp_path / "r" / "r.h5"
    with h5py.File(out, "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/author"].attrs["name"] and f["h5md/creator"].attrs["name"] == b"embankment"
        assert f["h5md/creator"].attrs["version"]
        t = f["particles/trajectory"]
        assert t["box"].attrs["dimension"] == 3
        assert [b.decode() for b in t["box"].attrs["boundary"]] == ["none"] * 3
        np.testing.assert_allclose(t["box/edges/value"][0], BOX_EDGES)
        for name in ("position", "velocity", "id", "species", "radius"):
            el = t[name]
            assert el["value"].shape[:2] == (6, 40)
            assert el["step"] == t["position/step"] and el["time"] == t["position/time"]
        assert t["position/value"].chunks == t["velocity/value"].chunks == (1, 40, 3)
        assert t["box/edges/step"] == t["position/step"]
        np.testing.assert_array_equal(t["position/step"][()], np.arange(6) * HALF)
        np.testing.assert_allclose(t["position/time"][()], np.arange(6) * HALF * DT)
        np.testing.assert_array_equal(t["position/value"][()], sorted_positions(frames))
        np.testing.assert_array_equal(t["id/value"][3], np.arange(1, 41))
        assert t["id/value"].compression == "gzip" and t["id/value"].dtype == np.int64
        assert t["velocity/value"].attrs["unit"] == "m s-1"
        assert t["position/value"].attrs["length_unit"] == "m"
        obs = f["observables"]
        assert obs["wall_force/value"].shape == (60, 2)
        assert obs["wall_force/value"].attrs["unit"] == "N"
        assert obs["wall_position/value"].shape == (60,)
        params = f["parameters"]
        assert json.loads(params["scene"].attrs["json"]) == SCENE
        assert json.loads(params["manifest"].attrs["json"])["files"]["strobe"] == "strobe.bin"
        assert params["scene/bulldozer"].attrs["amplitude_m"] == 0.01
        assert params.attrs["frames_per_cycle"] == 2 and params.attrs["timestep_s"] == DT


def test_mdanalysis_reads_the_file_without_unit_conversion(tmp_path):
    frames = make_run(tmp_path / "r")
    out = ingest(tmp_path / "r")
    reader = H5MDReader(str(out), convert_units=False)
    try:
        assert reader.n_frames == 6 and reader.n_atoms == 40
        expected = sorted_positions(frames)
        for ts in reader:
            np.testing.assert_allclose(ts.positions, expected[ts.frame], rtol=1e-6)
            assert ts.time == pytest.approx(ts.frame * HALF * DT)
            np.testing.assert_allclose(ts.dimensions[:3], BOX_EDGES, rtol=1e-6)
            assert ts.data["step"] == ts.frame * HALF
    finally:
        reader.close()
    u = MDAnalysis.Universe.empty(40, trajectory=False)
    u.load_new(str(out), format="H5MD", convert_units=False)
    assert len(u.trajectory) == 6
    u.trajectory.close()


# -------------------------------------------------------------------------------------------
# appending and crash safety

def test_ingesting_a_run_that_went_on_appends_its_new_frames(tmp_path, monkeypatch):
    full = make_run(tmp_path / "full", n_frames=8)
    make_run(tmp_path / "r", n_frames=8)
    raw = (tmp_path / "r" / "strobe.bin").read_bytes()
    (tmp_path / "r" / "strobe.bin").write_bytes(raw[:len(raw) * 5 // 8])  # 5 frames so far
    out = ingest(tmp_path / "r")
    assert len(trajectory_arrays(out)["step"]) == 5
    (tmp_path / "r" / "strobe.bin").write_bytes(raw)
    stored = trajectory_arrays(out)["position"].copy()
    calls = []
    real = dumps.iter_frames

    def spy(*args, **kwargs):
        calls.append(kwargs.get("start_step"))
        return real(*args, **kwargs)

    monkeypatch.setattr("analysis.io.ingest.iter_frames", spy)
    out = ingest(tmp_path / "r")
    assert calls == [4 * HALF]  # only the new frames were read
    got = trajectory_arrays(out)
    assert len(got["step"]) == 8
    np.testing.assert_array_equal(got["position"][:5], stored)
    fresh = trajectory_arrays(ingest(tmp_path / "full"))
    for key in fresh:
        np.testing.assert_array_equal(got[key], fresh[key], err_msg=key)
    np.testing.assert_array_equal(got["position"], sorted_positions(full))


def test_a_different_run_in_the_same_folder_is_written_afresh(tmp_path):
    make_run(tmp_path / "r", n_frames=4, seed=0)
    out = ingest(tmp_path / "r")
    new = make_run(tmp_path / "r", n_frames=6, seed=99)
    out = ingest(tmp_path / "r")
    np.testing.assert_array_equal(trajectory_arrays(out)["position"], sorted_positions(new))


def test_a_crash_while_writing_leaves_the_existing_file_untouched(tmp_path):
    make_run(tmp_path / "r")
    out = ingest(tmp_path / "r")
    before = out.read_bytes()
    with pytest.raises(RuntimeError):
        with H5MDWriter(out, append=True) as writer:
            writer.add_frame(make_frame(10_000, n=40))
            raise RuntimeError("killed")
    assert out.read_bytes() == before
    assert sorted(p.name for p in out.parent.iterdir()) == sorted(
        ["manifest.json", "r.h5", "strobe.bin", "wall_force.txt"])


def test_a_corrupt_dump_fails_without_leaving_a_file(tmp_path):
    frames = [make_frame(s) for s in (0, 1, 2)]
    write_text(tmp_path / "d.dump", frames)
    lines = (tmp_path / "d.dump").read_text().splitlines(keepends=True)
    del lines[12]
    (tmp_path / "d.dump").write_text("".join(lines))
    with pytest.raises(dumps.DumpFormatError):
        ingest(tmp_path / "d.dump")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.dump"]


def test_grains_missing_from_a_frame_are_nan_with_id_minus_one(tmp_path):
    first = make_frame(0, n=10, shuffle=False)
    keep = np.arange(10) != 4
    later = Frame(5, first.box, {k: v[keep] for k, v in first.columns.items()})
    with H5MDWriter(tmp_path / "m.h5", timestep_s=DT) as writer:
        writer.add_frame(first)
        writer.add_frame(later)
    got = trajectory_arrays(tmp_path / "m.h5")
    assert got["id"][1, 4] == -1 and np.isnan(got["position"][1, 4]).all()
    np.testing.assert_array_equal(got["position"][1, keep], got["position"][0, keep])
    run = load(tmp_path / "m.h5")
    assert len(run.frames) == 19


def scalar_pattern_frames(pattern, n=8):
    """One frame per letter: radius a, b or a with a NaN; type from the next letter on."""
    base = make_frame(0, n=n, shuffle=False)
    radius = {"a": base.columns["radius"], "b": base.columns["radius"] * 2,
              "n": np.where(np.arange(n) == 3, np.nan, base.columns["radius"])}
    frames = []
    for k, letter in enumerate(pattern):
        columns = dict(base.columns, radius=radius[letter].copy(),
                       type=np.full(n, 1 + (pattern[(k + 1) % len(pattern)] == "a")))
        frames.append(Frame(10 * k, base.box, columns))
    return frames


def test_per_grain_scalars_read_back_exactly_when_chunks_repeat_or_change(tmp_path,
                                                                          monkeypatch):
    # 3 frames per scalar chunk; rows constant over chunks, changing inside one and at its
    # edges, NaN rows repeated, a partly filled last chunk
    monkeypatch.setattr("analysis.io.h5md.SCALAR_CHUNK_BYTES", 3 * 8 * 8)
    frames = scalar_pattern_frames("aab" "bbb" "bbb" "abb" "bbb" "nnn" "nnb" "bb")
    with H5MDWriter(tmp_path / "s.h5", timestep_s=DT) as writer:
        for frame in frames:
            writer.add_frame(frame)
    got = trajectory_arrays(tmp_path / "s.h5")
    with h5py.File(tmp_path / "s.h5", "r") as f:
        assert f["particles/trajectory/radius/value"].chunks == (3, 8)
    np.testing.assert_array_equal(got["radius"], [f.columns["radius"] for f in frames])
    np.testing.assert_array_equal(got["species"], [f.columns["type"] for f in frames])
    np.testing.assert_array_equal(got["id"], np.tile(np.arange(1, 9), (len(frames), 1)))


def test_appending_into_a_partly_filled_scalar_chunk_gives_the_file_written_at_once(
        tmp_path, monkeypatch):
    monkeypatch.setattr("analysis.io.h5md.SCALAR_CHUNK_BYTES", 3 * 8 * 8)
    frames = scalar_pattern_frames("aab" "bbb" "b" "bb" "bbb" "aa")
    with H5MDWriter(tmp_path / "once.h5", timestep_s=DT) as writer:
        for frame in frames:
            writer.add_frame(frame)
    with H5MDWriter(tmp_path / "parts.h5", timestep_s=DT) as writer:
        for frame in frames[:7]:
            writer.add_frame(frame)
    with H5MDWriter(tmp_path / "parts.h5", append=True) as writer:
        for frame in frames[7:]:
            writer.add_frame(frame)
    once, parts = trajectory_arrays(tmp_path / "once.h5"), trajectory_arrays(tmp_path / "parts.h5")
    for key in once:
        np.testing.assert_array_equal(parts[key], once[key], err_msg=key)


def test_compressed_trajectory_reads_back_the_same(tmp_path):
    frames = [make_frame(s, n=30) for s in (0, 1)]
    write_binary(tmp_path / "d.bin", frames)
    out = ingest(tmp_path / "d.bin", tmp_path / "c.h5", compress_trajectory=True)
    with h5py.File(out, "r") as f:
        assert f["particles/trajectory/position/value"].compression == "gzip"
    np.testing.assert_array_equal(trajectory_arrays(out)["position"], sorted_positions(frames))


# -------------------------------------------------------------------------------------------
# loaders

def test_load_gives_arrays_a_long_table_and_the_force_series_with_phase(tmp_path):
    frames = make_run(tmp_path / "r")
    run = load(ingest(tmp_path / "r"))
    assert run.positions.shape == (6, 40, 3) and run.velocities.shape == (6, 40, 3)
    np.testing.assert_array_equal(run.positions, sorted_positions(frames))
    np.testing.assert_array_equal(run.ids, np.arange(1, 41))
    assert run.species.shape == run.radius.shape == (40,)
    np.testing.assert_array_equal(run.step, np.arange(6) * HALF)
    assert run.box.shape == (6, 3, 2)
    assert run.frames_per_cycle == 2 and run.steps_per_cycle == 2 * HALF
    np.testing.assert_allclose(run.phase, [0, np.pi] * 3)
    np.testing.assert_array_equal(run.cycle, [0, 0, 1, 1, 2, 2])
    table = run.frames
    assert list(table.columns) == ["frame", "step", "time", "id", "species", "x", "y", "z",
                                   "vx", "vy", "vz", "radius"]
    assert len(table) == 240
    row = table[(table.frame == 2) & (table.id == 7)].iloc[0]
    assert row.x == run.positions[2, 6, 0] and row.time == pytest.approx(2 * HALF * DT)
    force = run.force
    assert list(force.columns) == ["step", "time_s", "wall_x_m", "P_N", "Fz_N", "cycle", "phase"]
    at = force.set_index("step")
    assert at.loc[0, "phase"] == 0 and at.loc[HALF, "phase"] == pytest.approx(np.pi)
    assert at.loc[HALF, "wall_x_m"] == pytest.approx(0.01)  # pushed at phase pi
    assert at.loc[2 * HALF + 50, "cycle"] == 1
    assert run.scene == SCENE


def test_a_run_just_started_ingests_with_an_empty_force_series(tmp_path):
    make_run(tmp_path / "r", n_frames=1, force_lines=["# step time_s wall_x_m P_N Fz_N"])
    out = ingest(tmp_path / "r")
    run = load(out)
    assert run.n_frames == 1 and run.force.empty
    assert {"P_N", "wall_x_m", "phase"} <= set(run.force.columns)
    reader = H5MDReader(str(out), convert_units=False)  # an empty observable would stop it
    assert [ts.frame for ts in reader] == [0]
    reader.close()


def test_force_series_title_names_extra_columns_and_a_cut_last_line_is_dropped(tmp_path):
    path = tmp_path / "wall_force.txt"
    path.write_text("# step time_s wall_x_m P_N Fz_N lid_x_m lid_z_m\n"
                    "0 0 0 1.5 0.1 0.01 0.05\n10 1e-4 1e-5 1.6 0.2 0.01 0.05\n20 2e-4 2e")
    with pytest.warns(UserWarning, match="incomplete"):
        series = read_force_series(path)
    assert list(series.columns) == ["step", "time_s", "wall_x_m", "P_N", "Fz_N", "lid_x_m",
                                    "lid_z_m"]
    assert series["step"].tolist() == [0, 10] and series["step"].dtype == np.int64


# -------------------------------------------------------------------------------------------
# CLI

def test_cli_names_the_path_and_the_problem_on_bad_input(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    cases = {str(tmp_path / "missing"): "no such run folder or dump file",
             str(tmp_path / "empty"): "no manifest.json",
             str(tmp_path / "junk.dump"): "does not start with ITEM:"}
    (tmp_path / "junk.dump").write_text("not a dump\n")
    for source, message in cases.items():
        assert cli.main(["ingest", source]) != 0
        err = capsys.readouterr().err
        assert source in err and message in err, err


def test_a_manifest_that_names_no_dump_is_an_ingest_error(tmp_path):
    make_run(tmp_path / "r")
    manifest = json.loads((tmp_path / "r" / "manifest.json").read_text())
    del manifest["files"]["strobe"]
    (tmp_path / "r" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(IngestError, match=r"manifest.json: no files.strobe"):
        ingest(tmp_path / "r")


def test_cli_writes_the_file_given_by_out(tmp_path, capsys):
    make_run(tmp_path / "r", binary=False)
    target = tmp_path / "elsewhere.h5"
    assert cli.main(["ingest", str(tmp_path / "r"), "--out", str(target)]) == 0
    assert str(target) in capsys.readouterr().out
    assert load(target).n_frames == 6


# -------------------------------------------------------------------------------------------
# real LIGGGHTS output

@pytest.mark.liggghts
def test_real_run_round_trips_through_hdf5_text_and_binary_alike(liggghts_run, tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        from_text = ingest(liggghts_run / "full.dump", tmp_path / "text.h5", timestep_s=DT)
        from_bin = ingest(liggghts_run / "strobe.bin", tmp_path / "bin.h5", timestep_s=DT)
    text, binary = trajectory_arrays(from_text), trajectory_arrays(from_bin)
    np.testing.assert_array_equal(text["step"], STEPS)
    for key in ("id", "species", "step"):
        np.testing.assert_array_equal(text[key], binary[key])
    for key in ("position", "velocity", "radius"):
        np.testing.assert_allclose(text[key], binary[key], rtol=1e-10, atol=0)
    frames = list(dumps.iter_frames(liggghts_run / "strobe.bin"))
    np.testing.assert_array_equal(binary["position"][-1], frames[-1].vectors("x", "y", "z"))
    reader = H5MDReader(str(from_bin), convert_units=False)
    try:
        assert reader.n_frames == len(STEPS) and reader.n_atoms == 300
        np.testing.assert_allclose(reader[3].positions, binary["position"][3], rtol=1e-6)
        np.testing.assert_allclose(reader[3].dimensions[:3], [0.1, 0.01, 0.1], rtol=1e-6)
    finally:
        reader.close()
    series = read_force_series(liggghts_run / "series.txt")
    assert list(series.columns) == ["step", "time_s", "x1_m", "ke_J", "z1_m"]
    np.testing.assert_array_equal(series["step"], np.arange(100, 3001, 100))  # not step 0


@pytest.mark.liggghts
def test_real_run_folder_ingests_to_its_default_name(liggghts_run, tmp_path):
    folder = tmp_path / "settle"
    folder.mkdir()
    shutil.copy(liggghts_run / "strobe.bin", folder)
    manifest = {"scene": SCENE, "derived": {"timestep_s": DT, "frames_per_cycle": 2},
                "files": {"strobe": "strobe.bin"}}
    (folder / "manifest.json").write_text(json.dumps(manifest))
    run = load(ingest(folder))
    assert run.path == folder / "settle.h5"
    assert run.n_frames == len(STEPS) and run.n_grains == 300
    assert run.steps_per_cycle == 1000 and run.force.empty
    z = run.positions[:, :, 2]
    assert z[-1].mean() < z[0].mean()  # the grains settle
