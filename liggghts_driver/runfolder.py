"""The run folder: every file name in it, its manifest, atomic writes, and where its HDF5 file is.

A run folder holds everything of one run (the table in README.md says what each file is):

    scene.json        the validated scene, defaults filled in
    in.deck           the rendered LIGGGHTS deck, with fill.data (the initial lattice) and
                      bulldozer.stl (the wall mesh); packing.data when it starts from a settled
                      pile of another run, settled.data once its own pile has settled
    screen.txt        LIGGGHTS' screen output; log.liggghts its log
    strobe.dump       grains at both extremes of every cycle (strobe.bin when binary)
    wall_force.txt    `FORCE_COLUMNS` (and `LID_COLUMNS` with a lid) through every cycle
    contacts.dump     with output.contacts: grain-grain contacts at the strobe steps (`dump
                      local`), wall_contacts.dump those of the bulldozer
    checkpoint.<step>.restart  LIGGGHTS restarts at the pulled-back extreme every few cycles (the
                      last two kept), to resume or extend the run
    manifest.json     what ran, how it ended and what it cost
    <folder name>.h5  the H5MD file of the run (`embankment ingest`), with /analysis
    figures/, vtk/    the analysis' figures, the VTK series for ParaView

Every file is written under a temporary name in the same folder and renamed once complete.
"""
from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

MANIFEST = "manifest.json"
SCENE_FILE = "scene.json"
SCREEN_FILE = "screen.txt"
LOG_FILE = "log.liggghts"
DECK_FILE = "in.deck"
WALL_STL = "bulldozer.stl"
FORCE_FILE = "wall_force.txt"
CONTACTS_FILE = "contacts.dump"            # output.contacts: grain-grain contacts at the strobe steps
WALL_CONTACTS_FILE = "wall_contacts.dump"  # and the bulldozer's contacts
FILL_FILE = "fill.data"
SETTLED_FILE = "settled.data"
PACKING_FILE = "packing.data"
PID_FILE = "liggghts.pid"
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
            **({"contacts": CONTACTS_FILE, "wall_contacts": WALL_CONTACTS_FILE} if scene.output.contacts else {})}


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


def read_manifest(directory: str | Path) -> dict | None:
    """The folder's manifest, or None when it has none (or an unreadable one)."""
    try:
        return json.loads((Path(directory) / MANIFEST).read_text())
    except (OSError, json.JSONDecodeError):
        return None


def write_manifest(directory: str | Path, manifest: dict) -> None:
    write_json_atomic(Path(directory) / MANIFEST, manifest)


def ingest_inputs(directory: str | Path) -> dict:
    """What the ingest of a run folder reads, as paths and data: `dump`, `force` (None when the
    series is missing), `force_columns`, `manifest`; KeyError/ValueError name what is missing."""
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
            "force_columns": force_columns(lid), "manifest": manifest}
