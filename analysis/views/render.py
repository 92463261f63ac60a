"""Pictures of a run rendered off-screen (pyvista, EGL): `render_png` and `render_gif` draw the
packing seen from -y (x to the right, z up, the wall on the left), grains coloured by one of
`COLORS`, with the wall and lid, without a display.
"""

from __future__ import annotations

import os
from dataclasses import replace
from pathlib import Path

import numpy as np

from ..errors import RenderError
from ..io.atomic import atomic_path
from ..io.h5md import Run
from .vtk_export import (LID, WALL, ViewError, _as_run, frame_fields, geometry, glyph_mesh,
                         obstacle_boxes, obstacle_series)

COLORS = ("displacement_per_cycle", "displacement_total", "speed", "species", "radius")
DISK_SIDES = 36  # of the grains in pictures
_LABELS = {"displacement_per_cycle": "displacement per cycle",
           "displacement_total": "displacement since the first frame",
           "speed": "speed", "species": "species", "radius": "radius"}
_UNITS = {"displacement_per_cycle": "m", "displacement_total": "m", "speed": "m/s",
          "species": "type", "radius": "m"}

def color_values(run: Run, k: int, color: str, fields: dict | None = None) -> np.ndarray:
    """The scalar drawn for each grain present in frame k: vector magnitudes for the
    displacements and the speed."""
    check_color(run, color)
    fields = fields if fields is not None else frame_fields(run, k)
    if color == "speed":
        return np.linalg.norm(fields["velocity"], axis=1)
    if color.startswith("displacement"):
        return np.linalg.norm(fields[color], axis=1)
    return fields[color].astype(np.float64)


def check_color(run: Run, color: str) -> str:
    if color not in COLORS:
        raise ViewError("color", color, f"must be one of {', '.join(COLORS)}")
    needs = {"speed": ("velocity", "the run has no velocities (dump columns vx vy vz)"),
             "species": ("species", "the run has no species (dump column type)"),
             "radius": ("radius", "the run has no radii (dump column radius)")}
    if color in needs and needs[color][0] not in run.elements:
        raise ViewError("color", color, needs[color][1])
    if color == "displacement_per_cycle" and not run.frames_per_cycle:
        raise ViewError("color", color, "the HDF5 file does not give frames_per_cycle; "
                                        "use displacement_total")
    return color


def frame_index(run: Run, frame: int) -> int:
    """Frame `frame` counted from 0, or from the end when negative (-1 the last)."""
    n = run.n_frames
    if not isinstance(frame, (int, np.integer)) or not -n <= frame < n:
        raise ViewError("frame", frame, f"the run has {n} frames: 0..{n - 1}, or -{n}..-1 "
                                        f"from the end")
    return int(frame) % n


def render_png(source: Run | str | Path, path: str | Path, *, frame: int = -1,
               color: str = "displacement_per_cycle", size: tuple[int, int] = (1600, 900),
               clim: tuple[float, float] | None = None) -> Path:
    """A picture of frame `frame` (negative: from the end), grains coloured by `color` (one of
    COLORS), with the wall and lid; written off-screen. Returns the path."""
    run = _as_run(source)
    k = frame_index(run, frame)
    check_color(run, color)
    size = check_size(size)
    path = Path(path)
    scene = _Picture(run, color, size, clim or color_range(run, color, [k]), [k])
    try:
        image = scene.draw(k)
    finally:
        scene.close()
    _write_image(path, image)
    return path


