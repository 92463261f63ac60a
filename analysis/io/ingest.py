"""A LIGGGHTS dump (and the run's wall force series) into one H5MD file: frames, series, parameters.

Every input is given: the dump (a file, or a glob of one file per frame), the force series file,
the contact dumps (`dump local` of grain-grain and bulldozer contacts, stored under /contacts
as `analysis.io.contacts` lays it out) and the run's record (`manifest`, a dict: its `scene`, and `derived.timestep_s`,
`derived.frames_per_cycle`, `derived.steps_per_half_cycle` when known). Ingesting again after
the run went on appends the new frames (and contact frames), provided the stored ones are still
those of the dumps; otherwise the file is written afresh. Contact frames after the last
trajectory frame are left for the next ingest (a run still writing them).
"""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd

from ..errors import IngestError
from .contacts import ContactDumpError, contact_steps, iter_contact_dump, read_contacts_h5, write_contacts_h5
from .dumps import dump_paths, is_binary, iter_frames
from .h5md import H5MDWriter
from .temporaries import remove_stale

_UNIT_SUFFIXES = {"_m": "m", "_N": "N", "_s": "s", "_rad": "rad", "_deg": "deg"}


class _StaleFile(Exception):
    """The existing HDF5 file does not hold the start of this dump: write it afresh."""


def ingest(dump: str | Path, out: str | Path, *, force: str | Path | None = None,
           force_columns: Sequence[str] | None = None, manifest: dict | None = None,
           columns: Sequence[str] | None = None, timestep_s: float | None = None,
           rewrite: bool = False, threads: bool = True,
           compress_trajectory: bool = False, contacts: str | Path | None = None,
           wall_contacts: str | Path | None = None) -> Path:
    """Write the H5MD file `out` of a dump; return its path.

    dump: a dump file, or a glob of one-file-per-frame dumps (`frame_*.txt`).
    force: the wall force series (`fix print` file), if any; `force_columns` names its columns
        when it has no title line.
    manifest: the run's record, stored in /parameters (its scene, timestep, frames per cycle).
    columns: a binary dump's column names (default: the scene's output.dump_columns, else
        id type x y z vx vy vz radius).
    timestep_s: gives frames a time (else the manifest's, else NaN).
    rewrite: write afresh even when `out` exists and could be appended to.
    contacts, wall_contacts: the grain-grain and bulldozer contact dumps (`dump local`), if any;
        they need the timestep (`timestep_s` or the manifest's).
    """
    dump = str(dump)
    _check_dump(dump)
    derived = (manifest or {}).get("derived") or {}
    if columns is None:
        columns = (((manifest or {}).get("scene") or {}).get("output") or {}).get("dump_columns")
    if timestep_s is None:
        timestep_s = derived.get("timestep_s")
    inputs = dict(dump=dump, force=Path(force) if force is not None else None,
                  force_columns=force_columns, manifest=manifest,
                  columns=tuple(columns) if columns else None, timestep_s=timestep_s,
                  contacts={"pair": contacts, "wall": wall_contacts})
    out = Path(out)
    remove_stale(out)  # left by an ingest or analysis killed before it could clean up
    if out.exists() and not rewrite:
        try:
            return _write(inputs, out, compress_trajectory, threads, append=True)
        except (_StaleFile, KeyError, OSError):  # not ours, damaged, or another run's
            pass
    return _write(inputs, out, compress_trajectory, threads, append=False)


def default_output(dump: str | Path) -> Path:
    """Where a bare dump's HDF5 file goes: the dump's name with `.h5` (a glob's fixed prefix)."""
    dump = str(dump)
    paths = _check_dump(dump)
    stem = Path(dump).name.split("*")[0].rstrip("._-") if "*" in dump else paths[0].stem
    return paths[0].with_name(f"{stem or 'dump'}.h5")


def _write(inputs: dict, out: Path, compress: bool, threads: bool, append: bool) -> Path:
    dump, manifest = inputs["dump"], inputs["manifest"]
    scene = (manifest or {}).get("scene")
    with H5MDWriter(out, append=append, timestep_s=inputs["timestep_s"],
                    compress_trajectory=compress) as writer:
        overlap = writer.last_step
        if append and _stored_scene(writer) != _canonical(scene):
            raise _StaleFile
        frames = iter_frames(dump, inputs["columns"], start_step=overlap, threads=threads)
        for frame in frames:
            if overlap is not None:
                # the last stored frame must be the dump's frame at that step
                if frame.step != overlap or not writer.same_frame(writer.n_frames - 1, frame):
                    raise _StaleFile
                overlap = None
                continue
            if frame.natoms == 0:
                warnings.warn(f"{dump}: frame at step {frame.step} holds no atoms; "
                              f"skipped", stacklevel=3)
                continue
            try:
                writer.add_frame(frame)
            except ValueError as exc:
                raise IngestError(f"{dump}: {exc}") from None
        if overlap is not None:
            raise _StaleFile
        if writer.n_frames == 0:
            raise IngestError(f"{dump}: no frame with atoms to ingest")
        for kind, path in inputs["contacts"].items():
            if path is not None:
                _write_contacts(writer, kind, Path(path), append)
        series_columns = None
        if inputs["force"] is not None:
            series = read_force_series(inputs["force"], inputs["force_columns"])
            _write_force(writer, series)
            series_columns = json.dumps([str(c) for c in series.columns])
        derived = (manifest or {}).get("derived", {})
        writer.set_parameters(
            scene=scene, manifest=manifest, force_columns=series_columns,
            frames_per_cycle=derived.get("frames_per_cycle"),
            steps_per_half_cycle=derived.get("steps_per_half_cycle"),
            source_dump=dump,
            source_format="binary" if is_binary(dump) else "text")
    return out


