"""Studies: expansion and validation of study files, real runs on a LocalCluster and on SLURM,
failures, the packing cache, interrupts and lost workers, and the summary table."""
from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest

from liggghts_driver.runfolder import CHECKPOINT_GLOB, PID_FILE
from liggghts_driver.runner import read_manifest, scene_hash
from liggghts_driver.scene import Numerics, apply_overrides, scene_from_dict
from liggghts_driver.study import ClusterSpec, StudyError, load_study, run_study, summary_table, write_summary

ROOT = Path(__file__).resolve().parents[1]


def fake_after(directory, manifest):
    """Post-processing stand-in: metrics from the manifest, so the summary has metrics columns."""
    return {"metrics": {"grains_seen": manifest["grains"], "stroke_mm": manifest["scene"]["bulldozer"]["amplitude_m"] * 1e3}}


def lose_the_worker_once(scene, directory, *, progress=None, after=None, packing=None, profile=None):
    """`run_scene` stand-in whose first attempt kills its worker, after writing a checkpoint of
    cycle 1 when the scene's seed is 3 (none for seed 5); the next attempt, or any of seed 7, is done."""
    from liggghts_driver.derived import derive
    from liggghts_driver.runfolder import checkpoint_file, write_manifest

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    old = read_manifest(directory)
    if old and old.get("status") == "done":  # as run_scene: a done folder is returned as it is
        return old
    if scene.model.seed != 7 and not (directory / "attempted").exists():
        (directory / "attempted").touch()
        if scene.model.seed == 3:
            (directory / checkpoint_file(2 * derive(scene).steps_per_half_cycle)).touch()
        write_manifest(directory, {"status": "running", "scene": scene.to_dict(), "started": time.time()})
        os.kill(os.getpid(), signal.SIGKILL)
    manifest = {"status": "done", "scene": scene.to_dict(), "previous": read_manifest(directory)}
    write_manifest(directory, manifest)
    return manifest


def done_under_the_folder_lock(scene, directory, **kwargs):
    """`run_scene` stand-in: takes the run folder's lock (RunFolderBusy if held) and is done."""
    from liggghts_driver.runfolder import run_lock

    with run_lock(directory):
        return {"status": "done"}


def toml_value(v) -> str:
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    return json.dumps(v)


