"""Long runs: checkpoints of the cyclic stage, resuming a killed run, extending a finished one."""
from __future__ import annotations

import dataclasses
import math
import os
import signal
import struct
import threading
import time

import numpy as np
import pytest

from analysis.io.dumps import iter_frames
from liggghts_driver import checkpoints as ck
from liggghts_driver.derived import derive
from liggghts_driver.errors import InvalidInput, LiggghtsFailed
from liggghts_driver.runfolder import checkpoint_file, read_manifest, write_manifest
from liggghts_driver.runner import run_scene
from liggghts_driver.scene import apply_overrides, scene_from_dict

# ---------------------------------------------------------------- without LIGGGHTS


def test_checkpoints_fall_every_few_cycles_at_the_pulled_back_extreme_and_at_the_end(tiny_dict):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.cycles": 12, "numerics.checkpoint_every_cycles": 5}))
    d = derive(scene)
    spc = 2 * d.steps_per_half_cycle
    assert ck.schedule(scene, d) == [5 * spc, 10 * spc, 12 * spc]


def test_the_deck_keeps_the_last_two_checkpoints(tiny_dict, tmp_path):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.cycles": 4, "numerics.checkpoint_every_cycles": 1}))
    d = derive(scene)
    ctx = ck.deck_context(scene, d, None, tmp_path)
    spc = 2 * d.steps_per_half_cycle
    assert [c["drop"] for c in ctx["checkpoints"]] == [None, None, checkpoint_file(spc), checkpoint_file(2 * spc)]


def _text_frame(step: int, n: int = 3) -> str:
    rows = "".join(f"{i + 1} 1 0.1 0 0.2\n" for i in range(n))
    return (f"ITEM: TIMESTEP\n{step}\nITEM: NUMBER OF ATOMS\n{n}\nITEM: BOX BOUNDS ff ff ff\n0 1\n0 1\n0 1\n"
            f"ITEM: ATOMS id type x y z\n{rows}")


def _binary_frame(step: int, n: int = 3, size_one: int = 5) -> bytes:
    head = struct.pack("<qqi6i6d", step, n, 0, *([0] * 6), *([0.0, 1.0] * 3))
    return head + struct.pack("<ii", size_one, 1) + struct.pack("<i", n * size_one) + bytes(8 * n * size_one)


def test_a_text_dump_is_cut_before_the_checkpoint_frame(tmp_path):
    path = tmp_path / "strobe.dump"
    path.write_text("".join(_text_frame(s) for s in (0, 10, 20, 30)) + "ITEM: TIMESTEP\n40\n")
    ck._truncate_dump(path, "text", 20)
    assert ck.frame_steps(path) == [0, 10]
    assert path.read_text() == "".join(_text_frame(s) for s in (0, 10))


def test_a_binary_dump_is_cut_before_the_checkpoint_frame_and_a_partial_frame_is_not_counted(tmp_path):
    path = tmp_path / "strobe.bin"
    whole = b"".join(_binary_frame(s) for s in (0, 10, 20))
    path.write_bytes(whole + _binary_frame(30)[:-8])
    assert ck.frame_steps(path, "binary") == [0, 10, 20]
    ck._truncate_dump(path, "binary", 20)
    assert path.read_bytes() == b"".join(_binary_frame(s) for s in (0, 10))


def test_the_force_series_keeps_the_checkpoint_sample_and_drops_a_half_written_line(tmp_path):
    path = tmp_path / "wall_force.txt"
    path.write_text("# step time_s\n5 0.1\n10 0.2\n15 0.3\n2")
    ck._truncate_force(path, 10)
    assert path.read_text() == "# step time_s\n5 0.1\n10 0.2\n"


# ---------------------------------------------------------------- with LIGGGHTS

KILL_AT_CYCLE = 2


def _wall(run):
    data = np.loadtxt(run / "wall_force.txt", comments="#")
    return data[:, 0].astype(int), data