def render_gif(source: Run | str | Path, path: str | Path, *,
               color: str = "displacement_per_cycle", phase_index: int = 0,
               size: tuple[int, int] = (960, 540), fps: float = 5.0,
               max_frames: int = 100) -> Path:
    """An animation over the cycles, one picture per cycle at the same phase (phase_index 0:
    pulled back, 1: pushed, with two frames per cycle), colour range fixed over all of them;
    at most `max_frames`, evenly spaced. Returns the path."""
    import imageio.v3 as iio

    run = _as_run(source)
    check_color(run, color)
    size = check_size(size)
    fpc = run.frames_per_cycle or 1
    if not 0 <= phase_index < fpc:
        raise ViewError("phase_index", phase_index, f"must lie within 0..{fpc - 1} "
                                                    f"({fpc} frames per cycle)")
    if max_frames < 2:
        raise ViewError("max_frames", max_frames, "must be at least 2")
    frames = np.arange(phase_index, run.n_frames, fpc)
    if len(frames) > max_frames:
        frames = frames[np.round(np.linspace(0, len(frames) - 1, max_frames)).astype(int)]
    scene = _Picture(run, color, size, color_range(run, color, frames), frames)
    try:
        images = [scene.draw(int(k)) for k in frames]
    finally:
        scene.close()
    path = Path(path)
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, np.stack(images), extension=".gif", duration=1000 / fps, loop=0)
    return path


def color_range(run: Run, color: str, frames) -> tuple[float, float]:
    """Colour limits over `frames`: the species' or radii's range, else 0 to the 99.5th
    percentile (a few grains flung far would wash out the rest)."""
    values = np.concatenate([color_values(run, int(k), color) for k in frames])
    values = values[np.isfinite(values)]
    if values.size == 0:
        return 0.0, 1.0
    if color == "species":
        return float(values.min()) - 0.5, float(values.max()) + 0.5
    lo, hi = (float(values.min()), float(values.max())) if color == "radius" else \
        (0.0, float(np.percentile(values, 99.5)))
    return (lo, hi) if hi > lo else (lo, lo + max(abs(lo), 1e-12))


def check_size(size) -> tuple[int, int]:
    if len(size) != 2 or not all(isinstance(s, (int, np.integer)) and 64 <= s <= 8192
                                 for s in size):
        raise ViewError("size", size, "must be two pixel counts (width, height), each within "
                                      "64..8192")
    return int(size[0]), int(size[1])


def _write_image(path: Path, image: np.ndarray) -> None:
    import imageio.v3 as iio

    with atomic_path(path) as tmp:
        iio.imwrite(tmp, image, extension=path.suffix or ".png")


def _offscreen_pyvista():
    # Without a display the wheel first tries X, warns, then falls back to EGL: go straight there.
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista

    return pyvista


