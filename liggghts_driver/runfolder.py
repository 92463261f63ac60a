"""The run folder: every file name in it, its manifest, atomic writes, and where its HDF5 file is.

A run folder holds everything of one run (the table in README.md says what each file is):

    scene.json        the validated scene, defaults filled in
    in.deck           the rendered LIGGGHTS deck, with fill.data (the initial lattice) and
                      bulldozer.stl (the wall mesh); packing.data when it starts from a settled
                      pile of another run, settled.data once its own pile has settled
    screen.txt        LIGGGHTS' screen output; log.liggghts its log
    strobe.dump       grains at both extremes of every cycle (strobe.bin when binary)
    bodies.dump       cylinders: every sphere of every body at the start and the end of the cycles
    wall_force.txt    `FORCE_COLUMNS` (and `LID_COLUMNS` with a lid) through every cycle
    contacts.dump     with output.contacts: grain-grain contacts at the strobe steps (`dump
                      local`), wall_contacts.dump those of the bulldozer
    checkpoint.<step>.restart  LIGGGHTS restarts at the pulled-back extreme every few cycles (the
                      last two kept), to resume or extend the run
    manifest.json     what ran, how it ended and what it cost
    .run.lock         locked (flock) by the driver for the whole run: pid and host of the holder
    <folder name>.h5  the H5MD file of the run (`embankment ingest`), with /analysis
    figures/, vtk/    the analysis' figures, the VTK series for ParaView

Every file is written under a temporary name in the same folder (`.NAME.PID.tmp`) and renamed
once complete; temporaries whose process is gone are removed when a run starts.
"""
from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import re
import socket
from pathlib import Path

from .errors import RunFolderBusy

MANIFEST = "manifest.json"
SCENE_FILE = "scene.json"
SCREEN_FILE = "screen.txt"
LOG_FILE = "log.liggghts"
DECK_FILE = "in.deck"
WALL_STL = "bulldozer.stl"
FORCE_FILE = "wall_force.txt"
CONTACTS_FILE = "contacts.dump"            # output.contacts: grain-grain contacts at the strobe steps
WALL_CONTACTS_FILE = "wall_contacts.dump"  # and the bulldozer's contacts
FLOOR_FILE = "floor.dump"  # geometry.rough_floor: the fixed floor row at the start and the end of the cycles
FACE_FILE = "face.dump"    # bulldozer.rough_face: the face's grains at every extreme
BODIES_FILE = "bodies.dump"  # cylinders: every sphere of every body at the start and the end of the cycles
FILL_FILE = "fill.data"
SETTLED_FILE = "settled.data"
PACKING_FILE = "packing.data"
PID_FILE = "liggghts.pid"
LOCK_FILE = ".run.lock"
FORCED_RESTART_GLOB = "restart_forced_liggghts_*.data"  # LIGGGHTS writes these on SIGINT/SIGTERM
CHECKPOINT_TMP = ".checkpoint.tmp"         # write_restart writes here, then the deck renames it
CHECKPOINT_GLOB = "checkpoint.*.restart"   # LIGGGHTS restarts at pulled-back extremes of the cyclic stage
FIGURES_DIR = "figures"
VTK_DIR = "vtk"
FORCE_COLUMNS = ("step", "time_s", "wall_x_m", "P_N", "Fz_N")  # wall_force.txt, in order
LID_COLUMNS = ("lid_x_m", "lid_z_m")                            # then these, with a lid


def strobe_file(dump_format: str) -> str:
    """The stroboscopic dump's name: LIGGGHTS writes its native binary format for `.bin`."""
    return "strobe.bin" if dump_format == "binary" else "strobe.dump"


def checkpoint_file(step: int) -> str:
    """The restart written at `step` of the cyclic stage (a whole number of cycles)."""
    return f"checkpoint.{step}.restart"


def resume_head(name: str) -> str:
    """A binary dump's frames before a resume, while LIGGGHTS writes the rest (it cannot append
    to a binary dump); joined back into `name` once the attempt ends."""
    return f".{name}.head"


def force_columns(lid: bool) -> tuple[str, ...]:
    return FORCE_COLUMNS + (LID_COLUMNS if lid else ())


def hdf5_path(directory: str | Path) -> Path:
    """The run's H5MD file: `<folder>/<folder name>.h5`."""
    directory = Path(directory)
    return directory / f"{directory.resolve().name}.h5"


def is_run_folder(directory: str | Path) -> bool:
    return (Path(directory) / MANIFEST).is_file()


