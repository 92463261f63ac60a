"""Result files that accumulate: the record of each finished run under <root>/results/<study>/,
kept up to date with its run folder and read back without it; the reproduction's measurements
and figure data through JSON and back."""
from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from analysis.physics.convection import MeanField
from analysis.reports.records import figure_data, figure_record
from liggghts_driver.runfolder import write_manifest
from liggghts_driver.study import StudyError, load_study, records_table, study_records, summary_table, update_records
from liggghts_driver.study.results import record_path, strict_json
from tests.test_study import write_scene, write_study


@pytest.fixture
def study(tmp_path, tiny_dict):
    write_scene(tmp_path / "tiny.toml", tiny_dict)
    return load_study(write_study(tmp_path / "s.toml", grid={"bulldozer.amplitude_m": [0.003, 0.004, 0.005]}))


def _finish(folder, ended, metrics=None, **extra):
    folder.mkdir(parents=True, exist_ok=True)
    write_manifest(folder, {"status": "done", "scene": {"bulldozer": {"cycles": 3}}, "scene_sha256": "abc",
                            "ended": ended, "wall_s": 12.5, "np": 2, "grains": 150,
                            "particle_steps_per_s": 1e6, "provenance": {"git_commit": "f00"},
                            "hdf5": "run.h5", "file_sha256": {"run.h5": "beef"}, "screen_pid": 42,
                            "metrics": {"path": "/somewhere/run.h5", "beta_deg": 7.5, "D_xx": float("nan"),
                                        **(metrics or {})}, **extra})


def test_finished_runs_get_a_record_of_standard_json_and_the_others_none(study, tmp_path):
    root = tmp_path / "runs"
    done, failed, _ = (study.directory(root) / r.id for r in study.runs)
    _finish(done, "2026-12-16T10:00:00+00:00")
    failed.mkdir(parents=True)
    write_manifest(failed, {"status": "failed", "reason": "ERROR: lost atoms"})
    written = update_records(study, root)
    assert written == [record_path(study, study.runs[0].id, root)]
    assert written[0].parent == root / "results" / study.name
    rec = json.loads(written[0].read_text(), parse_constant=lambda c: pytest.fail(f"{c} in the file"))
    assert rec["overrides"] == {"bulldozer.amplitude_m": 0.003}
    assert rec["cost"] == {"wall_s": 12.5, "np": 2, "core_s": 25.0, "core_s_all_attempts": 25.0,
                           "particle_steps_per_s": 1e6, "grains": 150, "cycles": 3}
    assert rec["metrics"] == {"beta_deg": 7.5, "D_xx": None}  # no machine path, NaN as null
    assert rec["hdf5_sha256"] == "beef" and rec["provenance"] == {"git_commit": "f00"}
    assert "screen_pid" not in rec
    records, missing = study_records(study, root)
    assert list(records) == [study.runs[0].id] and missing == [r.id for r in study.runs[1:]]


def test_a_record_is_rewritten_only_when_its_run_changed_and_keeps_what_a_flow_measured(study, tmp_path):
    root = tmp_path / "runs"
    folder = study.directory(root) / study.runs[0].id
    _finish(folder, "2026-12-16T10:00:00+00:00")
    calls = []

    def measure(f):
        calls.append(f)
        return {"row": {"n_cycles": 3}}

    assert len(update_records(study, root, measure=measure)) == 1
    assert update_records(study, root, measure=measure) == [] and len(calls) == 1
    assert update_records(study, root) == []  # a record with measurements is current without measure
    # the run was extended: ended moves on, the record follows
    _finish(folder, "2026-12-16T11:00:00+00:00", metrics={"beta_deg": 9.0})
    update_records(study, root)
    rec = study_records(study, root)[0][study.runs[0].id]
    assert rec["metrics"]["beta_deg"] == 9.0 and "measured" not in rec
    update_records(study, root, measure=measure)
    assert len(calls) == 2
    # the same run analysed again (a new HDF5 file): measured again; an empty measurement is no measurement
    _finish(folder, "2026-12-16T11:00:00+00:00", metrics={"beta_deg": 9.0}, file_sha256={"run.h5": "cafe"})
    assert update_records(study, root, measure=lambda f: {}) and update_records(study, root, measure=measure)
    assert study_records(study, root)[0][study.runs[0].id]["hdf5_sha256"] == "cafe" and len(calls) == 3

    # the measure's code changed (its version): measured again, once
    def measure_v2(f):
        calls.append(f)
        return {"version": 2, "row": {"n_cycles": 3}}

    assert len(update_records(study, root, measure=measure_v2, version=2)) == 1
    assert update_records(study, root, measure=measure_v2, version=2) == [] and len(calls) == 4