class _Picture:
    """One off-screen plotter for a series of frames of one run, framed on all of them. Grains
    are drawn as outlined disks (cylinders along y seen end on), whatever the model: the
    picture is the projection on the x-z plane."""

    BACKGROUND = "white"
    OBJECT_COLOR = "#4d4d4d"

    def __init__(self, run: Run, color: str, size, clim, frames):
        pv = _offscreen_pyvista()
        self.pv, self.run, self.color, self.clim = pv, run, color, clim
        self.geo = geometry(run)
        thickness = self.geo.thickness_m if self.geo.kind == "plates" else None
        self.disks = replace(self.geo, kind="plates", thickness_m=thickness)
        self.series = obstacle_series(run)
        self.plotter = pv.Plotter(off_screen=True, window_size=list(size))
        self.plotter.set_background(self.BACKGROUND)
        self.plotter.enable_parallel_projection()
        self.top_z = self._frame_camera(frames, size)
        self._bar = False

    def _frame_camera(self, frames, size) -> float:
        """Frame the grains and walls of every frame (the wall clipped just above the pile);
        return the top of the drawn wall."""
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for k in frames:
            p = self.run.positions[k]
            r = self.run.elements["radius"][k][:, None] if "radius" in self.run.elements \
                else 0.0
            ok = np.isfinite(p).all(axis=1)
            lo = np.minimum(lo, np.min((p - r)[ok], axis=0))
            hi = np.maximum(hi, np.max((p + r)[ok], axis=0))
            for obj, b in obstacle_boxes(self.run, self.geo, self.series, k):
                lo[0], hi[0] = min(lo[0], b[0, 0]), max(hi[0], b[0, 1])
                if obj == LID:
                    hi[2] = max(hi[2], b[2, 1])
        lo[2] = min(lo[2], 0.0)
        width, height = hi[0] - lo[0], hi[2] - lo[2]
        wall_top = hi[2] + 0.05 * height
        # the pile in the left 82% of the picture, the colour bar to its right, the title above
        aspect = size[0] / size[1]
        left, bottom, top = lo[0] - 0.02 * width, lo[2] - 0.05 * height, hi[2] + 0.15 * height
        scale = max((top - bottom) / 2, width / 0.82 / 2 / aspect)
        centre = np.array([left + scale * aspect, 0.0, (bottom + top) / 2])
        extent = max(width, height)
        camera = self.plotter.camera
        camera.focal_point = centre
        camera.position = centre - [0.0, 10 * extent, 0.0]
        camera.up = (0.0, 0.0, 1.0)
        camera.parallel_scale = scale
        camera.clipping_range = (extent, 20 * extent)
        return wall_top

    def draw(self, k: int) -> np.ndarray:
        pv, run, plotter = self.pv, self.run, self.plotter
        fields = frame_fields(run, k)
        values = color_values(run, k, self.color, fields)
        radius = fields["radius"] if "radius" in fields else \
            np.full(len(values), self.geo.diameter_m / 2)
        points, offsets, connectivity, m = glyph_mesh(fields["points"], radius, self.disks,
                                                      resolution=DISK_SIDES)
        mesh = pv.PolyData(points, faces=pv.CellArray.from_arrays(offsets, connectivity))
        mesh.point_data[self.color] = np.repeat(values, m)
        species = self.color == "species"
        kinds = np.arange(np.ceil(self.clim[0]), self.clim[1]) if species else None
        plotter.add_mesh(mesh, scalars=self.color, clim=self.clim, name="grains",
                         cmap="tab10" if species else "viridis",
                         n_colors=len(kinds) if species else 256, show_scalar_bar=False,
                         lighting=False, show_edges=True, edge_color="#262626", line_width=1,
                         annotations={float(s): f"type {s:.0f}" for s in kinds} if species
                         else None)
        if not self._bar:  # the range is fixed: one bar serves every frame
            plotter.add_scalar_bar(
                title=_UNITS[self.color], color="black", vertical=True, position_x=0.87,
                position_y=0.12, width=0.06, height=0.72, title_font_size=16,
                label_font_size=14, fmt="%.2g", n_labels=0 if species else 5)
            self._bar = True
        for obj, (x, y, z) in obstacle_boxes(run, self.geo, self.series, k):
            top = min(z[1], self.top_z) if obj == WALL else z[1]
            plotter.add_mesh(pv.Box((x[0], x[1], y[0], y[1], z[0], top)),
                             color=self.OBJECT_COLOR, lighting=False, name=f"object{obj}",
                             opacity=1.0 if obj == WALL else 0.5)
        plotter.add_text(self._title(k), position="upper_left", font_size=12, color="black",
                         name="title")
        image = plotter.screenshot(return_img=True)
        _check_rendered(image)
        return image

    def _title(self, k: int) -> str:
        run = self.run
        title = f"{run.path.stem}, frame {k}"
        if run.steps_per_cycle:
            cycles = run.step[k] / run.steps_per_cycle
            phase = "pushed" if np.isclose(run.phase[k], np.pi) else \
                "pulled back" if np.isclose(run.phase[k], 0) else f"phase {run.phase[k]:.2f} rad"
            title += f": after {cycles:g} cycle{'' if cycles == 1 else 's'} ({phase})"
        if np.isfinite(run.time[k]):
            title += f", t = {run.time[k]:.4g} s"
        return f"{title}\ncolour: {_LABELS[self.color]} ({_UNITS[self.color]})"

    def close(self) -> None:
        self.plotter.close()


def _check_rendered(image: np.ndarray) -> None:
    if image is None or image.size == 0 or len(np.unique(image.reshape(-1, image.shape[-1])[::7],
                                                          axis=0)) < 3:
        raise RenderError(
            "off-screen rendering produced a blank picture: VTK found no usable OpenGL. On "
            "Debian install libegl1 libegl-mesa0 libgl1-mesa-dri (EGL, used without a display) "
            "or libosmesa6 (OSMesa)")
