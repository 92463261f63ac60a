"""Faults, races and extreme input, as a new user meets them: every case ends in a one-line
message and a documented exit code (0 done, 1 failed, 2 invalid input, 130 interrupted), a run
is never left `running` by a live driver, and every file written before the fault still opens
and holds the same data.

The full-disk and read-only cases mount a small tmpfs and need root (CI runs as root).
"""
from __future__ import annotations

import contextlib
import copy
import dataclasses
import hashlib
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import h5py
import numpy as np
import pytest

from analysis import read_analysis
from analysis.io.dumps import Frame, write_binary_frame, write_text_frame
from analysis.io.h5md import load
from liggghts_driver import cli
from liggghts_driver.deck import render_deck
from liggghts_driver.runfolder import (
    DECK_FILE,
    LOCK_FILE,
    MANIFEST,
    PID_FILE,
    hdf5_path,
    is_locked,
    read_manifest,
)
from liggghts_driver.runner import run_scene
from liggghts_driver.scene import TABLES, apply_overrides, scene_from_dict
from tests.conftest import TINY

ROOT = Path(__file__).resolve().parent.parent
IS_ROOT = os.geteuid() == 0


# -- helpers ------------------------------------------------------------------------------------

def toml_text(data: dict) -> str:
    """A scene dict as TOML (tables of scalars and lists, as the scene files have)."""
    lines = [f"name = {json.dumps(data['name'])}"]
    for table, values in data.items():
        if isinstance(values, dict):
            lines.append(f"[{table}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in values.items()]
    return "\n".join(lines) + "\n"


def _toml_value(v) -> str:
    if isinstance(v, float):
        return repr(v) if np.isfinite(v) else ("nan" if np.isnan(v) else ("inf" if v > 0 else "-inf"))
    return json.dumps(v)


def scene_file(folder: Path, overrides: dict | None = None, name: str = "scene.toml") -> Path:
    path = folder / name
    path.write_text(toml_text(apply_overrides(copy.deepcopy(TINY), overrides or {})))
    return path


def embankment(*args) -> tuple[int, str]:
    """The CLI in this process: its exit code and what it wrote to stderr."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        code = cli.main([str(a) for a in args])
    return code, err.getvalue()


def spawn(*args, env: dict | None = None) -> subprocess.Popen:
    """The CLI as its own process, from this checkout; `env` adds variables."""
    env = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg", **(env or {}))
    return subprocess.Popen([sys.executable, "-m", "liggghts_driver.cli", *map(str, args)], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for(predicate, timeout: float = 60.0, what: str = "condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.01)
    pytest.fail(f"timed out waiting for {what}")


def liggghts_pid(folder: Path) -> int | None:
    try:
        return int((folder / PID_FILE).read_text())
    except (OSError, ValueError):
        return None


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # a zombie is dead: its parent has not reaped it yet
    with contextlib.suppress(OSError):
        if Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] == "Z":
            return False
    return True


def snapshot(folder: Path) -> dict[str, str]:
    """sha256 of every file under `folder` (the lock file aside: it only names its holder)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file() and p.name != LOCK_FILE}


def assert_kept(before: dict[str, str], folder: Path) -> None:
    """Every file of `before` is still there with the same bytes; no temporary is left."""
    after = snapshot(folder)
    changed = [name for name, digest in before.items() if after.get(name) != digest]
    assert not changed, f"changed or lost: {changed}"
    assert not [n for n in after if n.endswith(".tmp") or ".tmp." in n], after


def assert_no_temporaries(folder: Path) -> None:
    assert not [p.name for p in folder.rglob("*") if ".tmp" in p.name]


@contextlib.contextmanager
def tmpfs(path: Path, size: str, read_only: bool = False):
    if not IS_ROOT:
        pytest.skip("mounting a tmpfs (full disk, read-only folder) needs root")
    path.mkdir(parents=True, exist_ok=True)
    opts = f"size={size}" + (",ro" if read_only else "")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(path)], check=False, capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def remount_read_only(path: Path) -> None:
    subprocess.run(["mount", "-o", "remount,ro", str(path)], check=True)


def copy_into(src: Path, dst: Path, *skip: str) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns(LOCK_FILE, *skip))
    return dst