def test_the_table_of_records_needs_no_run_folder(study, tmp_path):
    root = tmp_path / "runs"
    for k, r in enumerate(study.runs[:2]):
        _finish(study.directory(root) / r.id, f"2026-12-16T1{k}:00:00+00:00", metrics={"beta_deg": 5.0 + k})
    update_records(study, root)
    import shutil
    shutil.rmtree(study.directory(root))
    table = records_table(study, root)
    assert list(table["run_id"]) == [r.id for r in study.runs[:2]]
    assert list(table["bulldozer.amplitude_m"]) == [0.003, 0.004]
    assert list(table["metrics.beta_deg"]) == [5.0, 6.0] and list(table["core_s"]) == [25.0, 25.0]


def test_strict_json_turns_non_finite_numbers_into_null():
    assert strict_json({"a": [1.0, float("inf"), {"b": float("nan")}], "c": "x"}) == {"a": [1.0, None, {"b": None}], "c": "x"}


def test_a_study_may_not_be_named_results(tmp_path, tiny_dict):
    write_scene(tmp_path / "tiny.toml", tiny_dict)
    path = write_study(tmp_path / "s.toml")
    path.write_text('name = "results"\n' + path.read_text())
    with pytest.raises(StudyError, match="name = 'results': is reserved"):
        load_study(path)


def _field(nx, nz, rng):
    edges_x, edges_z = np.linspace(0, 0.1, nx + 1), np.linspace(0, 0.05, nz + 1)
    u, w = rng.normal(size=(nx, nz)) * 1e-4, rng.normal(size=(nx, nz)) * 1e-4
    u[0, 0] = np.nan
    return MeanField(edges_x, edges_z, u, w, np.abs(u) / 10, np.abs(w) / 10, rng.integers(0, 50, (nx, nz)).astype(float))


def test_figure_data_goes_through_json_and_back_to_1_um():
    rng = np.random.default_rng(3)
    positions = rng.uniform(0, 0.1, (40, 3))
    tracks = pd.DataFrame({"frame": [0, 1], "cycle": [0, 0], "phase_rad": [0.0, np.pi], "grain": [4, 4],
                           "x_m": [0.01, 0.0123456789], "y_m": [0.0, 0.0], "z_m": [0.02, 0.021]})

    class Res:
        pass

    res = Res()
    res.positions_last, res.radius, res.wall_x = positions, rng.uniform(0.0015, 0.0027, 40), np.array([0.0, 0.004])
    res.field, res.push, res.pull, res.tracks = _field(6, 4, rng), _field(6, 4, rng), None, tracks
    back = figure_data(json.loads(json.dumps(figure_record(res))))
    np.testing.assert_allclose(back.positions_last[:, [0, 2]], positions[:, [0, 2]], atol=5e-7)
    assert back.wall_x[-1] == 0.004 and back.pull is None
    np.testing.assert_allclose(back.field.u, res.field.u, atol=5e-10, equal_nan=True)
    assert np.isnan(back.field.u[0, 0]) and back.field.x_edges.tolist() == pytest.approx(res.field.x_edges.tolist())
    np.testing.assert_allclose(back.push.count, res.push.count)
    assert back.tracks["x_m"].tolist() == pytest.approx([0.01, 0.012346], abs=1e-9)


