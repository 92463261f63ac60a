"""Scenes rendered and run by the real LIGGGHTS: run folders, dumps, wall motion and force, failures."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from liggghts_driver.runfolder import DECK_FILE
from liggghts_driver.derived import derive
from liggghts_driver.errors import EmbankmentError, LiggghtsFailed, LiggghtsNotFound
from liggghts_driver.runner import Profile, execute, read_manifest, run_scene, write_input
from liggghts_driver.scene import Numerics, apply_overrides, scene_from_dict
from analysis.io.dumps import iter_frames as read_frames

pytestmark = pytest.mark.liggghts


def wall_series(run_dir):
    data = np.loadtxt(run_dir / "wall_force.txt", comments="#")
    return {"step": data[:, 0].astype(int), "wall_x": data[:, 2], "P": data[:, 3], "data": data}


def test_inplane_run_holds_every_grain_at_every_extreme(tiny_dict, tmp_path):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.cycles": 2}))
    d = derive(scene)
    m = run_scene(scene, tmp_path / "run", progress=False)
    run = tmp_path / "run"
    assert m["status"] == "done" and read_manifest(run)["status"] == "done"
    for f in ("in.deck", "log.liggghts", "strobe.dump", "wall_force.txt", "manifest.json", "fill.data"):
        assert (run / f).stat().st_size > 0, f
    assert m["liggghts_version"].startswith("Version LIGGGHTS-PUBLIC 3.8")
    assert m["particle_steps_per_s"] > 1e5 and m["wall_s"] > 0
    by_stage = m["liggghts_loop_s_by_stage"]   # where the loop time went: fill, settling, the cycles
    assert {"settle", "settle2", "cycles"} <= set(by_stage) and all(v > 0 for v in by_stage.values())
    assert sum(by_stage.values()) == pytest.approx(m["liggghts_loop_s"], abs=0.01)
    frames = list(read_frames(run / "strobe.dump"))
    assert [f.step for f in frames] == [k * d.steps_per_half_cycle for k in range(5)]
    ids0 = frames[0].columns["id"]
    assert len(ids0) == m["grains"] > 100
    for f in frames:
        np.testing.assert_array_equal(f.columns["id"], ids0)  # every grain, sorted by id
        np.testing.assert_array_equal(f.columns["y"], 0.0)  # the in-plane model holds y
    w = wall_series(run)
    extremes = w["step"] % d.steps_per_half_cycle == 0
    k = w["step"][extremes] // d.steps_per_half_cycle
    commanded = np.where(k % 2 == 1, scene.bulldozer.amplitude_m, 0.0)
    np.testing.assert_allclose(w["wall_x"][extremes], commanded, rtol=0, atol=1e-9)
    assert len(k) == 4  # sampled at every extreme after the start
    pushing = w["P"][extremes][k % 2 == 1]
    assert np.all(pushing > 0)
    pulled = w["P"][extremes][k % 2 == 0]
    assert np.all(pushing > pulled)  # passive (push) force above the active one


def test_plates_with_lid_stay_a_monolayer_under_a_resting_lid(tiny_dict, tmp_path):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"model.kind": "plates", "lid": {"mass_kg": 0.02}}))
    d = derive(scene)
    m = run_scene(scene, tmp_path / "run", progress=False)
    assert m["status"] == "done"
    frames = list(read_frames(tmp_path / "run" / "strobe.dump"))
    assert len(frames) == 3
    for f in frames:
        y, r = f.columns["y"], f.columns["radius"]
        overlap = np.abs(y) + r - d.plate_y_m
        assert overlap.max() < 0.05 * r.min()  # soft contacts with the plates, nothing through them
        assert np.ptp(y) > 0  # free across the gap, unlike the in-plane model
    w = wall_series(tmp_path / "run")
    lid_z = w["data"][:, 6]
    top = max(f.columns["z"].max() for f in frames)
    assert np.all(lid_z > 0.5 * scene.geometry.height_m) and np.all(lid_z < top + 2 * d.diameter_max_m)


def test_binary_dumps_are_written(tiny_dict, tmp_path):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"output.dump_format": "binary"}))
    m = run_scene(scene, tmp_path / "run", progress=False)
    assert m["files"]["strobe"] == "strobe.bin"
    frames = list(read_frames(tmp_path / "run" / "strobe.bin"))
    assert len(frames) == 3 and len(frames[-1].columns["id"]) == m["grains"]


def test_a_finished_run_is_not_run_again_unless_forced(tiny_dict, tmp_path):
    scene = scene_from_dict(tiny_dict)
    first = run_scene(scene, tmp_path / "run", progress=False)
    again = run_scene(scene, tmp_path / "run", progress=False)
    assert again["started"] == first["started"]
    other = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.amplitude_m": 0.004}))
    with pytest.raises(EmbankmentError, match="different scene"):
        run_scene(other, tmp_path / "run", progress=False)
    time.sleep(1.1)
    forced = run_scene(scene, tmp_path / "run", force=True, progress=False)
    assert forced["started"] != first["started"] and forced["status"] == "done"


def test_an_error_in_the_deck_is_quoted_and_the_log_kept(tiny_dict, tmp_path):
    scene = scene_from_dict(tiny_dict)
    run = tmp_path / "run"
    write_input(scene, run)
    with open(run / DECK_FILE, "a") as f:
        f.write("fix broken all no_such_style 1 2 3\n")
    with pytest.raises(LiggghtsFailed) as err:
        execute(run, progress=False)
    assert err.value.reason.startswith("ERROR") and "no_such_style" in err.value.reason.lower() or \
        "Invalid fix style" in err.value.reason
    assert err.value.returncode == 1
    assert err.value.log_path.exists() and str(err.value.log_path) in str(err.value)


def test_vanishing_atoms_with_a_far_too_large_timestep_fail_the_run(tiny_dict, tmp_path):
    scene = scene_from_dict(tiny_dict)
    # bypasses validation on purpose: the driver must still catch what LIGGGHTS does not
    scene = scene.replace(numerics=Numerics(timestep_s=2e-3, settle_s=0.15))
    assert derive(scene).rayleigh_fraction > 3
    with pytest.raises(LiggghtsFailed, match="(?i)lost"):
        run_scene(scene, tmp_path / "run", progress=False)
    m = read_manifest(tmp_path / "run")
    assert m["status"] == "failed" and "lost" in m["reason"].lower()


def test_a_killed_liggghts_is_reported_as_a_failure(tiny_dict, tmp_path):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.cycles": 20}))
    run = tmp_path / "run"

    def kill_when_running():
        for _ in range(300):
            pid_file = run / "liggghts.pid"
            if pid_file.exists() and (run / "screen.txt").exists() and "stage=settle2" in (run / "screen.txt").read_text():
                os.kill(int(pid_file.read_text()), signal.SIGKILL)
                return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_when_running)
    killer.start()
    with pytest.raises(LiggghtsFailed, match="killed by signal 9"):
        run_scene(scene, run, progress=False)
    killer.join()
    assert read_manifest(run)["status"] == "failed"


def test_ctrl_c_stops_liggghts_marks_the_run_and_a_rerun_finishes(tiny_dict, tmp_path):
    import tomllib  # noqa: F401  (the scene file below is TOML)

    data = apply_overrides(tiny_dict, {"bulldozer.cycles": 20})
    scene_file = tmp_path / "scene.toml"
    scene_file.write_text(_toml(data))
    run = tmp_path / "run"
    # SIGINT as a terminal gives it: a child inherits an ignored SIGINT, and an earlier test of this
    # pytest process may have left it ignored (the run then, rightly, ignores it too)
    proc = subprocess.Popen([sys.executable, "-m", "liggghts_driver.cli", "run", str(scene_file), "--out", str(run),
                             "--no-post"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    for _ in range(400):
        if (run / "liggghts.pid").exists() and "stage=cycles" in _read(run / "screen.txt"):
            break
        time.sleep(0.05)
    pid = int((run / "liggghts.pid").read_text())
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err
    assert read_manifest(run)["status"] == "interrupted"
    time.sleep(0.2)
    with pytest.raises(ProcessLookupError):
        os.kill(pid, 0)
    short = apply_overrides(tiny_dict, {"bulldozer.cycles": 1})
    scene_file.write_text(_toml(short))
    done = subprocess.run([sys.executable, "-m", "liggghts_driver.cli", "run", str(scene_file), "--out", str(run),
                           "--no-post"], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    m = read_manifest(run)
    assert m["status"] == "done" and m["previous_attempts"][-1]["status"] == "interrupted"


def test_missing_liggghts_says_how_to_install_it(tiny_dict, tmp_path):
    with pytest.raises(LiggghtsNotFound, match="apt-get install liggghts"):
        run_scene(scene_from_dict(tiny_dict), tmp_path / "run", profile=Profile(liggghts="no-such-liggghts"))
    assert not (tmp_path / "run" / "manifest.json").exists()


def _read(path):
    try:
        return path.read_text(errors="replace")
    except OSError:
        return ""


def _toml(data: dict) -> str:
    lines = [f'name = "{data["name"]}"']
    for table, values in data.items():
        if isinstance(values, dict):
            lines.append(f"[{table}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def commanded_wall_x(scene, t):
    """The wall position the move/mesh fix is given, from the coefficients in the deck."""
    from liggghts_driver.deck import motion_command

    words = motion_command(scene).split()
    n = int(words[words.index("order") + 1])
    amps = np.array(words[words.index("amplitude") + 1:][:n], float)
    periods = np.array(words[words.index("period") + 1:][:n], float)
    phase = 2 * np.pi * np.asarray(t)[:, None] / periods
    return (amps * (np.cos(phase) - 1)).sum(axis=1)


@pytest.mark.parametrize("overrides", [{"bulldozer.waveform": "triangle"}, {"numerics.np": 2}],
                         ids=["triangle-wave", "mpirun-np2"])
def test_wall_follows_the_commanded_motion_for_each_waveform_and_process_count(tiny_dict, tmp_path, overrides):
    scene = scene_from_dict(apply_overrides(tiny_dict, overrides))
    d = derive(scene)
    m = run_scene(scene, tmp_path / "run", progress=False)
    assert m["status"] == "done" and m["np"] == scene.numerics.np
    if scene.numerics.np > 1:
        assert m["command"].split()[1:3] == ["-np", "2"]
    w = wall_series(tmp_path / "run")
    # the mesh's reference point is reported half a step ahead of the printed step; the mesh is
    # integrated step by step, so it follows the command to a few 1e-9 m
    t = (w["step"] + 0.5) * d.timestep_s
    np.testing.assert_allclose(w["wall_x"], commanded_wall_x(scene, t), rtol=0, atol=1e-8)
    extremes = w["step"] % d.steps_per_half_cycle == 0
    k = w["step"][extremes] // d.steps_per_half_cycle
    np.testing.assert_allclose(commanded_wall_x(scene, k * scene.bulldozer.period_s / 2),
                               np.where(k % 2 == 1, scene.bulldozer.amplitude_m, 0.0), rtol=0, atol=1e-12)
    assert len(list(read_frames(tmp_path / "run" / "strobe.dump"))) == d.n_frames


def test_a_settled_packing_is_reused_by_a_run_with_another_stroke(tiny_dict, tmp_path):
    from liggghts_driver.runner import packing_key

    first_scene = scene_from_dict(tiny_dict)
    first = run_scene(first_scene, tmp_path / "a", progress=False)
    settled = tmp_path / "a" / "settled.data"
    assert settled.stat().st_size > 0
    other = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.amplitude_m": 0.003, "lid": {"mass_kg": 0.02}}))
    assert packing_key(other) == packing_key(first_scene)
    assert packing_key(scene_from_dict(apply_overrides(tiny_dict, {"model.seed": 9}))) != packing_key(first_scene)
    second = run_scene(other, tmp_path / "b", progress=False, packing=settled)
    assert second["status"] == "done" and second["grains"] == first["grains"]
    assert "stage=settle2" not in (tmp_path / "b" / "screen.txt").read_text()
    assert second["particle_steps"] < first["particle_steps"]
    assert "settle" not in second["liggghts_loop_s_by_stage"] and "settle" in first["liggghts_loop_s_by_stage"]
    f0 = next(iter(read_frames(tmp_path / "b" / "strobe.dump")))
    np.testing.assert_array_equal(np.sort(f0.columns["id"]), np.sort(next(iter(read_frames(tmp_path / "a" / "strobe.dump"))).columns["id"]))


def test_the_pile_can_start_at_a_given_slope(tiny_dict, tmp_path):
    from analysis.physics.surface import surface_profiles, surface_slope

    scene = scene_from_dict(apply_overrides(tiny_dict, {"geometry.initial_slope_deg": 20.0}))
    run_scene(scene, tmp_path / "run", progress=False)
    f0 = next(iter(read_frames(tmp_path / "run" / "strobe.dump")))
    D = scene.grains.diameter_m
    edges = np.arange(0, scene.geometry.length_m + D, D)
    h = surface_profiles(f0.vectors("x", "y", "z"), f0.columns["radius"], edges)
    fit = surface_slope(0.5 * (edges[1:] + edges[:-1]), h[None], np.zeros(1), (2 * D, 0.8 * scene.geometry.length_m))
    assert abs(fit["beta_deg"].iloc[0] - 20.0) < 4.0  # a grain-scale surface, settled after trimming
    assert abs(fit["h0_m"].iloc[0] - scene.geometry.height_m) < 2 * D


def test_an_error_line_whose_words_mislead_is_quoted_with_its_meaning():
    from liggghts_driver.runner import explained

    # this build's words for a grain that left the box: the same count twice
    lost = "ERROR: Lost atoms: original 2601 current 2601 (./src/thermo.cpp:445)"
    assert explained(lost).startswith(lost + ": a grain left the box")
    assert "[numerics] max_overlap" in explained(lost)
    assert "maxdelta" in explained(lost)   # the case a stiffer material does not hold, named by the log's column
    other = "ERROR: Unknown command: no_such_style (./src/input.cpp:255)"
    assert explained(other) == other