def write_scene(path: Path, data: dict) -> Path:
    lines = [f'name = "{data["name"]}"']
    for table, values in data.items():
        if isinstance(values, dict):
            lines.append(f"[{table}]")
            lines += [f"{k} = {toml_value(v)}" for k, v in values.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_study(path: Path, grid: dict | None = None, runs: list | None = None, cluster: dict | None = None,
                base: str = "tiny.toml") -> Path:
    lines = [f'base = "{base}"']
    if grid:
        lines.append("[grid]")
        lines += [f'"{k}" = {toml_value(v)}' for k, v in grid.items()]
    for r in runs or []:
        lines.append("[[runs]]")
        lines += [f'"{k}" = {toml_value(v)}' for k, v in r.items()]
    if cluster:
        lines.append("[cluster]")
        lines += [f"{k} = {toml_value(v)}" for k, v in cluster.items()]
    path.write_text("\n".join(lines) + "\n")
    return path


@pytest.fixture
def study_dir(tmp_path, tiny_dict):
    write_scene(tmp_path / "tiny.toml", tiny_dict)
    return tmp_path


# ------------------------------------------------------------------------------- study files

def test_grid_and_runs_expand_to_their_product_with_stable_readable_ids(study_dir):
    path = write_study(study_dir / "s.toml", grid={"bulldozer.amplitude_m": [0.003, 0.004]},
                       runs=[{"material.wall_friction_deg": 0.0}, {"material.wall_friction_deg": 20.0, "model.seed": 7}])
    study = load_study(path)
    assert study.name == "s" and len(study.runs) == 4
    assert [r.overrides for r in study.runs][1] == {"material.wall_friction_deg": 0.0, "bulldozer.amplitude_m": 0.004}
    first = study.runs[0]
    assert first.id.startswith("wall_friction_deg=0_amplitude_m=0.003-")
    assert first.id.endswith(scene_hash(first.scene)[:10])
    assert first.scene.bulldozer.amplitude_m == 0.003 and first.scene.material.wall_friction_deg == 0.0
    assert [r.id for r in load_study(path).runs] == [r.id for r in study.runs]  # stable across loads
    assert len({r.id for r in study.runs}) == 4


def test_runs_that_resolve_to_the_same_scene_run_once(study_dir, tiny_dict):
    same = tiny_dict["bulldozer"]["amplitude_m"]
    study = load_study(write_study(study_dir / "s.toml", runs=[{}, {"bulldozer.amplitude_m": same}]))
    assert len(study.runs) == 1 and study.runs[0].id.startswith("base-")
    assert len(study.duplicates) == 1


def test_a_bad_combination_is_reported_with_its_id_overrides_and_rule_before_anything_runs(study_dir):
    path = write_study(study_dir / "s.toml", grid={"bulldozer.amplitude_m": [0.003, 0.045]})
    with pytest.raises(StudyError) as err:
        load_study(path)
    (run_id, overrides, key, value, rule), = err.value.problems
    assert overrides == {"bulldozer.amplitude_m": 0.045} and run_id.startswith("amplitude_m=0.045-")
    assert key == "[bulldozer] amplitude_m" and "at most the pile height" in rule
    assert run_id in str(err.value) and "nothing was run" in str(err.value)
    cli = subprocess.run([sys.executable, "-m", "liggghts_driver.cli", "study", "run", str(path),
                          "--runs", str(study_dir / "runs")], capture_output=True, text=True, timeout=60)
    assert cli.returncode == 2 and run_id in cli.stderr and "at most the pile height" in cli.stderr
    assert not (study_dir / "runs").exists()


@pytest.mark.parametrize("text, key", [
    ('base = "tiny.toml"\n[grid]\n"bulldozer.amplitude_m" = 0.003\n', "grid.bulldozer.amplitude_m"),
    ('base = "tiny.toml"\n[grid]\n"model.seed" = [3]\n[[runs]]\n"model.seed" = 5\n', "runs[0].model.seed"),
    ('base = "nowhere.toml"\n', "base"),
    ('base = "tiny.toml"\n[cluster]\nkind = "kubernetes"\n', "cluster.kind"),
    ('base = "tiny.toml"\n[cluster]\nwalltime = "2 hours"\n', "cluster.walltime"),
    ('base = "tiny.toml"\ngrids = {}\n', "grids"),
    ('base = "tiny.toml"\n[grid]\n"bulldozer.amplitud_m" = [0.003]\n', "[bulldozer] amplitud_m"),
    ('base = "tiny.toml"\nreport = "docs/out.txt"\n', "report"),
], ids=["grid-not-a-list", "key-in-grid-and-runs", "missing-base", "cluster-kind", "walltime", "unknown-table",
        "unknown-scene-key", "report-not-markdown"])
def test_study_file_mistakes_are_named(study_dir, text, key):
    (study_dir / "s.toml").write_text(text)
    with pytest.raises(StudyError) as err:
        load_study(study_dir / "s.toml")
    assert key in [p[2] for p in err.value.problems]


def test_cluster_np_sets_every_run_and_the_example_studies_load(study_dir):
    study = load_study(write_study(study_dir / "s.toml", grid={"model.seed": [3, 5]},
                                   cluster={"np": 2, "workers": 3, "memory": "1GB"}))
    assert {r.scene.numerics.np for r in study.runs} == {2} and study.cluster.workers == 3
    for path in sorted((ROOT / "runs" / "studies").glob("*.toml")):
        assert load_study(path).runs


def test_a_local_schedule_starts_no_more_mpi_ranks_than_the_cores_free_and_starves_no_large_run(study_dir):
    from liggghts_driver.study.schedule import _Schedule

    runs = load_study(write_study(study_dir / "s.toml", grid={"model.seed": [1, 2]},
                                  runs=[{"numerics.np": 1}, {"numerics.np": 2}])).runs
    assert [r.scene.numerics.np for r in runs] == [1, 1, 2, 2]

    def names(popped):
        return [(r.scene.numerics.np, r.scene.model.seed) for r, _ in popped]

    sched = _Schedule(runs, {}, reuse_packing=False)
    assert names(sched.pop_ready(2)) == [(1, 1), (1, 2)]       # two one-rank runs fill 2 cores
    assert names(sched.pop_ready(1, busy=True)) == []           # a 2-rank run waits for both
    assert names(sched.pop_ready(2, busy=False)) == [(2, 1)]
    assert names(sched.pop_ready(0, busy=True)) == []
    sched = _Schedule(runs[2:], {}, reuse_packing=False)
    assert names(sched.pop_ready(1, busy=False)) == [(2, 1)]   # larger than the machine: alone
    assert names(_Schedule(runs, {}, reuse_packing=False).pop_ready(None)) == [(1, 1), (1, 2), (2, 1), (2, 2)]


def test_grid_first_order_runs_every_setting_of_a_seed_before_the_next_seed_with_the_same_ids(study_dir):
    kw = dict(grid={"model.seed": [1, 2]}, runs=[{"bulldozer.amplitude_m": 0.003}, {"bulldozer.amplitude_m": 0.004}])
    runs_first = load_study(write_study(study_dir / "a.toml", **kw)).runs
    path = write_study(study_dir / "b.toml", **kw)
    path.write_text('order = "grid-first"\n' + path.read_text())
    grid_first = load_study(path).runs
    assert [(r.scene.model.seed, r.scene.bulldozer.amplitude_m) for r in grid_first] == [
        (1, 0.003), (1, 0.004), (2, 0.003), (2, 0.004)]
    assert sorted(r.id for r in grid_first) == sorted(r.id for r in runs_first)
    path.write_text(path.read_text().replace("grid-first", "by-seed"))
    with pytest.raises(StudyError) as err:
        load_study(path)
    assert "order" in [p[2] for p in err.value.problems]


def test_batch_workers_retire_before_their_walltime_unless_it_is_too_short_to():
    from liggghts_driver.study.cluster import worker_lifetime_s

    assert worker_lifetime_s(3600) == 3600 - 180 and worker_lifetime_s(4 * 3600) == 4 * 3600 - 720
    assert worker_lifetime_s(180) == 60
    assert worker_lifetime_s(60) is None and worker_lifetime_s(179) is None  # killed at the walltime


def test_summary_has_a_row_per_run_with_overrides_status_and_metrics_columns(study_dir):
    study = load_study(write_study(study_dir / "s.toml", grid={"bulldozer.amplitude_m": [0.003, 0.004, 0.005]}))
    root = study_dir / "runs"
    done, failed, _ = study.runs
    for run, m in ((done, {"status": "done", "wall_s": 1.5, "particle_steps_per_s": 2e6, "grains": 150,
                           "packing_source": "/x/settled.data", "metrics": {"beta_deg": 12.5, "P": {"max_N": 0.3}}}),
                   (failed, {"status": "failed", "reason": "ERROR: Lost atoms"})):
        (root / "s" / run.id).mkdir(parents=True)
        (root / "s" / run.id / "manifest.json").write_text(json.dumps(m))
    df = write_summary(study, root)
    assert list(df["status"]) == ["done", "failed", "pending"]
    assert list(df["bulldozer.amplitude_m"]) == [0.003, 0.004, 0.005]
    assert df.loc[0, "metrics.beta_deg"] == 12.5 and df.loc[0, "metrics.P.max_N"] == 0.3
    assert bool(df.loc[0, "packing_reused"]) and not bool(df.loc[1, "packing_reused"])
    assert df.loc[1, "reason"] == "ERROR: Lost atoms" and pd.isna(df.loc[2, "wall_s"])
    csv = pd.read_csv(root / "s" / "study.csv")
    parquet = pd.read_parquet(root / "s" / "study.parquet")
    assert list(csv.columns) == list(parquet.columns) == list(df.columns)
    assert parquet.loc[0, "particle_steps_per_s"] == 2e6
    with h5py.File(root / "s" / "study.h5") as f:
        assert f.attrs["study"] == "s"
        assert [x.decode() for x in f["runs/status"][:]] == ["done", "failed", "pending"]
        assert f["runs/metrics.beta_deg"][0] == 12.5
        assert list(f["runs"].attrs["columns"]) == list(df.columns)


# ----------------------------------------------------------------------------- real studies

@pytest.mark.liggghts
def test_a_local_study_runs_every_scene_reuses_the_packing_and_a_second_run_does_nothing(study_dir):
    study = load_study(write_study(study_dir / "sweep.toml",
                                   grid={"bulldozer.amplitude_m": [0.002, 0.003, 0.004, 0.005]},
                                   cluster={"workers": 2}))
    root = study_dir / "runs"
    result = run_study(study, root, after=fake_after, progress=False)
    table = result.table
    assert len(result.ran) == 4 and not result.failed
    assert list(table["status"]) == ["done"] * 4
    assert table["wall_s"].gt(0).all() and table["particle_steps_per_s"].gt(1e5).all()
    assert list(table["metrics.stroke_mm"]) == pytest.approx([2, 3, 4, 5])
    leader, *followers = [study_dir / "runs" / "sweep" / r.id for r in study.runs]
    assert read_manifest(leader)["packing_source"] is None
    assert "stage=settle2" in (leader / "screen.txt").read_text()
    for f in followers:
        m = read_manifest(f)
        assert m["packing_source"] == str((leader / "settled.data").resolve())
        assert "stage=settle2" not in (f / "screen.txt").read_text()
        assert m["grains"] == read_manifest(leader)["grains"]
    assert list(table["packing_reused"]) == [False, True, True, True]
    assert pd.read_csv(root / "sweep" / "study.csv")["status"].eq("done").all()

    started = {r.id: read_manifest(root / "sweep" / r.id)["started"] for r in study.runs}
    t0 = time.perf_counter()
    again = run_study(study, root, after=fake_after, progress=False)
    assert again.ran == () and set(again.skipped) == set(started)
    assert time.perf_counter() - t0 < 5  # no cluster started
    assert {r.id: read_manifest(root / "sweep" / r.id)["started"] for r in study.runs} == started


@pytest.mark.liggghts
def test_a_run_failing_in_liggghts_is_recorded_and_the_others_finish(study_dir):
    study = load_study(write_study(study_dir / "s.toml", grid={"model.seed": [3, 5, 7]}, cluster={"workers": 2}))
    bad = study.runs[1]
    # passes nothing through validation: a timestep far too large makes LIGGGHTS lose its atoms
    bad = dataclasses.replace(bad, scene=bad.scene.replace(numerics=Numerics(timestep_s=2e-3, settle_s=0.15)))
    study = dataclasses.replace(study, runs=(study.runs[0], bad, study.runs[2]))
    result = run_study(study, study_dir / "runs", after=fake_after, progress=False)
    rows = result.table.set_index("run_id")
    assert result.failed == (bad.id,)
    assert rows.loc[bad.id, "status"] == "failed" and "lost" in rows.loc[bad.id, "reason"].lower()
    assert list(rows.drop(bad.id)["status"]) == ["done", "done"]
    assert read_manifest(study_dir / "runs" / "s" / bad.id)["status"] == "failed"


@pytest.mark.liggghts
def test_a_killed_worker_takes_its_liggghts_along_and_the_run_is_retried(study_dir):
    study = load_study(write_study(study_dir / "s.toml", grid={"bulldozer.cycles": [6], "model.seed": [3, 5]},
                                   cluster={"workers": 2}))
    root = study_dir / "runs" / "s"
    seen = {}

    def kill_a_worker_mid_run():
        for _ in range(600):
            for pid_file in root.glob("*/liggghts.pid"):
                run = pid_file.parent
                try:
                    worker, liggghts = read_manifest(run)["driver_pid"], int(pid_file.read_text())
                except (TypeError, KeyError, ValueError, OSError):
                    continue
                if "stage=cycles" in (run / "screen.txt").read_text(errors="replace"):
                    seen.update(run=run, liggghts=liggghts)
                    os.kill(worker, signal.SIGKILL)
                    return
            time.sleep(0.05)

    killer = threading.Thread(target=kill_a_worker_mid_run)
    killer.start()
    result = run_study(study, study_dir / "runs", after=fake_after, progress=False)
    killer.join()
    assert seen, "no run reached its cycles"
    with pytest.raises(ProcessLookupError):
        os.kill(seen["liggghts"], 0)
    assert list(result.table["status"]) == ["done", "done"]
    killed = read_manifest(seen["run"])["previous_attempts"][-1]
    assert killed["status"] == "interrupted" and "ended without recording" in killed["reason"]


def test_a_run_whose_workers_were_lost_goes_on_if_it_wrote_a_checkpoint_meanwhile_or_never_started(study_dir):
    # one worker: Dask gives it the next run (seed 7) while the first runs, and charges both with its loss
    study = load_study(write_study(study_dir / "s.toml", grid={"model.seed": [3, 7, 5]},
                                   cluster={"workers": 1, "retries": 0}))
    result = run_study(study, study_dir / "runs", progress=False, runner=lose_the_worker_once)
    rows = result.table.set_index("run_id")
    went_on, waited, stuck = (r.id for r in study.runs)
    assert rows.loc[went_on, "status"] == "done" and rows.loc[waited, "status"] == "done"
    previous = read_manifest(study_dir / "runs" / "s" / went_on)["previous"]
    assert previous["status"] == "interrupted" and "checkpoint of cycle 1" in previous["reason"]
    assert rows.loc[stuck, "status"] == "failed" and "KilledWorker" in rows.loc[stuck, "reason"]


def test_a_task_moved_off_a_retiring_worker_waits_for_the_earlier_attempt_to_free_the_folder(tmp_path, tiny_dict):
    from liggghts_driver.runfolder import run_lock
    from liggghts_driver.scene import scene_from_dict
    from liggghts_driver.study.worker import execute_run

    run = tmp_path / "run"
    held = threading.Event()

    def earlier_attempt():
        with run_lock(run):
            held.set()
            time.sleep(1.5)

    holder = threading.Thread(target=earlier_attempt)
    holder.start()
    held.wait()
    t0 = time.monotonic()
    out = execute_run("r", scene_from_dict(tiny_dict), str(run), None, "t", runner=done_under_the_folder_lock)
    holder.join()
    assert out["status"] == "done" and time.monotonic() - t0 > 1


def test_a_ctrl_c_that_a_finaliser_swallowed_is_raised_again_by_the_studys_loop():
    from liggghts_driver.study.schedule import _Interrupts

    class Interrupted:
        def __del__(self):  # Python reports an exception raised here and goes on
            signal.raise_signal(signal.SIGINT)

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    seen = []
    # as in a program started from a terminal (an earlier test of this process may have left it ignored)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    with _Interrupts() as interrupts:
        interrupts.check()  # nothing received yet
        hook, sys.unraisablehook = sys.unraisablehook, seen.append
        try:
            Interrupted()
        finally:
            sys.unraisablehook = hook
        assert len(seen) == 1 and isinstance(seen[0].exc_value, KeyboardInterrupt)
        with pytest.raises(KeyboardInterrupt):
            interrupts.check()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler and signal.getsignal(signal.SIGTERM) == before[1]
    signal.signal(signal.SIGINT, before[0])


@pytest.mark.liggghts
def test_ctrl_c_stops_the_study_and_every_liggghts_and_a_rerun_finishes(study_dir):
    path = write_study(study_dir / "s.toml", grid={"bulldozer.cycles": [40], "model.seed": [3, 5]},
                       cluster={"workers": 2})
    root = study_dir / "runs"
    cmd = [sys.executable, "-m", "liggghts_driver.cli", "study", "run", str(path), "--runs", str(root), "--no-post"]
    # its own process group, like a terminal's foreground job: Ctrl-C reaches the workers too
    # SIGINT as a terminal gives it: a child inherits an ignored SIGINT, and an earlier test of this
    # process may have left it ignored (the study then, rightly, ignores it too)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    for _ in range(2400):  # two minutes: a cluster and two runs start slowly beside other work
        pid_files = list((root / "s").glob("*/liggghts.pid"))
        if len(pid_files) == 2:
            break
        time.sleep(0.05)
    assert len(pid_files) == 2, proc.stderr.read() if proc.poll() is not None else "runs did not start"
    pids = [int(p.read_text()) for p in pid_files]
    os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, (out, err)
    assert "interrupted" in err
    time.sleep(0.2)
    for pid in pids:
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
    study = load_study(path)
    assert list(summary_table(study, root)["status"]) == ["interrupted", "interrupted"]

    short = write_study(study_dir / "s.toml", grid={"bulldozer.cycles": [1], "model.seed": [3, 5]},
                        cluster={"workers": 2})
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "2 ran" in done.stdout and "2 done" in done.stdout
    status = subprocess.run([sys.executable, "-m", "liggghts_driver.cli", "study", "status", str(short),
                             "--runs", str(root)], capture_output=True, text=True, timeout=60)
    assert status.returncode == 0 and status.stdout.count(" done ") == 2 and "2 runs: 2 done" in status.stdout


@pytest.mark.liggghts
def test_a_study_joins_a_running_scheduler(study_dir):
    from distributed import LocalCluster

    study = load_study(write_study(study_dir / "s.toml", grid={"model.seed": [3, 5]}))
    with LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=None) as cluster:
        result = run_study(study, study_dir / "runs", scheduler=cluster.scheduler_address, after=None, progress=False)
        assert len(cluster.workers) == 1  # left running: not ours to close
    assert list(result.table["status"]) == ["done", "done"]