# ------------------------------------------------------------------ ids of an earlier version

def _earlier_id(run):
    """The id an earlier version gave the run: the hash covered every field, defaults included,
    of a scene that did not have the options added since (here: the initial slope's pivot)."""
    import hashlib

    d = run.scene.to_dict()
    del d["geometry"]["initial_slope_pivot"]
    return run.id.rsplit("-", 1)[0] + "-" + hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:10], d


def test_a_new_option_with_a_default_keeps_the_run_ids(study, tiny_dict, tmp_path):
    from liggghts_driver.scene import scene_from_dict

    scene = study.runs[0].scene
    assert scene.stated() == scene_from_dict(scene.stated()).stated()
    assert "initial_slope_pivot" not in scene.stated()["geometry"] and "numerics" in scene.stated()
    again = load_study(study.path)
    assert [r.id for r in again.runs] == [r.id for r in study.runs]


def test_folders_and_result_files_of_earlier_ids_are_adopted_once(study, tmp_path):
    from liggghts_driver.runfolder import read_manifest, run_lock
    from liggghts_driver.study.adopt import adopt_earlier_ids

    root = tmp_path / "runs"
    (old0, scene0), (old1, scene1), (old2, _) = (_earlier_id(r) for r in study.runs)
    for old, scene in ((old0, scene0), (old1, scene1)):
        folder = study.directory(root) / old
        folder.mkdir(parents=True)
        write_manifest(folder, {"status": "done", "scene": scene, "scene_sha256": "earlier", "ended": "t",
                                "hdf5": f"{old}.h5", "file_sha256": {f"{old}.h5": "beef"}})
        (folder / f"{old}.h5").write_bytes(b"h5")
    # a folder of the third run's prefix but another scene is not taken
    other = study.directory(root) / old2
    other.mkdir()
    write_manifest(other, {"status": "done", "scene": {**scene0, "name": "another"}, "scene_sha256": "x"})
    update_records(study, root)     # adopts, then records
    new0, new1 = (study.directory(root) / r.id for r in study.runs[:2])
    assert new0.is_dir() and not (study.directory(root) / old0).exists()
    m = read_manifest(new0)
    assert m["hdf5"] == f"{new0.name}.h5" and (new0 / m["hdf5"]).read_bytes() == b"h5"
    assert m["file_sha256"] == {f"{new0.name}.h5": "beef"} and m["scene_sha256"] != "earlier"
    assert other.is_dir() and not (study.directory(root) / study.runs[2].id).exists()
    assert sorted(p.stem for p in (root / "results" / study.name).glob("*.json")) == sorted(r.id for r in study.runs[:2])
    assert adopt_earlier_ids(study, root) == []
    # a result file of an earlier id is adopted too; a locked (running) folder is left alone
    rec = record_path(study, study.runs[0].id, root)
    data = json.loads(rec.read_text())
    rec.rename(rec.with_name(f"{old0}.json"))
    running = study.directory(root) / old1
    new1.rename(running)
    with run_lock(running):
        renamed = adopt_earlier_ids(study, root)
    assert renamed == [(f"{old0}.json", f"{study.runs[0].id}.json")]
    assert json.loads(rec.read_text())["run_id"] == study.runs[0].id == data["run_id"]
    assert running.is_dir() and not new1.exists()


def test_the_cost_of_all_attempts_counts_every_leg_and_the_last_attempt_alone_is_core_s(study, tmp_path):
    root = tmp_path / "runs"
    folder = study.directory(root) / study.runs[0].id
    _finish(folder, "2026-12-16T10:00:00+00:00", previous_attempts=[
        {"status": "interrupted", "wall_s": 30.0}, {"status": "done", "wall_s": 7.5, "extended_from_cycle": 2}])
    update_records(study, root)
    cost = study_records(study, root)[0][study.runs[0].id]["cost"]
    assert cost["core_s"] == 25.0 and cost["core_s_all_attempts"] == (12.5 + 30.0 + 7.5) * 2