def output_files(scene) -> dict[str, str]:
    """The manifest's `files`: what each output of the run is called."""
    return {"deck": DECK_FILE, "fill": FILL_FILE, "settled": SETTLED_FILE, "wall_stl": WALL_STL,
            "log": LOG_FILE, "screen": SCREEN_FILE, "strobe": strobe_file(scene.output.dump_format),
            "wall_force": FORCE_FILE, "scene": SCENE_FILE,
            **({"contacts": CONTACTS_FILE, "wall_contacts": WALL_CONTACTS_FILE} if scene.output.contacts else {}),
            **({"bodies": BODIES_FILE} if scene.model.kind == "cylinders" else {})}


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """Yield a temporary path next to `path`; rename it into place if the block succeeds, remove
    it otherwise: readers see the old file or the new one, never a part."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_text_atomic(path: str | Path, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json_atomic(path: str | Path, data: dict) -> None:
    write_text_atomic(path, json.dumps(data, indent=2, sort_keys=False, default=str) + "\n")


_TEMPORARY = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.tmp(?P<suffix>\.[^.]*)?$")


def pid_alive(pid: int) -> bool:
    """Whether a process of this id exists on this host."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_temporaries(directory: str | Path, name: str | None = None) -> list[Path]:
    """Remove the `.NAME.PID.tmp` files (of `name` only, if given) whose writer process is gone;
    return what was removed. A live writer's temporary is left alone."""
    removed = []
    try:
        entries = list(Path(directory).iterdir())
    except OSError:
        return removed
    for path in entries:
        m = _TEMPORARY.match(path.name)
        if not m or (name is not None and m["name"] != name) or pid_alive(int(m["pid"])):
            continue
        with contextlib.suppress(OSError):
            path.unlink()
            removed.append(path)
    return removed


def lock_holder(directory: str | Path) -> str:
    """Who holds the folder's lock, as its lock file says ("pid 123 on host h"), or "unknown"."""
    try:
        text = (Path(directory) / LOCK_FILE).read_text(errors="replace").split()
    except OSError:
        return "an unknown process"
    return f"process {text[0]} on {text[1]}" if len(text) >= 2 else "an unknown process"


def is_locked(directory: str | Path) -> bool:
    """Whether a live run holds the folder's lock (a `running` manifest without it is stale)."""
    try:
        fd = os.open(Path(directory) / LOCK_FILE, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno in (errno.EWOULDBLOCK, errno.EAGAIN):
            return True
        raise
    finally:
        os.close(fd)
    return False


@contextlib.contextmanager
def run_lock(directory: str | Path):
    """Hold the run folder's lock (`flock` on `.run.lock`) for the block; the kernel releases it
    when the holder dies. Raise RunFolderBusy naming the holder if a live run has it."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    fd = os.open(directory / LOCK_FILE, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                raise
            raise RunFolderBusy(f"{directory} is being run by {lock_holder(directory)}: wait for it "
                                "to end, or stop it (--force does not replace a live run)") from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()} {socket.gethostname()}\n".encode())
        yield
    finally:
        os.close(fd)  # releases the lock; the file stays (removing it would race a new holder)


def forced_restart_files(directory: str | Path) -> list[Path]:
    return sorted(Path(directory).glob(FORCED_RESTART_GLOB))


def read_manifest(directory: str | Path) -> dict | None:
    """The folder's manifest, or None when it has none (or an unreadable one)."""
    try:
        return json.loads((Path(directory) / MANIFEST).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def write_manifest(directory: str | Path, manifest: dict) -> None:
    write_json_atomic(Path(directory) / MANIFEST, manifest)


def write_manifest_last_resort(directory: str | Path, manifest: dict) -> bool:
    """Record how a run ended even on a full disk: atomically if possible, else by rewriting the
    old manifest in place; False if neither worked (the lock then tells a reader it is stale)."""
    try:
        write_manifest(directory, manifest)
        return True
    except OSError:
        pass
    # compact, and padded to the old file's size: no new blocks, so the write cannot end half-way
    text = json.dumps(manifest, default=str, separators=(",", ":")).encode()
    path = Path(directory) / MANIFEST
    try:
        size = path.stat().st_size
        if len(text) > size:
            return False
        with open(path, "r+b") as f:
            f.write(text + b" " * (size - len(text)))
        return True
    except OSError:
        return False


def ingest_inputs(directory: str | Path) -> dict:
    """What the ingest of a run folder reads, as paths and data: `dump`, `force` (None when the
    series is missing), `force_columns`, `manifest`, `contacts` and `wall_contacts` (None unless
    the run wrote them); KeyError/ValueError name what is missing."""
    directory = Path(directory)
    manifest = read_manifest(directory)
    if manifest is None:
        raise ValueError(f"{directory}: no readable {MANIFEST}, so not a run folder; pass a dump "
                         "file to ingest a bare dump")
    files = manifest.get("files") or {}
    if not files.get("strobe"):
        raise ValueError(f"{directory / MANIFEST}: no files.strobe entry naming the dump")
    force = directory / files["wall_force"] if files.get("wall_force") else None
    lid = bool((manifest.get("scene") or {}).get("lid"))
    return {"dump": directory / files["strobe"],
            "force": force if force is not None and force.is_file() else None,
            "force_missing": force is not None and not force.is_file(),
            "force_columns": force_columns(lid), "manifest": manifest,
            **{key: (directory / files[key] if files.get(key) and (directory / files[key]).is_file() else None)
               for key in ("contacts", "wall_contacts")}}