# --------------------------------------------------------------------------------- SLURM

SLURM_PACKAGES = ["slurmctld", "slurmd", "slurm-client", "munge"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for(predicate, timeout: float, what: str, logs=()):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if predicate():
            return
        time.sleep(0.5)
    text = "\n".join(f"--- {p}\n{p.read_text(errors='replace')[-2000:]}" for p in logs if p.exists())
    raise RuntimeError(f"{what} within {timeout} s\n{text}")


def _install_slurm() -> None:
    if all(shutil.which(b) for b in ("slurmctld", "slurmd", "sbatch", "munged")):
        return
    if os.geteuid() != 0:
        pytest.skip("SLURM is not installed and installing it (apt-get install -y "
                    f"{' '.join(SLURM_PACKAGES)}) needs root")
    if shutil.which("apt-get") is None:
        pytest.skip("SLURM is not installed and this is no Debian system (no apt-get)")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    install = ["apt-get", "install", "-y", "-qq", "--no-install-recommends", *SLURM_PACKAGES]
    if subprocess.run(install, env=env, capture_output=True).returncode == 0:
        return
    subprocess.run(["apt-get", "update", "-qq"], env=env, capture_output=True)
    done = subprocess.run(install, env=env, capture_output=True, text=True)
    if done.returncode != 0:  # e.g. no network: nothing to install from
        pytest.skip(f"SLURM is not installed and `{' '.join(install)}` failed: {done.stderr.strip()[-300:]}")


@pytest.fixture(scope="module")
def slurm(tmp_path_factory):
    """munge, slurmctld and slurmd as a one-node cluster on localhost, in a temporary folder."""
    _install_slurm()
    d = tmp_path_factory.mktemp("slurm")
    for sub in ("state", "spool", "munge"):
        (d / sub).mkdir()
    key = d / "munge" / "munge.key"
    key.write_bytes(os.urandom(1024))
    key.chmod(0o400)
    sock = d / "munge" / "munge.socket"
    subprocess.run(["munged", "--force", f"--key-file={key}", f"--socket={sock}", f"--pid-file={d / 'munge' / 'pid'}",
                    f"--log-file={d / 'munge' / 'log'}", f"--seed-file={d / 'munge' / 'seed'}"], check=True)
    mem_mb = int(open("/proc/meminfo").read().split()[1]) // 1024 // 2
    cpus = os.cpu_count() or 2
    conf = d / "slurm.conf"
    conf.write_text(f"""\
ClusterName=embankment
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort={_free_port()}
SlurmdPort={_free_port()}
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket={sock}
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
MpiDefault=none
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
ReturnToService=2
KillWait=5
OverTimeLimit=0
StateSaveLocation={d / 'state'}
SlurmdSpoolDir={d / 'spool'}
SlurmctldPidFile={d / 'slurmctld.pid'}
SlurmdPidFile={d / 'slurmd.pid'}
SlurmctldLogFile={d / 'slurmctld.log'}
SlurmdLogFile={d / 'slurmd.log'}
NodeName=localhost NodeAddr=127.0.0.1 CPUs={cpus} RealMemory={mem_mb} State=UNKNOWN
PartitionName=debug Nodes=localhost Default=YES MaxTime=INFINITE State=UP
""")
    env_before = os.environ.get("SLURM_CONF")
    os.environ["SLURM_CONF"] = str(conf)
    daemons = [subprocess.Popen(["slurmctld", "-D", "-f", str(conf)], stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT)]
    logs = (d / "slurmctld.log", d / "slurmd.log")
    try:
        _wait_for(lambda: subprocess.run(["sinfo"], capture_output=True).returncode == 0, 30,
                  "slurmctld did not answer", logs)
        daemons.append(subprocess.Popen(["slurmd", "-D", "-N", "localhost", "-f", str(conf)],
                                        stdout=subprocess.DEVNULL, stderr=subprocess.STDOUT))
        _wait_for(lambda: subprocess.run(["sinfo", "-h", "-o", "%T"], capture_output=True, text=True).stdout.strip()
                  == "idle", 60, "the node did not become idle", logs)
        yield d
    finally:
        for p in reversed(daemons):
            p.terminate()
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                p.kill()
        munge_pid = d / "munge" / "pid"
        if munge_pid.exists():
            with contextlib.suppress(ProcessLookupError, ValueError):
                os.kill(int(munge_pid.read_text()), signal.SIGTERM)
        if env_before is None:
            os.environ.pop("SLURM_CONF", None)
        else:
            os.environ["SLURM_CONF"] = env_before


@pytest.mark.liggghts
def test_a_study_runs_through_slurm_batch_jobs(study_dir, slurm, monkeypatch):
    monkeypatch.setenv("PYTHONPATH", str(Path(__file__).parent))  # the jobs import fake_after from here
    path = write_study(study_dir / "s.toml", grid={"bulldozer.amplitude_m": [0.003, 0.005]},
                       cluster={"kind": "slurm", "workers": 2, "memory": "1GB", "walltime": "00:10:00",
                                "interface": "lo"})
    study = load_study(path)
    assert study.cluster == ClusterSpec(kind="slurm", workers=2, memory="1GB", walltime="00:10:00", interface="lo")
    result = run_study(study, study_dir / "runs", after=fake_after, progress=False)
    assert list(result.table["status"]) == ["done", "done"]
    assert list(result.table["packing_reused"]) == [False, True]
    logs = [p.read_text(errors="replace") for p in (study_dir / "runs" / "s" / "jobs").glob("*.err")]
    assert any("Registered to" in text for text in logs), "no worker ran as a SLURM job"
    _wait_for(lambda: subprocess.run(["squeue", "-h"], capture_output=True, text=True).stdout.strip() == "", 30,
              "the worker jobs were not cancelled with the cluster")


@pytest.mark.liggghts
def test_calibration_seeds_run_through_slurm_batch_jobs(tiny_dict, tmp_path, slurm):
    from liggghts_driver.flows.calibrate import measure_angles

    scene = scene_from_dict(apply_overrides(tiny_dict, {"bulldozer.amplitude_m": 0.008}))
    out = tmp_path / "cal"
    m = measure_angles(scene, out, seeds=2, cluster=ClusterSpec(kind="slurm", workers=2, memory="1GB",
                                                                   walltime="00:10:00", interface="lo"))
    assert m["n"] == 2 and not m["failed"] and all(r["core_s"] > 0 for r in m["runs"])
    logs = [p.read_text(errors="replace") for p in (out / "jobs").glob("*.err")]
    assert any("Registered to" in text for text in logs), "no seed ran in a SLURM job"
    _wait_for(lambda: subprocess.run(["squeue", "-h"], capture_output=True, text=True).stdout.strip() == "", 30,
              "the worker jobs were not cancelled with the cluster")


# A checkpoint every cycle. Once the run holds its first checkpoint its LIGGGHTS is held (SIGSTOP) and
# its job's time limit cut to SLURM's least, one minute (a job's owner may shorten it): SLURM then
# kills that job for its time limit mid-run however fast or slow the machine, and the study must go
# on from the checkpoint in a second job. Two jobs on any machine, where a fixed walltime needed
# one job on a fast machine and eight on a slow one.
WALLTIME_PILE = {"geometry.length_m": 0.16, "geometry.height_m": 0.05, "grains.diameter_m": 0.004,
                 "material.youngs_modulus_pa": 2e7, "bulldozer.period_s": 1.0, "bulldozer.cycles": 3,
                 "numerics.checkpoint_every_cycles": 1}


def _hold_and_cut_at_first_checkpoint(run: Path, stop: threading.Event) -> list[str]:
    """Watch `run`; once it holds a checkpoint, stop its LIGGGHTS and set the running job's time limit
    to one minute. Returns (fills) the ids of the jobs it cut."""
    cut: list[str] = []

    def watch():
        while not stop.wait(0.5):
            if not list(run.glob(CHECKPOINT_GLOB)) or not (run / PID_FILE).exists():
                continue
            with contextlib.suppress(ProcessLookupError, ValueError):
                os.kill(int((run / PID_FILE).read_text()), signal.SIGSTOP)  # SLURM's kill sends SIGCONT
            running = subprocess.run(["squeue", "-h", "-t", "R", "-o", "%i"], capture_output=True, text=True)
            for job in running.stdout.split():
                subprocess.run(["scontrol", "update", f"JobId={job}", "TimeLimit=1"], check=True)
                cut.append(job)
            if cut:
                return

    threading.Thread(target=watch, daemon=True).start()
    return cut


@pytest.mark.liggghts
def test_a_run_longer_than_its_slurm_jobs_walltime_goes_on_from_its_checkpoint_in_a_new_job(study_dir, slurm,
                                                                                             tiny_dict):
    from analysis.io.dumps import iter_frames
    from liggghts_driver.derived import derive
    from liggghts_driver.scene import apply_overrides

    write_scene(study_dir / "pile.toml", apply_overrides(tiny_dict, WALLTIME_PILE))
    # retries = 0: the walltime kill is a lost worker the study itself must get past
    study = load_study(write_study(study_dir / "s.toml", base="pile.toml",
                                   cluster={"kind": "slurm", "workers": 1, "memory": "1GB", "walltime": "00:10:00",
                                            "interface": "lo", "retries": 0}))
    stop = threading.Event()
    cut = _hold_and_cut_at_first_checkpoint(study_dir / "runs" / "s" / study.runs[0].id, stop)
    try:
        result = run_study(study, study_dir / "runs", after=None, progress=False)
    finally:
        stop.set()
    run = study_dir / "runs" / "s" / study.runs[0].id
    m = read_manifest(run)
    assert list(result.table["status"]) == ["done"], result.table["reason"][0]
    jobs = sorted((study_dir / "runs" / "s" / "jobs").glob("*.err"))
    killed = [p for p in jobs if "DUE TO TIME LIMIT" in p.read_text(errors="replace")]
    assert cut and killed and len(jobs) > len(killed), (cut, [p.name for p in jobs])
    attempts = m["previous_attempts"]
    assert attempts and all(a["status"] == "interrupted" and "walltime" in a["reason"] for a in attempts)
    assert m["resumed_from_cycle"] > 0
    d = derive(study.runs[0].scene)
    frames = list(iter_frames(run / "strobe.dump"))
    assert [f.step for f in frames] == list(range(0, d.cycle_steps + 1, d.steps_per_half_cycle))
    assert all(len(f.columns["id"]) == m["grains"] for f in frames)
    steps = np.loadtxt(run / "wall_force.txt", comments="#")[:, 0].astype(int)
    np.testing.assert_array_equal(steps, np.arange(1, len(steps) + 1) * d.steps_per_force_sample)
    assert steps[-1] == d.cycle_steps
    _wait_for(lambda: subprocess.run(["squeue", "-h"], capture_output=True, text=True).stdout.strip() == "", 30,
              "the worker jobs were not cancelled with the cluster")


@pytest.mark.liggghts
def test_an_mpi_run_gets_its_slots_in_a_slurm_job(study_dir, slurm):
    study = load_study(write_study(study_dir / "s.toml", cluster={"kind": "slurm", "np": 2, "memory": "1GB",
                                                                 "walltime": "00:10:00", "interface": "lo"}))
    result = run_study(study, study_dir / "runs", after=None, progress=False)
    assert list(result.table["status"]) == ["done"], result.table["reason"][0]
    m = read_manifest(study_dir / "runs" / "s" / study.runs[0].id)
    assert m["np"] == 2 and " -np 2 " in m["command"]


def test_status_shows_a_run_whose_driver_died_as_interrupted_and_a_locked_one_as_running(study_dir):
    import socket

    from liggghts_driver.runfolder import run_lock, write_manifest

    study = load_study(write_study(study_dir / "s.toml", grid={"bulldozer.amplitude_m": [0.003, 0.004]}))
    root = study_dir / "runs"
    for run in study.runs:
        (root / study.name / run.id).mkdir(parents=True)
        write_manifest(root / study.name / run.id, {"status": "running", "host": socket.gethostname()})
    dead, alive = (root / study.name / r.id for r in study.runs)
    with run_lock(alive):
        table = summary_table(study, root).set_index("run_id")
    assert table.loc[dead.name, "status"] == "interrupted"
    assert "driver is gone" in table.loc[dead.name, "reason"]
    assert table.loc[alive.name, "status"] == "running"


def test_only_selects_the_runs_whose_scene_has_every_value_asked_and_names_a_bad_selection(tmp_path):
    from liggghts_driver.errors import UsageError
    from liggghts_driver.flows.reproduce import study_file
    from liggghts_driver.study import selected

    study = load_study(study_file("campaign"))
    seed4 = selected(study, ["model.seed=4"])
    assert [r.id for r in seed4.runs] == [r.id for r in study.runs if r.scene.model.seed == 4] and len(seed4.runs) >= 10
    edge = selected(study, ["model.seed=3", "material.rolling_friction=0.9", "bulldozer.rough_face=true"])
    assert [r.id for r in edge.runs] == [r.id for r in study.runs if r.scene.model.seed == 3
                                         and r.scene.material.rolling_friction == 0.9]
    assert len(edge.runs) == 1 and edge.name == study.name   # same study: same folders and result files
    assert selected(study, None) is study
    # a field some scenes leave unset, or in a table only some have, selects the scenes that set it
    later = selected(study, ["bulldozer.min_cycles=81"])
    assert [r.id for r in later.runs] == [r.id for r in study.runs if r.scene.bulldozer.min_cycles == 81] and later.runs
    lid = selected(study, ["lid.mass_kg=0.003"])
    assert [r.id for r in lid.runs] == [r.id for r in study.runs if r.scene.lid is not None] and lid.runs
    for bad, says in (("model.seed", "must be KEY=VALUE"), ("model.sed=4", "model.sed names no field"),
                      ("model.seed=99", f"selects none of the study's {len(study.runs)} runs")):
        with pytest.raises(UsageError, match=says):
            selected(study, [bad])
    # before any LIGGGHTS starts, with the exit code of bad input
    cli = subprocess.run([sys.executable, "-m", "liggghts_driver.cli", "study", "run", str(study.path),
                          "--only", "model.sed=4", "--runs", str(tmp_path)], capture_output=True, text=True)
    assert cli.returncode == 2 and "model.sed names no field" in cli.stderr and not any(tmp_path.iterdir())


def test_an_entry_s_own_list_for_a_grid_key_adds_seeds_to_that_setting_only_with_the_same_ids(study_dir):
    kw = dict(grid={"model.seed": [1, 2]}, runs=[{"bulldozer.amplitude_m": 0.003}, {"bulldozer.amplitude_m": 0.004}])
    before = load_study(write_study(study_dir / "a.toml", **kw)).runs
    path = write_study(study_dir / "b.toml", grid={"model.seed": [1, 2]}, runs=[
        {"bulldozer.amplitude_m": 0.003}, {"bulldozer.amplitude_m": 0.004, "model.seed": [1, 2, 3, 4]}])
    path.write_text('order = "grid-first"\n' + path.read_text())
    after = load_study(path).runs
    assert [(r.scene.model.seed, r.scene.bulldozer.amplitude_m) for r in after] == [
        (1, 0.003), (1, 0.004), (2, 0.003), (2, 0.004), (3, 0.004), (4, 0.004)]
    assert {r.id for r in before} <= {r.id for r in after}
    path.write_text(path.read_text().replace("[1, 2, 3, 4]", "3"))
    with pytest.raises(StudyError) as err:
        load_study(path)
    bad = [p for p in err.value.problems if p[2] == "runs[1].model.seed"]
    assert bad and bad[0][3] == 3 and "non-empty list" in bad[0][4]