def _recorded_study(tmp_path, tiny_dict, until_steady):
    from liggghts_driver.study.results import make_record, record_text
    from liggghts_driver.study.results import is_recorded

    if until_steady:
        tiny_dict["bulldozer"].update(cycles=10, until_steady=True, steady_window_cycles=3)
    write_scene(tmp_path / "tiny.toml", tiny_dict)
    study = load_study(write_study(tmp_path / "s.toml", grid={"bulldozer.amplitude_m": [0.003, 0.004]}))
    return study, make_record, record_text, is_recorded


def test_a_run_recorded_on_another_machine_is_not_run_again_without_its_folder(tmp_path, tiny_dict):
    from liggghts_driver.study import run_study

    study, make_record, record_text, is_recorded = _recorded_study(tmp_path, tiny_dict, until_steady=False)
    root = tmp_path / "runs"
    for run in study.runs:
        manifest = {"status": "done", "scene": run.scene.to_dict(), "scene_sha256": "elsewhere",
                    "ended": "t", "wall_s": 1.0, "np": 1}
        path = record_path(study, run.id, root)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(record_text(make_record(study, run, manifest)))
    assert all(is_recorded(r, study_records(study, root)[0][r.id]) for r in study.runs)
    result = run_study(study, root, progress=False)     # nothing to run: no cluster is started
    assert result.ran == () and set(result.skipped) == {r.id for r in study.runs}
    assert not any((study.directory(root) / r.id).exists() for r in study.runs)
    table = summary_table(study, root)   # the status of a study spread over machines
    assert list(table["status"]) == ["done", "done"] and table["reason"].str.contains("no run folder here").all()
    assert list(table["cycles_done"]) == [r.scene.bulldozer.cycles for r in study.runs]
    # a record of another scene (the other stroke's) does not stand for this run
    other = study_records(study, root)[0][study.runs[1].id]
    assert not is_recorded(study.runs[0], other)
    assert not is_recorded(study.runs[0], {**other, "status": "failed"}) and not is_recorded(study.runs[0], None)
    record_path(study, study.runs[1].id, root).unlink()
    assert list(summary_table(study, root)["status"]) == ["done", "pending"]


def test_an_until_steady_record_stands_for_its_run_when_it_stopped(tmp_path, tiny_dict):
    study, make_record, _, is_recorded = _recorded_study(tmp_path, tiny_dict, until_steady=True)
    run = study.runs[0]
    ran = run.scene.to_dict()
    ran["bulldozer"]["cycles"] = 4          # the recorded scene holds the cycles actually run

    def record(**steady):
        manifest = {"status": "done", "scene": ran, "scene_sha256": "legs", "ended": "t", "wall_s": 1.0}
        if steady:
            manifest["until_steady"] = steady
        return make_record(study, run, manifest)

    assert is_recorded(run, record(max_cycles=10, stopped="steady"))
    assert not is_recorded(run, record(max_cycles=10, stopped=None))        # between two legs
    assert not is_recorded(run, record(max_cycles=20, stopped="steady"))    # under another upper bound
    assert is_recorded(run, record())           # a record from before records kept until_steady: ended early
    ran["bulldozer"]["cycles"] = 10
    assert is_recorded(run, record())           # ...and one that ran to the upper bound is the same scene
    ran["bulldozer"]["cycles"] = 4
    assert not is_recorded(study.runs[1], record(max_cycles=10, stopped="steady"))   # another stroke