def _kill_after_checkpoint(run, step):
    """SIGKILL LIGGGHTS once the checkpoint of `step` is in place (the run goes on meanwhile)."""
    def watch():
        for _ in range(6000):
            pid_file = run / "liggghts.pid"
            if (run / checkpoint_file(step)).exists() and pid_file.exists():
                try:
                    os.kill(int(pid_file.read_text()), signal.SIGKILL)
                except (ProcessLookupError, ValueError):
                    pass
                return
            time.sleep(0.01)
    t = threading.Thread(target=watch)
    t.start()
    return t


RESUMED = {
    "inplane, text dumps and contacts": {"output.contacts": True},
    "plates with a lid, binary dump": {"model.kind": "plates", "lid": {"mass_kg": 0.02}, "output.dump_format": "binary"},
    "cylinders": {"model.kind": "cylinders"},
}


@pytest.mark.liggghts
@pytest.mark.parametrize("overrides", RESUMED.values(), ids=RESUMED.keys())
def test_a_killed_run_resumes_from_its_last_checkpoint_as_if_uninterrupted(tiny_dict, tmp_path, overrides):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.cycles": 5, "numerics.checkpoint_every_cycles": 1,
                                                        **overrides}))
    d = derive(scene)
    spc = 2 * d.steps_per_half_cycle
    whole = run_scene(scene, tmp_path / "whole", progress=False)
    run = tmp_path / "killed"
    killer = _kill_after_checkpoint(run, KILL_AT_CYCLE * spc)
    with pytest.raises(LiggghtsFailed, match="killed by signal 9"):
        run_scene(scene, run, progress=False)
    killer.join()
    last = max(ck.kept(run)) // spc
    assert KILL_AT_CYCLE <= last < scene.bulldozer.cycles

    m = run_scene(scene, run, progress=False)
    assert m["status"] == "done" and m["resumed_from_cycle"] == last
    assert m["previous_attempts"][-1]["status"] == "failed"
    assert m["grains"] == whole["grains"]
    assert m["checkpoints"]["kept_cycles"] == [scene.bulldozer.cycles - 1, scene.bulldozer.cycles]
    strobe = m["files"]["strobe"]
    frames = list(iter_frames(run / strobe))
    reference = list(iter_frames(tmp_path / "whole" / strobe))
    assert [f.step for f in frames] == [f.step for f in reference] == list(range(0, d.cycle_steps + 1, spc // 2))
    for f in frames:
        assert len(f.columns["id"]) == whole["grains"]
    resume_step = last * spc
    np.testing.assert_array_equal(frames[2 * last].columns["x"], reference[2 * last].columns["x"])  # the checkpoint

    steps, data = _wall(run)
    ref_steps, ref = _wall(tmp_path / "whole")
    np.testing.assert_array_equal(steps, ref_steps)  # no sample missing or repeated
    extremes = steps % d.steps_per_half_cycle == 0
    k = steps[extremes] // d.steps_per_half_cycle
    np.testing.assert_allclose(data[extremes, 2], np.where(k % 2 == 1, scene.bulldozer.amplitude_m, 0.0), atol=1e-9)
    np.testing.assert_array_equal(data[steps <= resume_step], ref[ref_steps <= resume_step])
    # the cycles after the resume: the push force as the uninterrupted run's, within its run-to-run spread (~16%)
    after = (steps > resume_step) & extremes & (steps // d.steps_per_half_cycle % 2 == 1)
    assert np.mean(data[after, 3]) == pytest.approx(np.mean(ref[after, 3]), rel=0.3)
    if scene.lid is not None:  # the lid's body goes on where it was: no jump at the resume
        z = data[:, 6]
        assert np.max(np.abs(np.diff(z))) < 0.2 * scene.grains.diameter_m


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    from tests.conftest import TINY

    scene = scene_from_dict(apply_overrides(TINY, {"bulldozer.cycles": 2}))
    run = tmp_path_factory.mktemp("extend") / "run"
    run_scene(scene, run, progress=False)
    return scene, run


@pytest.mark.liggghts
def test_a_finished_run_is_extended_to_more_cycles_and_post_processed_again(finished, tmp_path):
    import shutil

    from liggghts_driver.flows.postprocess import after_run

    scene, first = finished
    run = tmp_path / "run"
    shutil.copytree(first, run)
    # an until-steady run's checks so far go on with it (and survive an interruption of the next leg)
    checks = {"max_cycles": 10, "checks": [{"cycles": 2, "steady": False}], "stopped": None}
    write_manifest(run, {**read_manifest(run), "until_steady": checks})
    before = list(iter_frames(run / "strobe.dump"))
    longer = scene.replace(bulldozer=dataclasses.replace(scene.bulldozer, cycles=4))
    d = derive(longer)
    m = run_scene(longer, run, progress=False, after=after_run)
    assert m["status"] == "done" and m["extended_from_cycle"] == 2 and m["scene"]["bulldozer"]["cycles"] == 4
    assert m["until_steady"] == checks
    assert m["previous_attempts"][-1]["status"] == "done"
    frames = list(iter_frames(run / "strobe.dump"))
    assert [f.step for f in frames] == list(range(0, d.cycle_steps + 1, d.steps_per_half_cycle))
    for a, b in zip(before, frames):
        np.testing.assert_array_equal(a.columns["x"], b.columns["x"])
    steps, data = _wall(run)
    np.testing.assert_array_equal(steps, np.arange(1, len(steps) + 1) * d.steps_per_force_sample)
    extremes = steps % d.steps_per_half_cycle == 0
    k = steps[extremes] // d.steps_per_half_cycle
    np.testing.assert_allclose(data[extremes, 2], np.where(k % 2 == 1, scene.bulldozer.amplitude_m, 0.0), atol=1e-9)
    assert m["metrics"] and "post_error" not in m
    from analysis import load

    assert load(run / m["hdf5"]).positions.shape[0] == len(frames) == 9  # the HDF5 file ingested again
    again = run_scene(longer, run, progress=False, after=after_run)
    assert again["ended"] == m["ended"]  # done: nothing runs again


@pytest.mark.liggghts
def test_extending_refuses_fewer_cycles_or_another_scene(finished):
    scene, run = finished
    fewer = scene.replace(bulldozer=dataclasses.replace(scene.bulldozer, cycles=1))
    with pytest.raises(InvalidInput, match="cannot shorten"):
        run_scene(fewer, run, progress=False)
    other = scene.replace(bulldozer=dataclasses.replace(scene.bulldozer, cycles=3, amplitude_m=0.004))
    from liggghts_driver.errors import EmbankmentError

    with pytest.raises(EmbankmentError, match="different scene"):
        run_scene(other, run, progress=False)
    # the finished run's record stays, with the last refusal; asked for what it holds, the refusal goes
    m = read_manifest(run)
    assert m["status"] == "done" and "different scene" in m["refused"]["reason"]
    again = run_scene(scene, run, progress=False)
    assert "refused" not in again and "refused" not in read_manifest(run)


@pytest.mark.parametrize("status, checkpoint_cycle, match, other", [
    # an extension to 6 cycles interrupted after its checkpoint at cycle 5; asked now for 4
    ("interrupted", 5, r"checkpoint at cycle 5: \[bulldozer\] cycles = 4 cannot shorten it "
                       r"\(resume it with at least 6 cycles, or --from-scratch", {}),
    # a checkpoint at cycle 2 whose dumps and force series are missing (removed, or never flushed)
    ("failed", 2, r"unfinished run whose checkpoints \(at cycle 2\) its dumps and force series do not reach"
                  r".*--from-scratch discards it", {}),
    # checkpoints written for another stroke
    ("interrupted", 2, r"unfinished run of a different scene, with checkpoints.*--from-scratch discards it",
     {"bulldozer.amplitude_m": 0.004}),
])
def test_an_unfinished_run_that_cannot_go_on_is_refused_not_started_again(tiny_dict, tmp_path, status,
                                                                           checkpoint_cycle, match, other):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.cycles": 4}))
    d = derive(scene)
    old = {"status": status, "scene": scene_from_dict(apply_overrides(scene.to_dict(), other)).to_dict()}
    (tmp_path / f"checkpoint.{checkpoint_cycle * d.cycle_steps // 4}.restart").write_bytes(b"x")
    with pytest.raises(InvalidInput, match=match):
        ck.plan_run(scene, d, tmp_path, old)
    assert ck.plan_run(scene, d, tmp_path, old, from_scratch=True).mode == "fresh"
    assert ck.plan_run(scene, d, tmp_path / "empty", old).mode == "fresh"  # killed before its first checkpoint


def test_a_refused_run_keeps_the_earlier_manifest_and_records_why_it_did_not_start(tiny_dict, tmp_path):
    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.cycles": 4}))
    earlier = {"status": "interrupted", "reason": "stopped", "scene": scene.to_dict(), "wall_s": 12.0}
    write_manifest(tmp_path, earlier)
    checkpoint = tmp_path / f"checkpoint.{5 * derive(scene).cycle_steps // 4}.restart"  # beyond the 4 cycles asked
    checkpoint.write_bytes(b"x")
    with pytest.raises(InvalidInput, match="cannot shorten it") as refusal:
        run_scene(scene, tmp_path, progress=False)
    m = read_manifest(tmp_path)
    assert {k: m[k] for k in earlier} == earlier and checkpoint.read_bytes() == b"x"
    assert m["refused"]["reason"] == str(refusal.value) and m["refused"]["at"]


@pytest.mark.liggghts
def test_from_scratch_starts_an_unfinished_run_again_from_the_fill(finished, tmp_path):
    import shutil

    scene, first = finished
    run = tmp_path / "run"
    shutil.copytree(first, run)
    m = read_manifest(run)
    m["status"] = "failed"
    m["until_steady"] = {"max_cycles": 10, "checks": [{"cycles": 2, "steady": False}], "stopped": None}
    write_manifest(run, m)
    longer = scene.replace(bulldozer=dataclasses.replace(scene.bulldozer, cycles=3))
    fresh = run_scene(longer, run, progress=False, from_scratch=True)
    assert fresh["resumed_from_cycle"] is None and "stage=settle2" in (run / "screen.txt").read_text()
    assert "until_steady" not in fresh  # started again: its earlier checks are of another run



@pytest.mark.liggghts
def test_a_study_run_refuses_an_unfinished_run_that_cannot_go_on_and_from_scratch_starts_it_again(tiny_dict, tmp_path):
    import subprocess
    import sys

    from liggghts_driver.study import load_study
    from tests.test_study import write_scene, write_study

    write_scene(tmp_path / "tiny.toml", tiny_dict)
    study = load_study(write_study(tmp_path / "s.toml", cluster={"workers": 1}, grid={"bulldozer.cycles": [2]}))
    (r,) = study.runs
    folder = study.directory(tmp_path / "runs") / r.id
    folder.mkdir(parents=True)
    # a failed attempt that left a checkpoint at cycle 1 and none of its dumps
    write_manifest(folder, {"status": "failed", "scene": r.scene.to_dict()})
    checkpoint = folder / f"checkpoint.{derive(r.scene).cycle_steps // 2}.restart"
    checkpoint.write_bytes(b"x")
    cli = [sys.executable, "-m", "liggghts_driver.cli", "study", "run", str(study.path), "--runs", str(tmp_path / "runs"),
           "--no-post"]
    refused = subprocess.run(cli, capture_output=True, text=True, cwd=tmp_path)
    assert refused.returncode == 1 and read_manifest(folder)["status"] == "failed"
    assert f"{r.id} failed: " in refused.stdout and "--from-scratch discards it" in refused.stdout
    assert checkpoint.read_bytes() == b"x"   # nothing discarded
    # the earlier attempt's status stays, and the summary says why this one did not start
    assert "--from-scratch discards it" in read_manifest(folder)["refused"]["reason"]
    status = subprocess.run([sys.executable, "-m", "liggghts_driver.cli", "study", "status", str(study.path), "--runs",
                             str(tmp_path / "runs")], capture_output=True, text=True, cwd=tmp_path)
    assert f"{r.id} not started again: " in status.stdout and "--from-scratch discards it" in status.stdout
    again = subprocess.run(cli + ["--from-scratch"], capture_output=True, text=True, cwd=tmp_path)
    assert again.returncode == 0, again.stderr
    m = read_manifest(folder)
    assert m["status"] == "done" and m["resumed_from_cycle"] is None and m["scene"]["bulldozer"]["cycles"] == 2
    assert "refused" not in m   # a new attempt's manifest


# ---------------------------------------------------------------- the stiffness from the overlap budget

def _without_modulus(tiny_dict, overrides=None):
    data = apply_overrides(tiny_dict, overrides or {})
    del data["material"]["youngs_modulus_pa"]
    return scene_from_dict(data)


def test_the_derived_modulus_is_the_softest_whose_predicted_overlap_meets_the_budget(tiny_dict):
    from liggghts_driver.derived import predicted_overlap

    for budget in (0.005, 0.01, 0.02):
        scene = _without_modulus(tiny_dict, {"numerics.max_overlap": budget})
        d = derive(scene)
        assert d.youngs_modulus_source == "overlap budget"
        assert d.predicted_max_overlap_rel <= budget
        # rounded up to two significant digits: one step softer exceeds the budget
        step = 10 ** (math.floor(math.log10(d.youngs_modulus_pa)) - 1)
        assert predicted_overlap(scene, d.youngs_modulus_pa - step) / scene.grains.diameter_m > budget


def test_a_deeper_pile_needs_a_stiffer_material_and_a_given_modulus_is_kept(tiny_dict):
    shallow = derive(_without_modulus(tiny_dict))
    deep = derive(_without_modulus(tiny_dict, {"geometry.height_m": 0.12, "geometry.length_m": 0.12}))
    assert deep.youngs_modulus_pa > 2 * shallow.youngs_modulus_pa
    given = derive(scene_from_dict(tiny_dict))
    assert given.youngs_modulus_pa == tiny_dict["material"]["youngs_modulus_pa"]
    assert given.youngs_modulus_source == "scene"


PILES = {  # a stroke large enough for the passive state (see derived.largest_contact_force)
    "shallow": {"bulldozer.amplitude_m": 0.01, "bulldozer.cycles": 3},
    "deep": {"geometry.height_m": 0.12, "geometry.length_m": 0.12, "bulldozer.amplitude_m": 0.02,
             "bulldozer.period_s": 0.75, "bulldozer.cycles": 2, "numerics.settle_s": 0.25},
}


@pytest.mark.liggghts
@pytest.mark.parametrize("overrides", PILES.values(), ids=PILES.keys())
def test_the_measured_overlap_of_the_derived_modulus_is_within_a_factor_2_of_the_prediction(tiny_dict, tmp_path,
                                                                                            overrides):
    scene = _without_modulus(tiny_dict, overrides)
    m = run_scene(scene, tmp_path / "run", progress=False)
    o = m["overlap_cycles"]
    assert o["youngs_modulus_source"] == "overlap budget" and o["youngs_modulus_pa"] == derive(scene).youngs_modulus_pa
    assert f"youngsModulus peratomtype {o['youngs_modulus_pa']:.10g}" in (tmp_path / "run" / "in.deck").read_text()
    assert 0.5 <= o["measured_rel"] / o["predicted_rel"] <= 2


# ---------------------------------------------------------------- until steady

def test_one_run_is_steady_when_settled_and_noisy_and_not_while_it_rises():
    import pandas as pd

    from analysis.physics.transient import run_steady

    cycles = np.arange(0, 20)
    verdicts = {"settled": [], "rising": []}
    for seed in range(40):
        noise = np.random.default_rng(seed).normal(0, 0.5, len(cycles))
        verdicts["settled"].append(run_steady(pd.Series(10 - 8 * np.exp(-cycles / 1.5) + noise, index=cycles), 8,
                                              band_sd=2)["steady"])
        verdicts["rising"].append(run_steady(pd.Series(0.5 * cycles + noise, index=cycles), 8, band_sd=2)["steady"])
    assert np.mean(verdicts["settled"]) >= 0.75
    assert not any(verdicts["rising"])
    flat = pd.Series(10 + np.random.default_rng(1).normal(0, 0.5, len(cycles)), index=cycles)
    assert run_steady(flat, 8, band_sd=2)["window"] == (12, 19)
    # a creep below the tolerance counts as steady; without the tolerance a noiseless creep does not
    creep = pd.Series(0.01 * cycles + 1e-4 * np.sin(cycles), index=cycles)
    assert run_steady(creep, 8, tolerance=1.0)["steady"]
    assert not run_steady(creep, 8)["steady"]


def test_until_steady_keys_are_checked(tiny_dict):
    from liggghts_driver.errors import SceneError

    with pytest.raises(SceneError, match="applies with until_steady = true only"):
        scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.steady_window_cycles": 5}))
    with pytest.raises(SceneError, match="must exceed steady_window_cycles"):
        scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.until_steady": True, "bulldozer.cycles": 6}))
    with pytest.raises(SceneError, match=r"\[bulldozer\] min_cycles.*applies with until_steady = true only"):
        scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.min_cycles": 5}))
    with pytest.raises(SceneError, match=r"\[bulldozer\] min_cycles.*12.*must not exceed cycles \(10\)"):
        scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.until_steady": True, "bulldozer.cycles": 10,
                                                    "bulldozer.min_cycles": 12}))