def disk_size(folder: Path, *skip: str, spare_kb: int) -> str:
    """A tmpfs size holding the files of `folder` (in whole pages) and `spare_kb` more."""
    files = [p for p in folder.rglob("*") if p.is_file() and not any(p.match(s) for s in skip)]
    pages = sum(-(-p.stat().st_size // 4096) for p in files) + 4
    return f"{pages * 4 + spare_kb}k"


def a_frame(step: int, n: int = 30, seed: int = 0) -> Frame:
    rng = np.random.default_rng(seed + step)
    cols = {"id": np.arange(1, n + 1), "type": np.ones(n, np.int64), "x": rng.random(n) * 0.1,
            "y": np.zeros(n), "z": rng.random(n) * 0.05, "vx": np.zeros(n), "vy": np.zeros(n),
            "vz": np.zeros(n), "radius": np.full(n, 0.0025)}
    return Frame(step, np.array([[0.0, 0.1], [-0.005, 0.005], [0.0, 0.1]]), cols)


def text_dump(path: Path, frames: int = 3) -> Path:
    with open(path, "wb") as fh:
        for k in range(frames):
            write_text_frame(fh, a_frame(100 * k))
    return path


def dead_pid() -> int:
    p = subprocess.Popen(["true"])
    p.wait()
    return p.pid


# -- finished runs the fault cases start from ---------------------------------------------------

@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    """A tiny run, ingested and analysed (so its HDF5 file holds /analysis)."""
    folder = tmp_path_factory.mktemp("finished") / "run"
    scene = scene_file(folder.parent)
    code, err = embankment("run", scene, "--out", folder)
    assert code == 0, err
    return folder


# -- bad input: a message naming the key, the file or the line; exit code 2 (or 1 for bad data) --

def _bad_scene(tmp_path, overrides):
    return ["deck", scene_file(tmp_path, overrides)]


def _raw_file(tmp_path, name, data: bytes, command):
    path = tmp_path / name
    path.write_bytes(data)
    return [*command, path]


def _study(tmp_path, data: bytes):
    scene_file(tmp_path, name="base.toml")
    return _raw_file(tmp_path, "study.toml", data, ["study", "status", "--runs", tmp_path / "runs"])


BAD_INPUT = [
    # id, argv builder, exit code, fragments of the message
    ("scene not UTF-8", lambda t: _raw_file(t, "s.toml", b'name = "caf\xe9"\n', ["deck"]), 2, ["s.toml", "UTF-8"]),
    ("scene with a BOM", lambda t: _raw_file(t, "s.toml", b"\xef\xbb\xbf" + toml_text(TINY).encode(), ["deck"]),
     2, ["s.toml", "byte-order mark"]),
    ("study not UTF-8", lambda t: _study(t, b'base = "base.toml"\n# \xff\xfe\xfa\n'), 2, ["study.toml", "UTF-8"]),
    ("study with a BOM", lambda t: _study(t, b'\xef\xbb\xbfbase = "base.toml"\n'), 2, ["study.toml", "byte-order mark"]),
    ("period overflowing the step count", lambda t: _bad_scene(t, {"bulldozer.period_s": 1e6}),
     2, ["[bulldozer] period_s", "2147483647"]),
    ("timestep of 1e-10 s", lambda t: _bad_scene(t, {"numerics.timestep_s": 1e-10}), 2, ["[numerics] timestep_s"]),
    ("thermo_every beyond an int", lambda t: _bad_scene(t, {"numerics.thermo_every": 10**11}),
     2, ["[numerics] thermo_every", "2147483647"]),
    ("thermo_every of 1e20", lambda t: _bad_scene(t, {"numerics.thermo_every": 1e20}), 2,
     ["[numerics] thermo_every", "integer"]),
    ("lid of 1000 kg", lambda t: _bad_scene(t, {"model.kind": "plates", "lid": {"mass_kg": 1000.0}}),
     2, ["[lid] mass_kg"]),
    ("settling beyond the step count", lambda t: _bad_scene(t, {"numerics.settle_s": 1e6}), 2, ["[numerics] settle_s"]),
    ("--out naming a file", lambda t: ["run", scene_file(t), "--out", _touch(t / "a-file")], 2, ["a-file", "is a file"]),
    ("a missing scene file", lambda t: ["deck", t / "none.toml"], 2, ["none.toml", "cannot be read"]),
    ("a scene that is a folder", lambda t: ["deck", t], 2, ["cannot be read"]),
]


def _touch(path: Path) -> Path:
    path.write_text("not a folder\n")
    return path


@pytest.mark.parametrize("case", BAD_INPUT, ids=[c[0] for c in BAD_INPUT])
def test_bad_input_ends_in_a_message_naming_it(case, tmp_path):
    _, build, expected, fragments = case
    argv = build(tmp_path)
    before = snapshot(tmp_path)
    code, err = embankment(*argv)
    assert code == expected, err
    assert len(err.strip().splitlines()) >= 1 and "Traceback" not in err
    for fragment in fragments:
        assert fragment in err, err
    assert_kept(before, tmp_path)


def _numeric_keys():
    """Every numeric scene key, as (table, key, int or float)."""
    for table, cls in TABLES.items():
        for f in dataclasses.fields(cls):
            base = f.type.replace(" | None", "")
            if base in ("int", "float"):
                yield table, f.name, base


EXTREMES = {"float": (1e300, -1e300, 1e-300, 0.0, 5e-324), "int": (2**63 - 1, -(2**63), 0, 2**31)}
EXTREME_CASES = [(t, k, v) for t, k, kind in _numeric_keys() for v in EXTREMES[kind]]


@pytest.mark.parametrize("table,key,value", EXTREME_CASES, ids=[f"{t}.{k}={v!r}" for t, k, v in EXTREME_CASES])
def test_extreme_values_of_every_numeric_key_are_refused_by_name_or_render(table, key, value, tmp_path):
    overrides = {f"{table}.{key}": value}
    if table == "lid":
        overrides = {"model.kind": "plates", "lid": {"mass_kg": value}}
    if table == "grains" and key == "length_m" or table == "model" and key == "plate_gap":
        overrides["model.kind"] = "plates"
    code, err = embankment(*_bad_scene(tmp_path, overrides))
    assert code in (0, 2), err
    if code == 2:
        assert f"[{table}] {key}" in err or f"[{table}]" in err, err
    else:  # accepted: then it renders a deck with every step count within LIGGGHTS' ints
        scene = scene_from_dict(tomllib.loads((tmp_path / "scene.toml").read_text()))
        deck = render_deck(scene)
        for line in deck.splitlines():
            if line.startswith("variable n") and " equal " in line:
                assert 0 <= int(float(line.split()[3])) <= 2**31 - 1, line


# -- bad data in dumps: refused naming frame and line, the HDF5 file beside it kept -------------------

def _corrupt_line(dump: Path, line: int, edit) -> None:
    lines = dump.read_bytes().split(b"\n")
    lines[line - 1] = edit(lines[line - 1])
    dump.write_bytes(b"\n".join(lines))


DUMP_FAULTS = [
    ("a garbage line", lambda b: b"<<garbage, not atoms>>", ["step 0", "line 15", "garbage"]),
    ("a NaN position", lambda b: b" ".join([*b.split(b" ")[:2], b"nan", *b.split(b" ")[3:]]),
     ["step 0", "line 15", "not finite"]),
    ("an inf velocity", lambda b: b" ".join([*b.split(b" ")[:5], b"-inf", *b.split(b" ")[6:]]),
     ["step 0", "line 15", "not finite"]),
    ("a word for a number", lambda b: b" ".join([*b.split(b" ")[:4], b"oops", *b.split(b" ")[5:]]),
     ["step 0", "line 15", "not numbers"]),
]


@pytest.mark.parametrize("case", DUMP_FAULTS, ids=[c[0] for c in DUMP_FAULTS])
def test_a_damaged_text_dump_is_refused_naming_frame_and_line_and_the_old_file_is_kept(case, tmp_path):
    _, edit, fragments = case
    dump = text_dump(tmp_path / "d.dump")
    assert embankment("ingest", dump)[0] == 0
    before = snapshot(tmp_path)
    _corrupt_line(dump, 15, edit)  # the sixth atom line of the first frame
    before.pop("d.dump")
    code, err = embankment("ingest", dump, "--rewrite")
    assert code == 1, err
    for fragment in fragments:
        assert fragment in err, err
    assert_kept(before, tmp_path)
    assert load(tmp_path / "d.h5").n_frames == 3


def test_a_binary_dump_read_with_its_columns_in_another_order_says_so(tmp_path):
    dump = tmp_path / "d.bin"
    with open(dump, "wb") as fh:
        write_binary_frame(fh, a_frame(0))
    code, err = embankment("ingest", dump, "--columns", "x", "y", "z", "id", "type", "vx", "vy", "vz", "radius")
    assert code == 1
    assert "column id" in err and "not in the dump's order" in err, err
    assert not (tmp_path / "d.h5").exists()
    assert_no_temporaries(tmp_path)


def test_an_ingest_removes_temporaries_of_dead_writers_and_keeps_a_live_ones(tmp_path):
    dump = text_dump(tmp_path / "d.dump")
    stale = tmp_path / f".d.h5.{dead_pid()}.tmp"
    live = tmp_path / f".d.h5.{os.getppid()}.tmp"  # a live process's: still being written
    stale.write_bytes(b"x" * 1000)
    live.write_bytes(b"y")
    assert embankment("ingest", dump)[0] == 0
    assert not stale.exists() and live.read_bytes() == b"y"


# -- faults while LIGGGHTS runs ----------------------------------------------------------------------

def _slow_scene(folder: Path) -> Path:
    """Three cycles: LIGGGHTS runs a few seconds, long enough to be hit while it runs."""
    return scene_file(folder, {"bulldozer.cycles": 3})


def _started(proc: subprocess.Popen, folder: Path) -> int:
    return wait_for(lambda: liggghts_pid(folder) or (proc.poll() is not None and pytest.fail(proc.stderr.read())),
                    what="LIGGGHTS to start")


@pytest.mark.liggghts
def test_sigkill_of_the_driver_takes_liggghts_with_it_and_a_rerun_finishes(tmp_path):
    folder = tmp_path / "run"
    scene = _slow_scene(tmp_path)
    proc = spawn("run", scene, "--out", folder, "--no-post")
    pid = _started(proc, folder)
    proc.kill()
    proc.wait()
    wait_for(lambda: not alive(pid), 15, "LIGGGHTS to die with its driver")
    assert read_manifest(folder)["status"] == "running" and not is_locked(folder)  # stale, and seen so
    stale = folder / f".{DECK_FILE}.{dead_pid()}.tmp"  # as a driver killed while writing leaves it
    stale.write_text("half a deck")
    code, err = embankment("run", scene, "--out", folder, "--no-post")
    assert not stale.exists()
    assert code == 0, err
    manifest = read_manifest(folder)
    assert manifest["status"] == "done"
    assert manifest["previous_attempts"][-1]["status"] == "interrupted"
    assert "ended without recording" in manifest["previous_attempts"][-1]["reason"]


@pytest.mark.liggghts
def test_sigkill_of_liggghts_fails_the_run_quoting_the_signal(tmp_path):
    folder = tmp_path / "run"
    proc = spawn("run", _slow_scene(tmp_path), "--out", folder, "--no-post")
    os.kill(_started(proc, folder), signal.SIGKILL)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1
    assert "killed by signal 9" in err and err.count("\n") == 1, err
    manifest = read_manifest(folder)
    assert manifest["status"] == "failed" and "SIGKILL" in manifest["reason"]
    assert render_deck(scene_from_dict(manifest["scene"])) == (folder / DECK_FILE).read_text()


@pytest.mark.liggghts
def test_sigterm_of_the_driver_interrupts_the_run_and_leaves_no_restart_files(tmp_path):
    folder = tmp_path / "run"
    proc = spawn("run", _slow_scene(tmp_path), "--out", folder, "--no-post")
    pid = _started(proc, folder)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    assert read_manifest(folder)["status"] == "interrupted"
    assert not alive(pid)
    assert not list(folder.glob("restart_forced_liggghts_*"))
    assert_no_temporaries(folder)


@pytest.mark.liggghts
def test_two_runs_racing_into_one_folder_run_once(tmp_path):
    folder = tmp_path / "run"
    scene = _slow_scene(tmp_path)
    procs = [spawn("run", scene, "--out", folder, "--no-post") for _ in range(2)]
    results = [(p.wait(timeout=120), p.stderr.read()) for p in procs]
    codes = sorted(code for code, _ in results)
    assert codes == [0, 1], results
    loser = next(err for code, err in results if code == 1)
    assert "is being run by process" in loser and "--force does not replace a live run" in loser, loser
    assert read_manifest(folder)["status"] == "done"
    assert not read_manifest(folder)["previous_attempts"]


@pytest.mark.liggghts
def test_force_on_a_live_run_refuses_and_deletes_nothing(tmp_path):
    folder = tmp_path / "run"
    scene = _slow_scene(tmp_path)
    proc = spawn("run", scene, "--out", folder, "--no-post")
    _started(proc, folder)
    code, err = embankment("run", scene, "--out", folder, "--force", "--no-post")
    assert code == 1
    assert f"process {proc.pid}" in err, err
    assert proc.wait(timeout=120) == 0, proc.stderr.read()
    manifest = read_manifest(folder)
    assert manifest["status"] == "done" and manifest["driver_pid"] == proc.pid
    assert set(manifest["file_sha256"]) >= {"strobe.dump", "wall_force.txt", DECK_FILE}


@pytest.mark.liggghts
def test_an_interrupt_during_post_processing_keeps_the_finished_run(tmp_path):
    scene = scene_from_dict(copy.deepcopy(TINY))

    def ctrl_c(directory, manifest):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as caught:
        run_scene(scene, tmp_path / "run", after=ctrl_c, progress=False)
    assert cli.describe(caught.value) == ("interrupted", 130)
    manifest = read_manifest(tmp_path / "run")
    assert manifest["status"] == "done" and "metrics" not in manifest
    assert not is_locked(tmp_path / "run")


# -- full disk, read-only folders --------------------------------------------------------------------

@pytest.mark.liggghts
@pytest.mark.parametrize("size,when", [("8k", "at start"), ("100k", "mid-run")])
def test_a_full_disk_fails_the_run_with_a_message_and_a_consistent_folder(size, when, tmp_path):
    scene = scene_file(tmp_path)
    with tmpfs(tmp_path / "disk", size) as disk:
        folder = disk / "run"
        code, err = embankment("run", scene, "--out", folder, "--no-post")
        assert code == 1, err
        assert "No space left on device" in err and "disk is full" in err, err
        assert_no_temporaries(disk)
        manifest = read_manifest(folder)
        if manifest is not None:  # written: then it says how the run ended
            assert manifest["status"] == "failed" and "No space" in manifest["reason"]
            assert render_deck(scene_from_dict(manifest["scene"])) == (folder / DECK_FILE).read_text()
        else:
            assert when == "at start"
        assert not is_locked(folder)


@pytest.mark.liggghts
@pytest.mark.parametrize("spare_kb", [16, 72])  # the write fails in a dataset, or as HDF5 closes
def test_a_full_disk_during_ingest_keeps_the_run_folder(finished_run, tmp_path, spare_kb):
    with tmpfs(tmp_path / "disk", disk_size(finished_run, "*.h5", spare_kb=spare_kb)) as disk:
        folder = copy_into(finished_run, disk / "run", "*.h5")
        before = snapshot(folder)
        proc = spawn("ingest", folder)  # the program itself: HDF5's shutdown once crashed it (SIGSEGV)
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 1, err
        assert "No space left on device" in err and len(err.strip().splitlines()) == 1, err
        assert_kept(before, folder)
        assert not hdf5_path(folder).exists()


@pytest.mark.liggghts
def test_a_full_disk_during_analysis_keeps_the_trajectory_and_the_older_analysis(finished_run, tmp_path):
    with tmpfs(tmp_path / "disk", disk_size(finished_run, spare_kb=32)) as disk:
        folder = copy_into(finished_run, disk / "run")
        before = snapshot(folder)
        proc = spawn("analyze", folder, "--figures", folder / "figures")
        _, err = proc.communicate(timeout=120)
        assert proc.returncode == 1, err
        assert "No space left on device" in err and len(err.strip().splitlines()) == 1, err
        assert_kept(before, folder)
        h5 = hdf5_path(folder)
        assert load(h5).n_frames == 3
        assert read_analysis(h5)["metrics"]["n_grains"] > 0


@pytest.mark.liggghts
def test_a_read_only_folder_fails_run_ingest_and_analysis_with_a_message(finished_run, tmp_path):
    with tmpfs(tmp_path / "disk", "4m") as disk:
        folder = copy_into(finished_run, disk / "run")
        remount_read_only(disk)
        before = snapshot(folder)
        for argv in (["run", scene_file(tmp_path), "--out", disk / "new"], ["ingest", folder, "--rewrite"],
                     ["analyze", folder]):
            code, err = embankment(*argv)
            assert code == 1, (argv, err)
            assert "Read-only file system" in err and "Traceback" not in err, (argv, err)
        assert_kept(before, folder)


# -- an ingest killed or stopped half-way -------------------------------------------------------------

def _big_binary_dump(path: Path, frames: int = 40, n: int = 20000) -> Path:
    with open(path, "wb") as fh:
        for k in range(frames):
            write_binary_frame(fh, a_frame(100 * k, n))
    return path


@pytest.mark.parametrize("sig,code", [(signal.SIGKILL, -9), (signal.SIGTERM, 130)])
def test_an_ingest_killed_half_way_keeps_the_older_file_and_its_temporary_goes(sig, code, tmp_path):
    dump = _big_binary_dump(tmp_path / "big.bin")
    assert embankment("ingest", dump)[0] == 0
    h5 = tmp_path / "big.h5"
    before = snapshot(tmp_path)
    proc = spawn("ingest", dump, "--rewrite", "--compress")
    tmp = wait_for(lambda: next(tmp_path.glob(".big.h5.*.tmp"), None) or (proc.poll() is not None and pytest.fail(
        "the ingest ended before it could be stopped")), what="the ingest's temporary file")
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    if sig == signal.SIGTERM:  # the ingest stops, or ends its file if the signal comes too late
        assert err.strip() == "embankment ingest: terminated (SIGTERM)" and not tmp.exists()
    else:
        assert tmp.exists()  # nothing can clean up after SIGKILL ...
        assert snapshot(tmp_path)[h5.name] == before[h5.name]
    assert load(h5).n_frames == 40
    assert embankment("ingest", dump, "--rewrite")[0] == 0
    assert not tmp.exists()  # ... but the next ingest does
    with h5py.File(h5) as f:
        assert f["particles/trajectory/position/value"].shape[0] == 40


# -- provenance; a scheduler that cannot be reached ------------------------------------------------

@pytest.mark.liggghts
def test_a_finished_run_records_its_software_and_the_sha256_of_its_outputs(finished_run):
    manifest = read_manifest(finished_run)
    prov = manifest["provenance"]
    assert prov["python"] == ".".join(map(str, sys.version_info[:3]))
    assert prov["numpy"] == np.__version__ and prov["h5py"] == h5py.__version__
    assert prov["liggghts"] == manifest["liggghts_version"] and prov["host"] == manifest["host"]
    assert prov["git_commit"] is None or len(prov["git_commit"].split("-")[0]) == 40
    hashes = manifest["file_sha256"]
    assert {"strobe.dump", "wall_force.txt", DECK_FILE, hdf5_path(finished_run).name} <= set(hashes)
    for name in ("strobe.dump", "wall_force.txt", DECK_FILE):  # what no later command rewrites
        assert hashes[name] == hashlib.sha256((finished_run / name).read_bytes()).hexdigest()


def test_a_study_with_an_unreachable_scheduler_fails_with_a_message(tmp_path):
    scene_file(tmp_path, name="base.toml")
    study = tmp_path / "study.toml"
    study.write_text('base = "base.toml"\n[grid]\n"model.seed" = [1, 2]\n')
    proc = spawn("study", "run", study, "--scheduler", "tcp://127.0.0.1:9", "--runs", tmp_path / "runs",
                 env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "1s"})
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert err.strip().count("\n") == 0 and "tcp://127.0.0.1:9" in err, err
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").rglob(MANIFEST))


def test_a_sigterm_that_a_library_turned_into_another_error_still_ends_as_terminated(monkeypatch, capsys):
    # h5py raises a TypeError of its own when the SIGTERM handler's exception interrupts its type
    # conversion: the command was terminated all the same, and says so with its exit code
    import liggghts_driver.cli as cli
    from liggghts_driver.cli import ingest as cli_ingest

    def converted(args):
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
        except KeyboardInterrupt:
            raise TypeError("Operation not defined for data type class") from None
        return 0

    monkeypatch.setattr(cli_ingest, "main", converted)
    assert cli.main(["ingest", "anything"]) == 130
    assert "terminated (SIGTERM)" in capsys.readouterr().err