def test_a_selected_run_takes_no_folder_or_record_of_a_run_left_out_of_the_selection(tmp_path, tiny_dict):
    from liggghts_driver.study.adopt import adopt_earlier_ids, drop_superseded
    from liggghts_driver.study.results import make_record, record_text
    from liggghts_driver.study.spec import selected

    write_scene(tmp_path / "tiny.toml", tiny_dict)
    study = load_study(write_study(tmp_path / "s.toml", grid={"bulldozer.cycles": [3, 4]}))
    root = tmp_path / "runs"
    short, long_ = study.runs
    folder = study.directory(root) / short.id    # the 3-cycle run, finished: the 4-cycle one could extend it
    manifest = {"status": "done", "scene": short.scene.to_dict(), "scene_sha256": "x", "ended": "t", "wall_s": 1.0}
    folder.mkdir(parents=True)
    write_manifest(folder, manifest)
    rec = record_path(study, short.id, root)
    rec.parent.mkdir(parents=True)
    rec.write_text(record_text(make_record(study, short, manifest)))
    only = selected(study, ["bulldozer.cycles=4"])
    assert [r.id for r in only.runs] == [long_.id] and only.run_ids == {short.id, long_.id}
    assert adopt_earlier_ids(only, root) == [] and folder.is_dir()
    assert drop_superseded(only, [long_], root) == [] and rec.exists()
    # once the 3-cycle run is no run of the study, the 4-cycle one goes on from its folder
    (longer,) = load_study(write_study(tmp_path / "s.toml", grid={"bulldozer.cycles": [4]})).runs
    again = load_study(tmp_path / "s.toml")
    assert adopt_earlier_ids(again, root) == [(short.id, longer.id)]
    assert drop_superseded(again, [longer], root) == [rec]


def test_a_run_asking_for_an_earlier_stop_does_not_take_a_folder_forced_past_it(tmp_path, tiny_dict):
    from liggghts_driver.study.adopt import adopt_earlier_ids
    from liggghts_driver.study.results import is_extendable

    write_scene(tmp_path / "tiny.toml", tiny_dict)
    spec = {"bulldozer.cycles": [12], "bulldozer.until_steady": [True], "bulldozer.steady_window_cycles": [4]}
    (late,) = load_study(write_study(tmp_path / "s.toml", grid={**spec, "bulldozer.min_cycles": [9]})).runs
    root = tmp_path / "runs"
    # the run with its checks from cycle 9 on, steady there: 9 cycles done
    scene = late.scene.to_dict()
    scene["bulldozer"]["cycles"] = 9
    steady = {"stopped": "steady", "max_cycles": 12, "min_cycles": 9, "window_cycles": 4, "checks": []}
    manifest = {"status": "done", "scene": scene, "scene_sha256": "x", "ended": "t", "wall_s": 1.0,
                "until_steady": steady}
    folder = load_study(tmp_path / "s.toml").directory(root) / late.id
    folder.mkdir(parents=True)
    write_manifest(folder, manifest)
    # the same study without min_cycles checks from cycle 5 on and could have stopped there: the folder
    # that ran to 9 unchecked is not its run, so it is neither extended nor renamed to it
    (early,) = load_study(write_study(tmp_path / "s.toml", grid=spec)).runs
    assert not is_extendable(manifest, early.scene)
    assert adopt_earlier_ids(load_study(tmp_path / "s.toml"), root) == [] and folder.is_dir()
    assert not (folder.parent / early.id).exists()
    # a later first check than the folder's is on its way: the folder is extended, as before
    (later,) = load_study(write_study(tmp_path / "s.toml", grid={**spec, "bulldozer.min_cycles": [11]})).runs
    assert is_extendable(manifest, later.scene)
    assert adopt_earlier_ids(load_study(tmp_path / "s.toml"), root) == [(late.id, later.id)]
    # so is a folder that checked from the same cycle under another window only if the window agrees
    assert not is_extendable({**manifest, "until_steady": {**steady, "window_cycles": 6}}, later.scene)
