"""One line from an H5MD run file to numpy arrays and pandas tables: `run = load(path)`."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import h5py
import numpy as np
import pandas as pd

from .h5md import TRAJECTORY

TWO_PI = 2 * np.pi
FORCE_COLUMNS = ("step", "time_s", "wall_x_m", "P_N", "Fz_N")  # wall_force.txt, in order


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
    """Read an H5MD file written by `ingest` (or a run folder holding <name>/<name>.h5)."""
    path = Path(path)
    if path.is_dir():
        path = path / f"{path.resolve().name}.h5"
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no HDF5 file in this run folder; run "
                                    f"`embankment ingest {path.parent}` first")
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
        series = _force_table(f.get("observables"))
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


def _force_table(observables) -> pd.DataFrame:
    """The observables back into one table, joined on step."""
    parts = []
    if observables is not None:
        for name, group in observables.items():
            if not isinstance(group, h5py.Group) or "value" not in group:
                continue
            value = group["value"][()]
            columns = json.loads(group["value"].attrs.get("columns", json.dumps([name])))
            part = pd.DataFrame(value.reshape(len(value), len(columns)), columns=columns)
            part.insert(0, "time_s", group["time"][()] if "time" in group else np.nan)
            part.insert(0, "step", group["step"][()])
            parts.append(part)
    if not parts:
        return pd.DataFrame({c: pd.Series(dtype=np.int64 if c == "step" else np.float64)
                             for c in FORCE_COLUMNS})
    table = parts[0]
    for part in parts[1:]:
        if len(part) == len(table) and np.array_equal(part["step"], table["step"]):
            table = pd.concat([table, part.drop(columns=["step", "time_s"])], axis=1)
        else:
            table = table.merge(part.drop(columns=["time_s"]), on="step", how="outer")
    first = [c for c in FORCE_COLUMNS if c in table]
    return table[first + [c for c in table.columns if c not in first]]