def _write_contacts(writer: H5MDWriter, kind: str, path: Path, append: bool) -> None:
    """The contact frames of `path` up to the last trajectory frame into /contacts/<kind>; when
    appending, only those after the last stored one, which must still be the dump's."""
    if not path.is_file():
        raise IngestError(f"{path}: no such contact dump")
    if writer.timestep_s is None or not np.isfinite(writer.timestep_s):
        raise IngestError(f"{path}: contacts need the run's timestep (the manifest's derived.timestep_s, "
                          "or timestep_s)")
    stored = contact_steps(writer.h5, kind) if append else np.zeros(0, np.int64)
    last = int(stored[-1]) if len(stored) else None
    new: dict[int, pd.DataFrame] = {}
    checked = last is None
    try:
        for step, table in iter_contact_dump(path, kind, start_step=last, stop_step=writer.last_step):
            if step == last:
                old = read_contacts_h5(writer.h5, kind, [last])[last]
                if len(old) != len(table) or not all(np.array_equal(old[c], table[c]) for c in old.columns):
                    raise _StaleFile
                checked = True
            elif step in new:
                raise IngestError(f"{path}: step {step} appears twice: a dump of a restarted or appended run")
            else:
                new[step] = table
    except ContactDumpError as exc:
        raise IngestError(str(exc)) from None
    if not checked:
        raise _StaleFile
    write_contacts_h5(writer.h5, kind, new, writer.timestep_s, append=last is not None)


def _canonical(tree: dict | None) -> str | None:
    return None if tree is None else json.dumps(tree, sort_keys=True, default=str)


def _stored_scene(writer: H5MDWriter) -> str | None:
    stored = writer.parameter_json("scene")
    return None if stored is None else _canonical(json.loads(stored))


def _check_dump(dump: str) -> list[Path]:
    try:
        paths = dump_paths(dump)
    except FileNotFoundError as exc:
        raise IngestError(str(exc)) from None
    for p in paths:
        if not p.is_file():
            raise IngestError(f"{p}: no such dump file")
    return paths


# ---------------------------------------------------------------------------------------------
# wall force series

def read_force_series(path: str | Path, columns: Sequence[str] | None = None) -> pd.DataFrame:
    """The `fix print` series: '#' title lines, then whitespace-separated numbers. Columns are
    named by the last title line when it names them all, else by `columns` when they are as
    many. A last line without its newline (a run still writing) is dropped with a warning."""
    path = Path(path)
    raw = path.read_bytes()
    if raw and not raw.endswith(b"\n"):
        warnings.warn(f"{path}: the last line is incomplete and was dropped", stacklevel=2)
        raw = raw[:raw.rfind(b"\n") + 1]
    lines = raw.decode("ascii", "replace").splitlines()
    titles = [line.lstrip("#").split() for line in lines if line.startswith("#")]
    title = titles[-1] if titles else None
    rows = [line for line in lines if line.strip() and not line.startswith("#")]
    if not rows:
        names = title or list(columns or ("step",))
        return pd.DataFrame({n: pd.Series(dtype=np.int64 if n == "step" else np.float64)
                             for n in names})
    try:
        table = pd.read_csv(io.StringIO("\n".join(rows)), sep=r"\s+", header=None,
                            dtype=np.float64, engine="c")
    except (ValueError, pd.errors.ParserError) as exc:
        raise IngestError(f"{path}: not a series of numbers ({exc})") from None
    if title and len(title) == table.shape[1]:
        table.columns = title
    elif columns is not None and table.shape[1] == len(columns):
        table.columns = list(columns)
    else:
        raise IngestError(f"{path}: {table.shape[1]} columns and no title line naming them")
    if "step" not in table.columns:
        raise IngestError(f"{path}: no `step` column among {' '.join(table.columns)}")
    if table.isna().to_numpy().any():
        raise IngestError(f"{path}: lines with missing values")
    table["step"] = table["step"].astype(np.int64)
    return table


def _write_force(writer: H5MDWriter, series: pd.DataFrame) -> None:
    if series.empty:  # nothing yet; an empty observable would also stop MDAnalysis' reader
        return
    if len(series) < writer.n_frames:
        warnings.warn(f"{len(series)} wall force samples for {writer.n_frames} frames: "
                      f"MDAnalysis' H5MD reader, which reads observables frame by frame, "
                      f"will fail on this file", stacklevel=3)
    step = series["step"].to_numpy()
    time = series["time_s"].to_numpy() if "time_s" in series else None
    forces = [c for c in ("P_N", "Fz_N") if c in series]
    if forces:
        writer.set_observable("wall_force", step, series[forces].to_numpy(), time=time,
                              unit="N", columns=json.dumps(forces))
    others = [c for c in series.columns if c not in ("step", "time_s", *forces)]
    for column in others:
        name = "wall_position" if column == "wall_x_m" else column
        unit = next((u for s, u in _UNIT_SUFFIXES.items() if column.endswith(s)), None)
        writer.set_observable(name, step, series[column].to_numpy(), time=time, unit=unit,
                              columns=json.dumps([column]))
