"""Contact forces of a run: LIGGGHTS `dump local` files in, per-frame tables out, and their HDF5 layout.

A run with `output.contacts = true` writes, at every strobe step, `contacts.dump` (grain-grain
contacts, `compute pair/gran/local id pos force force_normal force_tangential delta contactPoint`)
and `wall_contacts.dump` (grain-bulldozer contacts, `compute wall/gran/local id pos force
force_normal force_tangential delta`). Each frame becomes a pandas DataFrame, one row per
contact, SI units (m, N), integer ids as int64, every other column float64.

Facts checked on Debian's LIGGGHTS 3.8.0 (a 152-grain in-plane pile, one cycle):
- The columns come in a fixed order whatever the order of the keywords: pos, id, force,
  force_normal, force_tangential, delta, contactPoint (the documentation puts contactPoint
  before delta: it is after). Only one `pair/gran/local` compute is allowed per run.
- Pair rows (22 values): x, y, z of grain i; x, y, z of grain j; id i, id j, a periodic flag;
  the force on grain i from grain j (it points from j to i for a repulsive contact); its part
  along the line of centres and the rest; the overlap; the contact point, which lies on the
  line of centres at 0.45-0.55 of the way from i to j. Each contact is listed once; id i is not
  always the smaller id.
- Wall rows (19 values): the contact point on the wall, then the grain centre; mesh id (0, the
  bulldozer), triangle id, grain id; the force on the grain from the wall (+x when the wall
  pushes); its normal and tangential parts; the overlap. The contactPoint keyword gives zeros
  for walls, so the deck leaves it out. Primitive walls (floor, far wall, plates) are not
  covered: `wall/gran/local` reads the mesh wall fix only and warns about the others.
- The sum of the wall rows' x force at a strobe step equals the stress module's P in
  `wall_force.txt` at the same step within 0.2% (0.11156 N against 0.11156 N at the pushed
  extreme of a 509-grain pile); their z force matched Fz in that run, not in a 152-grain one
  (0.0019 N against 0.0015 N).
- Writing the contacts does not change the run: strobe dump and wall force are bit-identical
  with and without them.
- Values are written with LIGGGHTS' default `%g` (6 significant digits).

HDF5 layout, under `/contacts/<kind>` with kind `pair` or `wall`:

    step      int64 (F,)       the strobe steps, increasing
    time      float64 (F,)     step * timestep, in s (attribute `unit` = "s")
    count     int64 (F,)       rows of each frame
    frames/   one dataset per frame, named by its index "000000", "000001", ...: a compound
              (structured) table of count[k] rows with the columns of PAIR_COLUMNS or
              WALL_COLUMNS; attributes `step` and `time`

The group carries `columns` (the column names in order) and `units` (one unit string per
column, "1" for ids). Any HDF5 tool reads a frame as a table: `f["/contacts/pair/frames/000003"][:]`.
"""
from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path

import h5py
import numpy as np
import pandas as pd

from ..errors import DumpFormatError

PAIR_COLUMNS = ("x_i", "y_i", "z_i", "x_j", "y_j", "z_j", "id_i", "id_j", "periodic",
                "fx", "fy", "fz", "fnx", "fny", "fnz", "ftx", "fty", "ftz", "overlap_m", "cx", "cy", "cz")
WALL_COLUMNS = ("cx", "cy", "cz", "x", "y", "z", "mesh", "triangle", "id",
                "fx", "fy", "fz", "fnx", "fny", "fnz", "ftx", "fty", "ftz", "overlap_m")
# as written in the tables: the periodic flag is dropped (the box is not periodic)
PAIR_TABLE_COLUMNS = tuple(c for c in PAIR_COLUMNS if c != "periodic")
WALL_TABLE_COLUMNS = WALL_COLUMNS
INTEGER_COLUMNS = frozenset({"id_i", "id_j", "id", "mesh", "triangle"})
KINDS = {"pair": (PAIR_COLUMNS, PAIR_TABLE_COLUMNS), "wall": (WALL_COLUMNS, WALL_TABLE_COLUMNS)}

