"""H5MD 1.1 files of dump frames (h5py): one particles group `trajectory`, observables and the
run's parameters, in SI units. `H5MDWriter` writes them, `load` reads one into a `Run`.

Layout (F frames, N grains ordered by id, T force samples)::

    /h5md                       version = [1, 1]; author/name; creator/name, creator/version
    /particles/trajectory
        box                     dimension = 3, boundary = none|periodic per axis
            edges/{step, time, value (F, 3)}      box lengths hi - lo, m
            offset/{step, time, value (F, 3)}     lower corner lo, m (LIGGGHTS boxes need not
                                                  start at 0; not part of H5MD 1.1)
        position/{step (F,), time (F,), value (F, N, 3)}   m
        velocity/{step, time, value (F, N, 3)}   m s-1, when the dump has vx vy vz
        id/{step, time, value (F, N)}            int64, -1 where a grain is missing
        species/{step, time, value (F, N)}       LIGGGHTS atom type, int64
        radius/{step, time, value (F, N)}        m
        (force, image, angular_velocity, mass, any other dump column the same way)
    /observables/<name>/{step (T,), time (T,), value (T, ...)}
    /parameters                 attributes; scene/ and manifest/ as groups of attributes,
                                each with a `json` attribute holding the whole dict

`step` and `time` of every particle element (and of the box) are hard links to position's.
Vectors (position, velocity) are chunked by frame and stored raw unless
`compress_trajectory`: full-precision doubles shrink by only some 15% under shuffle + deflate,
at a few tens of MB/s. Per-grain scalars (id, species, radius) are chunked by blocks of frames
(about 256 kB) and compressed (shuffle + deflate), each distinct chunk once: they rarely
change. Units are in `unit` attributes, except that position and box carry
`length_unit = "m"` instead: MDAnalysis' H5MD reader rejects any length unit it does not
know, "m" included, even with `convert_units=False`. Files need HDF5 1.10 or later to read.

The file is written under a temporary name in the same folder and renamed when complete; when
appending, the existing file is copied first, so a crash never leaves a partial file under the
real name.
"""

from __future__ import annotations

import getpass
import json
import operator
import os
import shutil
import zlib
from dataclasses import dataclass, field
from functools import cached_property
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING

import h5py
import numpy as np
import pandas as pd

from .contacts import KINDS as CONTACT_KINDS
from .contacts import contact_steps as _contact_steps
from .contacts import read_contacts_h5

if TYPE_CHECKING:
    from .dumps import Frame

TRAJECTORY = "particles/trajectory"
TWO_PI = 2 * np.pi
VECTORS = {"position": ("x", "y", "z"), "velocity": ("vx", "vy", "vz"),
           "force": ("fx", "fy", "fz"), "image": ("ix", "iy", "iz"),
           "angular_velocity": ("omegax", "omegay", "omegaz")}
SCALARS = {"id": "id", "species": "type", "radius": "radius", "mass": "mass"}
UNITS = {"velocity": "m s-1", "force": "N", "angular_velocity": "rad s-1", "radius": "m",
         "mass": "kg"}
DEFLATE_LEVEL = 1  # of chunks compressed while writing: 3-4x faster than 4, ~10% larger
SCALAR_CHUNK_BYTES = 256 << 10  # per-grain scalars (id, species, radius): frames per chunk
_MAX_BLOCK = 64
_GROW = 64  # frames added to a full dataset's extent: this many, or as many as it holds
LIBVER = ("v110", "latest")  # HDF5 >= 1.10 readers; its chunk index takes appends in O(1)