def test_the_first_steady_check_waits_for_min_cycles(tiny_dict):
    from liggghts_driver.flows.steady import _legs

    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.until_steady": True, "bulldozer.cycles": 30,
                                                        "bulldozer.steady_check_cycles": 5}))
    assert _legs(scene, 0) == [7, 12, 17, 22, 27, 30]          # a window of 6 and one more, then every 5
    later = scene.replace(bulldozer=dataclasses.replace(scene.bulldozer, min_cycles=21))
    assert _legs(later, 0) == [21, 26, 30] and _legs(later, 7) == [21, 26, 30]


STEADY_CASES = {  # both with the tiny pile's seed: the wall barely moves the grains, or it reshapes the pile
    "a 0.5 mm stroke, steady from the start": ({"bulldozer.amplitude_m": 0.0005}, True),
    "a 3 mm stroke, the slope and the force still rising": ({"bulldozer.amplitude_m": 0.003}, False),
}


@pytest.mark.liggghts
@pytest.mark.parametrize("overrides, steady", STEADY_CASES.values(), ids=STEADY_CASES.keys())
def test_until_steady_stops_a_steady_run_and_not_one_still_changing(tiny_dict, tmp_path, overrides, steady):
    from liggghts_driver.flows.steady import run_until_steady

    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.cycles": 8, "bulldozer.until_steady": True,
                                                        "bulldozer.steady_check_cycles": 4, **overrides}))
    m = run_until_steady(scene, tmp_path / "run", progress=False, after=None)
    u = m["until_steady"]
    assert [c["cycles"] for c in u["checks"]] == ([7] if steady else [7, 8])  # first check: a window of 6 and one more
    ran = m["scene"]["bulldozer"]["cycles"]
    assert len(list(iter_frames(tmp_path / "run" / "strobe.dump"))) == 2 * ran + 1
    if steady:
        assert u["stopped"] == "steady" and ran == 7 < scene.bulldozer.cycles and u["window"] == [2, 7]
    else:
        assert u["stopped"] == "upper bound" and ran == 8 and not any(c["steady"] for c in u["checks"])
        assert m["extended_from_cycle"] == 7