_HEADER = re.compile(
    rb"ITEM: TIMESTEP\s*\n\s*(\d+)\s*\nITEM: NUMBER OF ENTRIES\s*\n\s*(\d+)\s*\n"
    rb"ITEM: BOX BOUNDS[^\n]*\n[^\n]*\n[^\n]*\n[^\n]*\nITEM: ENTRIES([^\n]*)\n")


class ContactDumpError(DumpFormatError):
    """A contact dump or an HDF5 contact group that does not have the expected layout."""


def _unit(column: str) -> str:
    if column in INTEGER_COLUMNS:
        return "1"
    return "N" if column.startswith("f") else "m"


def _kind(kind: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    if kind not in KINDS:
        raise ContactDumpError(f"kind {kind!r} is not a contact kind: must be one of {', '.join(KINDS)}")
    return KINDS[kind]


def _table(values: np.ndarray, dump_columns: tuple[str, ...], table_columns: tuple[str, ...]) -> pd.DataFrame:
    index = {c: k for k, c in enumerate(dump_columns)}
    data = {}
    for c in table_columns:
        col = values[:, index[c]]
        data[c] = np.rint(col).astype(np.int64) if c in INTEGER_COLUMNS else col
    return pd.DataFrame(data)


def iter_contact_dump(path: str | Path, kind: str, start_step: int | None = None,
                      stop_step: int | None = None) -> Iterator[tuple[int, pd.DataFrame]]:
    """Frames of a `dump local` file of contacts, as (step, table), in file order.

    kind: "pair" (contacts.dump) or "wall" (wall_contacts.dump). start_step, stop_step: only
    the frames with start_step <= step <= stop_step are parsed (the others are skipped at the
    cost of finding their headers). Raises ContactDumpError for a frame whose column count is
    not the one of its kind, or that ends before its rows do.
    """
    dump_columns, table_columns = _kind(kind)
    path = Path(path)
    data = path.read_bytes()
    headers = list(_HEADER.finditer(data))
    if data.strip() and not headers:
        raise ContactDumpError(f"{path}: no `ITEM: TIMESTEP ... ITEM: ENTRIES` frame header found: not a dump local file")
    for k, m in enumerate(headers):
        step, n = int(m.group(1)), int(m.group(2))
        if (start_step is not None and step < start_step) or (stop_step is not None and step > stop_step):
            continue
        names = m.group(3).split()
        if len(names) != len(dump_columns):
            raise ContactDumpError(f"{path}: frame at step {step} has {len(names)} columns; a {kind} contact dump "
                                   f"written by the deck has {len(dump_columns)} ({', '.join(dump_columns)})")
        end = headers[k + 1].start() if k + 1 < len(headers) else len(data)
        values = np.array(data[m.end():end].split(), dtype=np.float64)
        if values.size != n * len(dump_columns):
            raise ContactDumpError(f"{path}: frame at step {step} holds {values.size} values where its header "
                                   f"announces {n} rows of {len(dump_columns)}: the file is incomplete or corrupt")
        yield step, _table(values.reshape(n, len(dump_columns)), dump_columns, table_columns)


def read_contact_dump(path: str | Path, kind: str) -> dict[int, pd.DataFrame]:
    """Every frame of a contact dump, keyed by step (increasing); see `iter_contact_dump`."""
    frames: dict[int, pd.DataFrame] = {}
    for step, table in iter_contact_dump(path, kind):
        if step in frames:
            raise ContactDumpError(f"{path}: step {step} appears twice: a dump of a restarted or appended run")
        frames[step] = table
    return dict(sorted(frames.items()))


@contextmanager
def _h5(target, mode: str):
    if isinstance(target, (h5py.File, h5py.Group)):
        yield target
    else:
        with h5py.File(target, mode) as f:
            yield f


def write_contacts_h5(target, kind: str, frames: Mapping[int, pd.DataFrame], timestep_s: float,
                      compression: str | None = "gzip", append: bool = False) -> None:
    """Write contact tables under /contacts/<kind>; see the module doc.

    target: an open h5py File or Group (written into), or a path (opened in append mode).
    frames: tables keyed by step, with at least the columns of the kind's table.
    timestep_s: the run's timestep, to give each frame its time = step * timestep_s.
    append: add the frames after those stored (every new step must come after the last one
        stored); otherwise an existing group is replaced.
    """
    _, table_columns = _kind(kind)
    if not (np.isfinite(timestep_s) and timestep_s > 0):
        raise ContactDumpError(f"timestep_s = {timestep_s!r}: must be a finite number > 0 (s)")
    steps = np.array(sorted(frames), dtype=np.int64)
    dtype = np.dtype([(c, np.int64 if c in INTEGER_COLUMNS else np.float64) for c in table_columns])
    counts = np.array([len(frames[int(s)]) for s in steps], dtype=np.int64)
    with _h5(target, "a") as f:
        root = f.require_group("contacts")
        if append and kind in root:
            g = root[kind]
            stored = g["step"][:]
            if len(stored) and len(steps) and steps[0] <= stored[-1]:
                raise ContactDumpError(f"/contacts/{kind}: cannot append step {steps[0]}, which does not come "
                                       f"after step {stored[-1]}, the last one stored")
            first = len(stored)
            for name, data in (("step", steps), ("time", steps * float(timestep_s)), ("count", counts)):
                g[name].resize(first + len(data), axis=0)
                g[name][first:] = data
            fg = g["frames"]
        else:
            if kind in root:
                del root[kind]
            g = root.create_group(kind)
            g.attrs["columns"] = list(table_columns)
            g.attrs["units"] = [_unit(c) for c in table_columns]
            g.create_dataset("step", data=steps, maxshape=(None,), chunks=(1024,))
            g.create_dataset("time", data=steps * float(timestep_s), maxshape=(None,),
                             chunks=(1024,)).attrs["unit"] = "s"
            g.create_dataset("count", data=counts, maxshape=(None,), chunks=(1024,))
            fg = g.create_group("frames")
            first = 0
        for k, step in enumerate(steps, start=first):
            table = frames[int(step)]
            missing = [c for c in table_columns if c not in table]
            if missing:
                raise ContactDumpError(f"{kind} contact table at step {step} lacks the columns {', '.join(missing)}")
            rec = np.empty(len(table), dtype=dtype)
            for c in table_columns:
                rec[c] = np.asarray(table[c])
            ds = fg.create_dataset(f"{k:06d}", data=rec, compression=compression if len(rec) else None)
            ds.attrs["step"] = int(step)
            ds.attrs["time"] = float(step) * float(timestep_s)


def read_contacts_h5(source, kind: str, steps=None) -> dict[int, pd.DataFrame]:
    """Contact tables from /contacts/<kind>, keyed by step; `steps` selects some of them.

    source: an open h5py File or Group, or a path (opened read-only).
    """
    _kind(kind)
    with _h5(source, "r") as f:
        name = f"contacts/{kind}"
        if name not in f:
            raise ContactDumpError(f"{getattr(f, 'filename', source)}: no group /{name}: "
                                   "the run was ingested without contacts (scene key output.contacts)")
        g = f[name]
        all_steps = g["step"][:]
        wanted = all_steps if steps is None else np.asarray(steps, dtype=np.int64).ravel()
        where = {int(s): k for k, s in enumerate(all_steps)}
        absent = [int(s) for s in wanted if int(s) not in where]
        if absent:
            raise ContactDumpError(f"steps {absent} are not in /{name} (it holds steps {all_steps.tolist()})")
        return {int(s): pd.DataFrame(g["frames"][f"{where[int(s)]:06d}"][:]) for s in wanted}


def contact_steps(source, kind: str) -> np.ndarray:
    """The steps stored under /contacts/<kind> (empty when the file has no such group)."""
    _kind(kind)
    with _h5(source, "r") as f:
        name = f"contacts/{kind}"
        return f[name]["step"][:] if name in f else np.zeros(0, dtype=np.int64)