class H5MDWriter:
    """Write frames and series to an H5MD file; use as a context manager.

    >>> with H5MDWriter("run.h5", timestep_s=1e-5) as out:
    ...     for frame in iter_frames("strobe.dump"):
    ...         out.add_frame(frame)
    ...     out.set_observable("wall_force", steps, forces, unit="N")

    append: add frames to an existing file (its grains must be those of the new frames).
    timestep_s: time = step * timestep_s; NaN when unknown (taken from the file when appending).
    """

    def __init__(self, path: str | Path, *, append: bool = False, timestep_s: float | None = None,
                 author: str | None = None, compress_trajectory: bool = False):
        self.path = Path(path)
        self._tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        self._compress_all = compress_trajectory
        if append:
            shutil.copyfile(self.path, self._tmp)
            try:
                self._file = h5py.File(self._tmp, "r+")
                self._load_state(timestep_s)
            except BaseException:
                self.abort()
                raise
        else:
            try:  # an interrupt here must not leave the temporary behind either
                self._file = h5py.File(self._tmp, "w", libver=LIBVER)
                self._write_metadata(author)
            except BaseException:
                self.abort()
                raise
            self.timestep_s = timestep_s
            self._n = 0
            self._elements: dict[str, _Element] = {}
            self._set_ids(None)
            self._steps: list[int] = []
            self._edges: list[np.ndarray] = []  # box lengths and lower corners per frame
            self._offset: list[np.ndarray] = []

    # -- state --------------------------------------------------------------------------------

    @property
    def n_frames(self) -> int:
        return self._n

    @property
    def last_step(self) -> int | None:
        return self._steps[-1] if self._steps else None

    @property
    def h5(self) -> h5py.File:
        """The file being written (its temporary copy), for groups beside the trajectory."""
        return self._file

    def _write_metadata(self, author: str | None) -> None:
        h5md = self._file.create_group("h5md")
        h5md.attrs["version"] = np.array([1, 1], np.int32)
        h5md.create_group("author").attrs["name"] = _fixed(author or _user())
        creator = h5md.create_group("creator")
        creator.attrs["name"] = _fixed("embankment")
        creator.attrs["version"] = _fixed(_version())

    def _load_state(self, timestep_s: float | None) -> None:
        traj = self._file[TRAJECTORY]
        self._elements = {name: _Element(traj[name]["value"]) for name in traj if name != "box"}
        self._n = self._elements["position"].ds.shape[0]
        self._set_ids(traj["id/value"][0] if "id" in self._elements else None)
        self._steps = [int(s) for s in traj["position/step"][:]]
        self._edges = list(traj["box/edges/value"][:])
        self._offset = list(traj["box/offset/value"][:])
        stored = self._file["parameters"].attrs.get("timestep_s") if "parameters" in self._file \
            else None
        self.timestep_s = timestep_s if timestep_s is not None else stored

    # -- frames -------------------------------------------------------------------------------

    def add_frame(self, frame: Frame) -> None:
        """Append one frame; its grains must be those of the first frame (or a subset, the
        missing ones stored as NaN with id -1)."""
        if frame.tilt is not None:
            raise ValueError(f"frame at step {frame.step}: triclinic boxes are not supported")
        if self._steps and frame.step <= self._steps[-1]:
            raise ValueError(f"frame at step {frame.step} does not come after step "
                             f"{self._steps[-1]}, the last one written")
        if not self._elements:
            self._create(frame)
        slots = self._slots(frame)
        for element in self._elements.values():
            element.put(self._n, element.values(frame, slots))
        self._steps.append(int(frame.step))
        box = np.asarray(frame.box, np.float64)
        self._edges.append(box[:, 1] - box[:, 0])
        self._offset.append(box[:, 0])
        self._n += 1

    def same_frame(self, index: int, frame: Frame) -> bool:
        """Whether stored frame `index` has the step, grains and positions of `frame`."""
        if self._steps[index] != frame.step:
            return False
        try:
            slots = self._slots(frame)
        except ValueError:
            return False
        position = self._elements["position"]
        return np.array_equal(position.ds[index], position.values(frame, slots), equal_nan=True)

    def parameter_json(self, key: str) -> str | None:
        """The JSON text of /parameters/<key> (scene, manifest) as stored, or None."""
        node = self._file.get(f"parameters/{key}")
        return None if node is None else node.attrs.get("json")

    def _create(self, frame: Frame) -> None:
        if "id" not in frame.columns or not all(c in frame.columns for c in VECTORS["position"]):
            raise ValueError(f"frame at step {frame.step} has columns "
                             f"{' '.join(frame.columns)}; id, x, y and z are needed")
        n = frame.natoms
        if n == 0:
            raise ValueError(f"frame at step {frame.step} holds no atoms")
        traj = self._file.require_group(TRAJECTORY)
        step = traj.create_dataset("position/step", (0,), np.int64, maxshape=(None,),
                                   chunks=(1024,))
        time = traj.create_dataset("position/time", (0,), np.float64, maxshape=(None,),
                                   chunks=(1024,))
        time.attrs["unit"] = "s"
        used = set()
        elements: dict[str, tuple[str, ...]] = {}
        for name, cols in VECTORS.items():
            if all(c in frame.columns for c in cols):
                elements[name] = cols
                used.update(cols)
        for name, col in SCALARS.items():
            if col in frame.columns:
                elements[name] = (col,)
                used.add(col)
        for col in frame.columns:
            if col not in used:
                elements[col] = (col,)
        for name, cols in elements.items():
            vector = len(cols) > 1
            integer = all(frame.columns[c].dtype.kind in "iu" for c in cols)
            dtype = np.int64 if integer else np.float64
            shape = (n, 3) if vector else (n,)
            compressed = not vector or self._compress_all
            block = 1 if vector else max(1, min(_MAX_BLOCK, SCALAR_CHUNK_BYTES // (8 * n)))
            ds = traj.create_dataset(
                f"{name}/value", (0, *shape), dtype, maxshape=(None, *shape),
                chunks=(block, *shape), fillvalue=-1 if integer else np.nan,
                **({"shuffle": True, "compression": "gzip",
                    "compression_opts": DEFLATE_LEVEL} if compressed else {}))
            ds.attrs["columns"] = json.dumps(list(cols))
            if name == "position":
                ds.attrs["length_unit"] = "m"
            elif name in UNITS:
                ds.attrs["unit"] = UNITS[name]
            if name != "position":
                traj[f"{name}/step"], traj[f"{name}/time"] = step, time
            self._elements[name] = _Element(ds)
        box = traj.create_group("box")
        box.attrs["dimension"] = np.int32(3)
        box.attrs["boundary"] = np.array(["periodic" if c == "pp" else "none"
                                          for c in frame.boundary], dtype="S8")
        box.attrs["codes"] = np.array(frame.boundary, dtype="S2")  # LIGGGHTS' own flags
        for part in ("edges", "offset"):
            value = box.create_dataset(f"{part}/value", (0, 3), np.float64, maxshape=(None, 3),
                                       chunks=(1024, 3))
            value.attrs["length_unit"] = "m"
            box[f"{part}/step"], box[f"{part}/time"] = step, time
        self._set_ids(np.asarray(frame.columns["id"], np.int64).copy())

    def _set_ids(self, ids: np.ndarray | None) -> None:
        """The grains of the file, in id order: those of its first frame."""
        self._ids = ids
        self._ids_raw = None if ids is None else ids.astype(np.int64).tobytes()

    def _slots(self, frame: Frame) -> np.ndarray | None:
        ids = frame.columns["id"]
        if self._ids is None or (len(ids) == len(self._ids) and
                                 ids.astype(np.int64, copy=False).tobytes() == self._ids_raw):
            return None
        slots = np.searchsorted(self._ids, ids)
        slots = np.minimum(slots, len(self._ids) - 1)
        if len(ids) > len(self._ids) or not np.array_equal(self._ids[slots], ids):
            raise ValueError(f"frame at step {frame.step} holds grains that the first frame "
                             f"does not ({len(ids)} grains, {len(self._ids)} before); the file "
                             f"stores one fixed set of grains")
        return slots

    # -- series and parameters ----------------------------------------------------------------

    def set_observable(self, name: str, step, value, *, time=None, unit: str | None = None,
                       **attrs) -> None:
        """Store (replacing) a time series under /observables/<name>; `time` defaults to
        step * timestep_s."""
        step = np.asarray(step, np.int64)
        value = np.asarray(value)
        time = self._times(step) if time is None else np.asarray(time, np.float64)
        path = f"observables/{name}"
        if path in self._file:
            del self._file[path]
        group = self._file.create_group(path)
        _series(group, "step", step)
        _series(group, "time", time).attrs["unit"] = "s"
        ds = _series(group, "value", value)
        if unit:
            ds.attrs["unit"] = unit
        for key, item in attrs.items():
            ds.attrs[key] = item

    def set_parameters(self, scene: dict | None = None, manifest: dict | None = None,
                       **attrs) -> None:
        """Store (replacing) /parameters: scalar `attrs`, and the scene and manifest dicts."""
        if "parameters" in self._file:
            del self._file["parameters"]
        params = self._file.create_group("parameters")
        if self.timestep_s is not None:
            attrs.setdefault("timestep_s", float(self.timestep_s))
        for key, value in attrs.items():
            if value is not None:
                _set_attr(params, key, value)
        for key, tree in (("scene", scene), ("manifest", manifest)):
            if tree is not None:
                group = params.create_group(key)
                group.attrs["json"] = json.dumps(tree, default=str)
                _write_tree(group, tree)

    def _times(self, steps: np.ndarray) -> np.ndarray:
        dt = np.nan if self.timestep_s is None else float(self.timestep_s)
        return np.asarray(steps, np.float64) * dt

    # -- end ----------------------------------------------------------------------------------

    def close(self) -> Path:
        """Finish the file and move it to its real name; return that path."""
        if self._elements:
            n = self._n
            for element in self._elements.values():
                element.finish(n)
                element.ds.resize(n, axis=0)
            traj = self._file[TRAJECTORY]
            steps = np.array(self._steps, np.int64)
            for path, data in (("position/step", steps), ("position/time", self._times(steps)),
                               ("box/edges/value", np.reshape(self._edges, (n, 3))),
                               ("box/offset/value", np.reshape(self._offset, (n, 3)))):
                traj[path].resize(n, axis=0)
                traj[path][:] = data
        self._file.close()
        os.replace(self._tmp, self.path)
        return self.path

    def abort(self) -> None:
        """Drop the temporary file; the file under the real name is left as it was."""
        try:
            if getattr(self, "_file", None) is not None:
                self._file.close()
        except OSError:
            pass  # it cannot be flushed (a full disk): it is dropped anyway
        finally:
            self._tmp.unlink(missing_ok=True)

    def __enter__(self) -> H5MDWriter:
        return self

    def __exit__(self, kind, exc, tb) -> None:
        if kind is None:
            try:
                self.close()
            except BaseException:  # e.g. a full disk when HDF5 flushes at close
                self.abort()
                raise
        else:
            self.abort()



class _Element:
    """One per-frame dataset, written around HDF5's chunk cache: whole chunks go in with
    direct writes, compressed here, and a chunk equal to the previous one reuses its
    compressed bytes (ids, types and radii rarely change). Vectors have one frame per chunk;
    scalars `block` frames per chunk, so that a constant column costs almost nothing: a row
    equal to the one before it is kept as that same bytes object, so a chunk made of the
    previous chunk's rows is known unchanged without joining or comparing its bytes."""

    def __init__(self, ds: h5py.Dataset):
        self.ds = ds
        self.columns = tuple(json.loads(ds.attrs["columns"]))
        self.dtype = ds.dtype
        self.item_shape = ds.shape[1:]
        self.fill = ds.fillvalue
        self.compressed = ds.compression is not None
        self.capacity = ds.shape[0]
        self.block = ds.chunks[0]
        self.zeros = (0,) * len(self.item_shape)
        self._last: tuple[bytes, bytes] | None = None  # last chunk, raw and compressed
        self._rows: list[bytes] = []  # frames of the chunk being filled
        self._written: list[bytes] = []  # frames of the last chunk written
        stored = ds.shape[0]
        if self.block > 1 and stored % self.block:  # appending into a partly filled chunk
            self._rows = [row.tobytes() for row in ds[stored - stored % self.block:stored]]

    def values(self, frame: Frame, slots: np.ndarray | None) -> np.ndarray:
        missing = [c for c in self.columns if c not in frame.columns]
        if missing:
            raise ValueError(f"frame at step {frame.step} lacks the column(s) "
                             f"{' '.join(missing)} of the earlier frames")
        values = frame.vectors(*self.columns) if len(self.columns) > 1 \
            else frame.columns[self.columns[0]]
        if slots is not None:
            full = np.full(self.item_shape, self.fill, self.dtype)
            full[slots] = values
            values = full
        return values

    def put(self, k: int, values: np.ndarray) -> None:
        if k >= self.capacity:
            self.capacity = k + max(_GROW, k)  # O(log n) resizes, trimmed in `close`
            self.ds.resize(self.capacity, axis=0)
        if values.shape != self.item_shape:
            raise ValueError(f"{self.ds.name}: a frame of shape {values.shape}, "
                             f"{self.item_shape} expected")
        if self.block == 1:
            data = np.ascontiguousarray(values, dtype=self.dtype)
            self.ds.id.write_direct_chunk((k, *self.zeros),
                                          self._compress(data) if self.compressed else data)
            return
        j = k % self.block
        if j == 0:
            self._rows = []
        row = values.astype(self.dtype, copy=False).tobytes()
        before = self._rows[-1] if self._rows else self._written[-1] if self._written else None
        self._rows.append(before if row == before else row)
        if j == self.block - 1:
            self._write_block(k - j)

    def finish(self, n: int) -> None:
        """Write the last, partly filled chunk of `n` frames."""
        if self.block > 1 and n % self.block:
            self._write_block(n - n % self.block)

    def _write_block(self, first: int) -> None:
        rows, written = self._rows, self._written
        if len(rows) == len(written) == self.block and all(map(operator.is_, rows, written)):
            chunk = self._last[1]  # the previous chunk's rows again
        else:
            fill = np.full(self.item_shape, self.fill, self.dtype).tobytes()
            chunk = self._compress(b"".join(rows) + fill * (self.block - len(rows)))
        self.ds.id.write_direct_chunk((first, *self.zeros), chunk)
        self._written = rows

    def _compress(self, data) -> bytes:
        """HDF5's shuffle then deflate filters, applied here."""
        raw = data if isinstance(data, bytes) else data.tobytes()
        if self._last is None or self._last[0] != raw:
            shuffled = np.frombuffer(raw, np.uint8).reshape(-1, self.dtype.itemsize).T
            self._last = (raw, zlib.compress(shuffled.tobytes(), DEFLATE_LEVEL))
        return self._last[1]


def _series(group: h5py.Group, name: str, data: np.ndarray) -> h5py.Dataset:
    """A compressed time series, extendable (an empty one too)."""
    rows = min(max(len(data), 1), 65536)
    return group.create_dataset(name, data=data, maxshape=(None, *data.shape[1:]),
                                chunks=(rows, *data.shape[1:]), compression="gzip",
                                shuffle=True)


def _fixed(text: str) -> np.bytes_:
    """A fixed-length string attribute, as H5MD asks for in /h5md."""
    return np.bytes_(text.encode("utf-8"))


def _user() -> str:
    try:
        return getpass.getuser()
    except (KeyError, OSError):
        return "unknown"


def _version() -> str:
    try:
        return metadata.version("embankment")
    except metadata.PackageNotFoundError:
        return "unknown"


def _set_attr(group: h5py.Group, key: str, value) -> None:
    """Numbers, strings, booleans and flat lists of one kind as attributes; anything else as
    its JSON text."""
    if isinstance(value, (bool, int, float, str, np.generic)):
        group.attrs[key] = value
        return
    if isinstance(value, (list, tuple)) and value:
        kinds = {type(v) for v in value}
        if kinds <= {int, float} or kinds == {str} or kinds == {bool}:
            group.attrs[key] = list(value)
            return
    group.attrs[key] = json.dumps(value, default=str)


def _write_tree(group: h5py.Group, tree: dict) -> None:
    for key, value in tree.items():
        key = str(key).replace("/", "_")
        if isinstance(value, dict):
            _write_tree(group.create_group(key), value)
        elif value is not None:
            _set_attr(group, key, value)


# ---------------------------------------------------------------------------------------------
# reading

@dataclass
class Run:
    """A run's frames and series, SI units; grains ordered by id.

    positions, velocities: (frames, grains, 3), m and m/s (velocities None if not dumped).
    ids, species, radius: (grains,), as at the first frame (the `frames` table has every
        frame's); species is LIGGGHTS' atom type.
    step, time: (frames,), time in s. box: (frames, 3, 2), lo and hi per axis, m.
    frames_per_cycle, steps_per_cycle: None when the file does not say. Phase 0 (pulled back)
        is at step 0, where the wall starts moving.
    force: the wall force series, columns step, time_s, wall_x_m, P_N, Fz_N (those present,
        and any other series), cycle and phase (rad in [0, 2 pi), 0 = pulled back).
    elements: every per-frame array of the file by its H5MD name (position, id, radius, ...).
    """

    path: Path
    step: np.ndarray
    time: np.ndarray
    positions: np.ndarray
    velocities: np.ndarray | None
    ids: np.ndarray
    species: np.ndarray | None
    radius: np.ndarray | None
    box: np.ndarray
    frames_per_cycle: int | None
    steps_per_cycle: int | None
    force: pd.DataFrame
    scene: dict | None = None
    manifest: dict | None = None
    elements: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    @property
    def n_frames(self) -> int:
        return self.positions.shape[0]

    @property
    def n_grains(self) -> int:
        return self.positions.shape[1]

    @property
    def cycle(self) -> np.ndarray | None:
        """Cycle of each frame (0, 0, 1, 1, ... with two frames per cycle)."""
        return None if self.steps_per_cycle is None else cycle_phase(
            self.step, self.steps_per_cycle)[0]

    @property
    def phase(self) -> np.ndarray | None:
        """Phase of each frame, rad (0 pulled back, pi pushed)."""
        return None if self.steps_per_cycle is None else cycle_phase(
            self.step, self.steps_per_cycle)[1]

    @cached_property
    def contact_steps(self) -> dict[str, np.ndarray]:
        """The steps that have contact tables, per kind ("pair", "wall"), read from the file;
        empty arrays when the run was ingested without contacts."""
        if not Path(self.path).is_file():
            return {kind: np.zeros(0, np.int64) for kind in CONTACT_KINDS}
        with h5py.File(self.path, "r") as f:
            return {kind: _contact_steps(f, kind) for kind in CONTACT_KINDS}

    @property
    def has_contacts(self) -> bool:
        return bool(len(self.contact_steps["pair"]))

    def contacts(self, frame: int, kind: str = "pair") -> pd.DataFrame:
        """The contact table of frame `frame` (an index into `step`), read from the file on
        demand: one row per contact, columns of `analysis.io.contacts` (SI: m, N). kind "pair"
        (grain-grain, force on grain i from j) or "wall" (bulldozer, force on the grain).
        Raises ContactDumpError when that frame's step has no table."""
        return read_contacts_h5(self.path, kind, [int(self.step[frame])])[int(self.step[frame])]

    @cached_property
    def frames(self) -> pd.DataFrame:
        """Long table, one row per grain and frame: frame, step, time, id, species, x, y, z,
        vx, vy, vz, radius (those stored); grains missing from a frame are left out."""
        f, n = self.positions.shape[:2]
        table = {"frame": np.repeat(np.arange(f), n), "step": np.repeat(self.step, n),
                 "time": np.repeat(self.time, n)}
        for name, column in (("id", "id"), ("species", "species")):
            if name in self.elements:
                table[column] = self.elements[name].reshape(-1)
        for k, axis in enumerate("xyz"):
            table[axis] = self.positions[:, :, k].reshape(-1)
        if self.velocities is not None:
            for k, axis in enumerate("xyz"):
                table["v" + axis] = self.velocities[:, :, k].reshape(-1)
        if "radius" in self.elements:
            table["radius"] = self.elements["radius"].reshape(-1)
        frame = pd.DataFrame(table)
        return frame[frame["id"] >= 0].reset_index(drop=True) if "id" in frame else frame


def cycle_phase(step, steps_per_cycle: int) -> tuple[np.ndarray, np.ndarray]:
    """Cycle number and phase (rad) of steps; the motion starts at step 0, pulled back."""
    cycle, within = np.divmod(np.asarray(step, np.int64), int(steps_per_cycle))
    return cycle, TWO_PI * within / steps_per_cycle


def load(path: str | Path) -> Run:
    """Read an H5MD file written by `ingest`."""
    path = Path(path)
    with h5py.File(path, "r") as f:
        if TRAJECTORY not in f:
            raise ValueError(f"{path}: no /{TRAJECTORY} group; not a file written by ingest")
        traj = f[TRAJECTORY]
        elements = {name: traj[name]["value"][()] for name in traj if name != "box"}
        step = traj["position/step"][()]
        time = traj["position/time"][()]
        lo = traj["box/offset/value"][()] if "offset" in traj["box"] else np.zeros((len(step), 3))
        box = np.stack([lo, lo + traj["box/edges/value"][()]], axis=2)
        params = f.get("parameters")
        attrs = dict(params.attrs) if params is not None else {}
        scene = _json(params, "scene")
        manifest = _json(params, "manifest")
        series = _force_table(f.get("observables"), json.loads(attrs.get("force_columns", "[]")))
    frames_per_cycle = _int(attrs.get("frames_per_cycle"))
    half = _int(attrs.get("steps_per_half_cycle"))
    steps_per_cycle = 2 * half if half else (
        int(step[1] - step[0]) * frames_per_cycle if frames_per_cycle and len(step) > 1 else None)
    if steps_per_cycle is not None:
        series["cycle"], series["phase"] = cycle_phase(series["step"], steps_per_cycle)
    first = {name: elements[name][0] for name in ("id", "species", "radius") if name in elements}
    return Run(path=path, step=step, time=time, positions=elements["position"],
               velocities=elements.get("velocity"), ids=first.get("id"),
               species=first.get("species"), radius=first.get("radius"), box=box,
               frames_per_cycle=frames_per_cycle, steps_per_cycle=steps_per_cycle,
               force=series, scene=scene, manifest=manifest, elements=elements)


def _int(value) -> int | None:
    return None if value is None else int(value)


def _json(params, key: str) -> dict | None:
    if params is None or key not in params:
        return None
    return json.loads(params[key].attrs["json"])


def _force_table(observables, columns: list[str]) -> pd.DataFrame:
    """The observables back into one table, joined on step; `columns`, the series' own columns
    as ingested, give an empty series its columns and order the table."""
    parts = []
    if observables is not None:
        for name, group in observables.items():
            if not isinstance(group, h5py.Group) or "value" not in group:
                continue
            value = group["value"][()]
            names = json.loads(group["value"].attrs.get("columns", json.dumps([name])))
            part = pd.DataFrame(value.reshape(len(value), len(names)), columns=names)
            part.insert(0, "time_s", group["time"][()] if "time" in group else np.nan)
            part.insert(0, "step", group["step"][()])
            parts.append(part)
    if not parts:
        names = columns or ["step", "time_s"]
        return pd.DataFrame({c: pd.Series(dtype=np.int64 if c == "step" else np.float64)
                             for c in names})
    table = parts[0]
    for part in parts[1:]:
        if len(part) == len(table) and np.array_equal(part["step"], table["step"]):
            table = pd.concat([table, part.drop(columns=["step", "time_s"])], axis=1)
        else:
            table = table.merge(part.drop(columns=["time_s"]), on="step", how="outer")
    first = [c for c in columns if c in table]
    return table[first + [c for c in table.columns if c not in first]]