# ---------------------------------------------------------------- a running run's progress

@pytest.mark.liggghts
def test_a_running_runs_cycles_done_and_eta_come_from_its_screen_output(finished, tmp_path):
    from datetime import datetime, timezone

    from liggghts_driver.study.running import run_progress

    _, first = finished
    m = read_manifest(first)
    spc = 2 * m["derived"]["steps_per_half_cycle"]
    lines = (first / "screen.txt").read_text().splitlines()
    cycles_at = lines.index(next(line for line in lines if "EMBANKMENT stage=cycles" in line))
    thermo = [i for i, line in enumerate(lines) if i > cycles_at and line.split()[:1] == [str(spc * 3 // 2)]]
    (tmp_path / "screen.txt").write_text("\n".join(lines[: thermo[0] + 1]) + "\n")  # killed at 1.5 cycles
    now = datetime.now(timezone.utc).timestamp()
    running = {**m, "status": "running", "started": datetime.fromtimestamp(now - 100, timezone.utc).isoformat()}
    p = run_progress(tmp_path, running, now=now)
    assert p["cycles_done"] == 1.5
    settle = 2 * m["derived"]["settle_steps"]
    done = settle + spc * 3 // 2
    assert p["eta_s"] == pytest.approx(100 * (m["derived"]["cycle_steps"] - spc * 3 // 2) / done, rel=0.02)


# ---------------------------------------------------------------- a study whose worker is lost

@pytest.mark.liggghts
def test_a_study_run_whose_worker_is_lost_resumes_from_its_checkpoint(tiny_dict, tmp_path):
    from liggghts_driver.study import load_study, run_study
    from tests.test_study import write_scene, write_study

    write_scene(tmp_path / "tiny.toml", tiny_dict)
    study = load_study(write_study(tmp_path / "s.toml", cluster={"workers": 1},
                                   grid={"bulldozer.cycles": [6], "numerics.checkpoint_every_cycles": [2]}))
    scene = study.runs[0].scene
    run = study.directory(tmp_path / "runs") / study.runs[0].id
    d = derive(scene)
    seen = {}

    def kill_the_worker_after_a_checkpoint():
        for _ in range(3000):
            m = read_manifest(run) if (run / "manifest.json").exists() else None
            if m and (run / checkpoint_file(2 * 2 * d.steps_per_half_cycle)).exists():
                seen["cycle"] = max(ck.kept(run)) // (2 * d.steps_per_half_cycle)
                os.kill(m["driver_pid"], signal.SIGKILL)
                return
            time.sleep(0.02)

    killer = threading.Thread(target=kill_the_worker_after_a_checkpoint)
    killer.start()
    result = run_study(study, tmp_path / "runs", progress=False)
    killer.join()
    assert seen, "the run reached no checkpoint"
    m = read_manifest(run)
    assert list(result.table["status"]) == ["done"]
    # its worker died with it: the attempt, left `running`, is recorded as interrupted
    assert m["previous_attempts"][-1]["status"] == "interrupted"
    assert m["resumed_from_cycle"] is not None and m["resumed_from_cycle"] >= 2
    assert [f.step for f in iter_frames(run / "strobe.dump")] == list(range(0, d.cycle_steps + 1, d.steps_per_half_cycle))


@pytest.mark.liggghts
def test_a_study_runs_an_until_steady_scene_until_steady_and_then_skips_it(tiny_dict, tmp_path):
    from liggghts_driver.flows.steady import run_as_asked
    from liggghts_driver.study import load_study, run_study
    from tests.test_study import write_scene, write_study

    write_scene(tmp_path / "tiny.toml", apply_overrides(tiny_dict, {"bulldozer.amplitude_m": 0.0005}))
    study = load_study(write_study(tmp_path / "s.toml", cluster={"workers": 1},
                                   grid={"bulldozer.cycles": [8], "bulldozer.until_steady": [True],
                                         "bulldozer.steady_check_cycles": [4]}))
    result = run_study(study, tmp_path / "runs", progress=False, runner=run_as_asked)
    run = study.directory(tmp_path / "runs") / study.runs[0].id
    m = read_manifest(run)
    assert list(result.table["status"]) == ["done"] and m["until_steady"]["stopped"] == "steady"
    assert m["scene"]["bulldozer"]["cycles"] == 7 and "metrics" not in m
    again = run_study(study, tmp_path / "runs", progress=False, runner=run_as_asked)
    assert again.ran == () and again.skipped == (study.runs[0].id,)


@pytest.mark.liggghts
def test_a_study_asking_a_stopped_run_for_a_later_window_extends_its_folder(tiny_dict, tmp_path):
    from liggghts_driver.flows.steady import run_as_asked
    from liggghts_driver.study import load_study, run_study, update_records
    from tests.test_study import write_scene, write_study

    write_scene(tmp_path / "tiny.toml", apply_overrides(tiny_dict, {"bulldozer.amplitude_m": 0.0005}))
    grid = {"bulldozer.cycles": [12], "bulldozer.until_steady": [True], "bulldozer.steady_check_cycles": [4]}
    root = tmp_path / "runs"
    study = load_study(write_study(tmp_path / "s.toml", cluster={"workers": 1}, grid=grid))
    run_study(study, root, progress=False, runner=run_as_asked)
    update_records(study, root)
    first = study.directory(root) / study.runs[0].id
    assert read_manifest(first)["scene"]["bulldozer"]["cycles"] == 7      # steady at its first check
    longer = load_study(write_study(tmp_path / "s.toml", cluster={"workers": 1},
                                    grid={**grid, "bulldozer.cycles": [11], "bulldozer.min_cycles": [11]}))
    run = longer.directory(root) / longer.runs[0].id
    assert run != first
    update_records(longer, root)      # the folder is taken for the longer run, but not recorded as it
    assert run.is_dir() and not first.exists() and not (root / "results" / longer.name / f"{run.name}.json").exists()
    result = run_study(longer, root, progress=False, runner=run_as_asked)
    m = read_manifest(run)
    assert result.ran == (longer.runs[0].id,)
    assert m["extended_from_cycle"] == 7 and m["scene"]["bulldozer"]["cycles"] == 11
    assert [c["cycles"] for c in m["until_steady"]["checks"]] == [7, 11] and m["until_steady"]["min_cycles"] == 11
    assert len(list(iter_frames(run / "strobe.dump"))) == 2 * 11 + 1
    update_records(longer, root)      # its record supersedes the shorter run's
    assert sorted(p.stem for p in (root / "results" / longer.name).glob("*.json")) == [run.name]
    assert run_study(longer, root, progress=False, runner=run_as_asked).ran == ()


def test_a_binary_dump_left_in_two_parts_is_joined_in_order(tmp_path, tiny_dict):
    from liggghts_driver.runfolder import resume_head

    scene = scene_from_dict(apply_overrides(tiny_dict, {"output.dump_format": "binary"}))
    head, tail = tmp_path / resume_head("strobe.bin"), tmp_path / "strobe.bin"
    head.write_bytes(b"".join(_binary_frame(s) for s in (0, 10)))
    tail.write_bytes(b"".join(_binary_frame(s) for s in (20, 30)))
    ck.join_heads(tmp_path, scene)
    assert not head.exists() and ck.frame_steps(tail, "binary") == [0, 10, 20, 30]
