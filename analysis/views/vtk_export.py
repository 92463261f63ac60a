"""A run's stroboscopic frames as a VTK time series for ParaView, and pictures rendered off-screen.

`export_vtk(run_or_h5, out_dir)` writes, for a run file `NAME.h5`::

    out_dir/NAME.pvd                  the collection: open this one file in ParaView
    out_dir/NAME/grains_000000.vtp    one point (vertex) per grain, per frame
    out_dir/NAME/walls_000000.vtp     the bulldozer wall (and the lid) as closed boxes
    out_dir/NAME/glyphs_000000.vtp    with glyphs=True: each grain as a cylinder ("plates") or
                                      a sphere ("inplane") carrying the grain's point data
    out_dir/NAME/contacts_000000.vtp  when the file has contacts at that frame: the force
                                      network as a line set (below)

The .pvd lists every frame at its physical time (the step number when the file has no time),
the files of a frame as the parts `grains`, `walls`, `glyphs`, `contacts` of one multiblock dataset, with
paths relative to the .pvd. Point data of the grains, SI units: `id`, `species` (LIGGGHTS atom
type), `radius` (m), `velocity` (m/s), `displacement_per_cycle` (m, since the previous frame of
the same phase, zero in the first cycle), `displacement_total` (m, since the first frame), and
any other per-grain column of the HDF5 file under its H5MD name (`force`, `mass`, ...). Cell
data of the walls: `object` (0 bulldozer wall, 1 lid). Field data of every file: `TimeValue`,
`step`, `cycle`, `phase_rad`, `wall_x_m` (and `lid_x_m`, `lid_z_m`). Grains missing from a frame
(id -1 in the HDF5 file) are left out of it. Every file is written under a temporary name and
renamed; the .pvd last.

The `contacts` part has one line per contact: grain-grain contacts from the centre of grain i
to that of grain j, bulldozer contacts from the grain centre to the contact point on the wall.
Cell data: `kind` (0 grain-grain, 1 bulldozer), `id_i`, `id_j` (the grain ids; id_j is -1 for
the wall), `force_N` (vector: the force on grain i, N), `force_normal_N`,
`force_tangential_N` (magnitudes, N), `overlap_m`. In ParaView, colour by `force_normal_N`,
or apply the Tube filter with "Vary Radius: By Scalar" for widths by force.

The pictures of the same frames are drawn by `analysis.views.render`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator
from xml.sax.saxutils import quoteattr

import numpy as np
from vtkmodules.util.numpy_support import numpy_to_vtk, numpy_to_vtkIdTypeArray
from vtkmodules.vtkCommonCore import vtkDoubleArray, vtkPoints
from vtkmodules.vtkCommonDataModel import vtkCellArray, vtkPolyData
from vtkmodules.vtkIOXML import vtkXMLPolyDataWriter

from ..errors import InvalidParameter
from ..io.atomic import atomic_path, write_text_atomic
from ..io.contacts import read_contacts_h5
from ..io.h5md import Run, load

COMPRESSIONS = ("none", "lz4", "zlib")
PARTS = ("grains", "walls", "glyphs", "contacts")
CONTACT_PAIR, CONTACT_WALL = 0, 1  # `kind` cell data of the contacts part
WALL, LID = 0, 1  # `object` cell data of the walls part
CYLINDER_SIDES = 12
SPHERE_RINGS = 6  # latitude bands; twice as many meridians
_FRAME_FILE = re.compile(r"(grains|walls|glyphs|contacts)_\d{6}\.vtp")


class ViewError(InvalidParameter):
    """A parameter value the export or the pictures cannot use: names it, its value, the rule."""

    def __init__(self, parameter: str, value, rule: str):
        super().__init__(parameter, value, rule, message=f"{parameter}={value!r}: {rule}")


# ---------------------------------------------------------------------------------------------
# what a frame holds

@dataclass(frozen=True)
class WallGeometry:
    """What the walls and glyphs need of the scene: from the run's manifest, else guessed from
    the grains (spheres, the wall as high as the box)."""

    kind: str  # "inplane" (spheres) or "plates" (cylinders along y)
    thickness_m: float | None  # grain (cylinder) length; None: the grain's diameter
    diameter_m: float  # mean grain diameter: the drawn thickness of the wall and of the lid
    wall_height_m: float | None
    lid_length_m: float | None  # centre to centre of the lid's end spheres


def geometry(run: Run) -> WallGeometry:
    manifest = run.manifest or {}
    derived = manifest.get("derived") or {}
    scene = run.scene or manifest.get("scene") or {}
    kind = (scene.get("model") or {}).get("kind", "inplane")
    radius = run.radius if run.radius is not None else np.full(run.n_grains, np.nan)
    diameter = (scene.get("grains") or {}).get("diameter_m") or 2 * float(np.nanmean(radius))
    lid_x = derived.get("lid_x_m")
    return WallGeometry(kind=kind, thickness_m=derived.get("thickness_m"), diameter_m=diameter,
                    wall_height_m=derived.get("wall_height_m"),
                    lid_length_m=None if lid_x is None else lid_x[1] - lid_x[0])


def frame_fields(run: Run, k: int) -> dict[str, np.ndarray]:
    """Points (`points`, (n, 3), m) and point data of frame `k`, grains present in that frame
    only, in id order: the arrays written to grains_<k>.vtp."""
    present = _present(run, k)
    pick = slice(None) if present.all() else present  # a view, not a copy, when all are there
    positions = run.positions[k]
    fields = {"points": positions[pick]}
    # id, species, radius, velocity first, then any other dump column (force, mass, ...)
    first = [n for n in ("id", "species", "radius", "velocity") if n in run.elements]
    for name in first + sorted(set(run.elements) - {"position", *first}):
        fields[name] = run.elements[name][k][pick]
    if run.frames_per_cycle:
        fpc = run.frames_per_cycle
        fields["displacement_per_cycle"] = (positions - run.positions[k - fpc])[pick] \
            if k >= fpc else np.zeros_like(fields["points"])
    fields["displacement_total"] = (positions - run.positions[0])[pick]
    return fields


def _present(run: Run, k: int) -> np.ndarray:
    if "id" in run.elements:
        return run.elements["id"][k] >= 0
    return np.isfinite(run.positions[k]).all(axis=1)


def obstacle_series(run: Run) -> dict[str, np.ndarray]:
    """Per frame: `wall_x_m` (F,) and, with a lid, `lid_x_m`, `lid_z_m` (F,), interpolated from
    the force table at the frames' steps; keys missing when the table lacks them."""
    table = run.force
    out = {}
    if len(table) and "wall_x_m" in table:
        step, x = table["step"].to_numpy(), table["wall_x_m"].to_numpy()
        if step[0] > 0:  # the table starts one sample in; the wall rests at x = 0 at step 0
            step, x = np.r_[0, step], np.r_[0.0, x]
        out["wall_x_m"] = np.interp(run.step, step, x)
    for column in ("lid_x_m", "lid_z_m"):
        if len(table) and column in table:
            out[column] = np.interp(run.step, table["step"].to_numpy(), table[column].to_numpy())
    return out


def obstacle_boxes(run: Run, geo: WallGeometry, series: dict, k: int) -> list[tuple[int, np.ndarray]]:
    """(object, bounds (3, 2)) of the wall and lid at frame k: the wall a slab one diameter thick
    behind its face x = wall_x_m, from the floor to its top, across the box in y; the lid the
    hull of its row of spheres, drawn level (the series holds its centre only)."""
    boxes = []
    d = geo.diameter_m
    if "wall_x_m" in series:
        x = series["wall_x_m"][k]
        top = geo.wall_height_m if geo.wall_height_m is not None else run.box[k, 2, 1]
        boxes.append((WALL, np.array([[x - d, x], run.box[k, 1], [0.0, top]])))
    if "lid_x_m" in series and "lid_z_m" in series and geo.lid_length_m is not None:
        cx, cz, half = series["lid_x_m"][k], series["lid_z_m"][k], geo.lid_length_m / 2 + d / 2
        boxes.append((LID, np.array([[cx - half, cx + half], [-d / 2, d / 2],
                                     [cz - d / 2, cz + d / 2]])))
    return boxes


def frame_times(run: Run) -> np.ndarray:
    """The .pvd time of each frame: the physical time in s, or the step when it is unknown."""
    time = np.asarray(run.time, np.float64)
    return time if np.isfinite(time).all() else run.step.astype(np.float64)


# ---------------------------------------------------------------------------------------------
# meshes: (points, offsets, connectivity) of polygons

def _box_mesh(bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    (x0, x1), (y0, y1), (z0, z1) = bounds
    points = np.array([[x, y, z] for z in (z0, z1) for y in (y0, y1) for x in (x0, x1)])
    quads = np.array([[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2],
                      [1, 3, 7, 5]])
    return points, quads


def _cylinder_template(sides: int = CYLINDER_SIDES):
    """Unit radius, unit length along y, centred: side quads and two caps."""
    a = 2 * np.pi * np.arange(sides) / sides
    ring = np.column_stack([np.cos(a), np.zeros(sides), np.sin(a)])
    points = np.vstack([ring + [0, -0.5, 0], ring + [0, 0.5, 0]])
    j = np.arange(sides)
    quads = np.column_stack([j, (j + 1) % sides, sides + (j + 1) % sides, sides + j])
    cells = [list(q) for q in quads] + [list(j[::-1]), list(sides + j)]
    return points, cells


def _sphere_template(rings: int = SPHERE_RINGS):
    """Unit sphere: triangles at the poles, quads between the latitude rings."""
    meridians = 2 * rings
    polar = np.pi * np.arange(1, rings) / rings
    a = 2 * np.pi * np.arange(meridians) / meridians
    body = np.column_stack([np.outer(np.sin(polar), np.cos(a)).ravel(),
                            np.outer(np.sin(polar), np.sin(a)).ravel(),
                            np.repeat(np.cos(polar), meridians)])
    points = np.vstack([[0, 0, 1], body, [0, 0, -1]])
    south = len(points) - 1
    j = np.arange(meridians)
    ring = lambda r: 1 + r * meridians  # noqa: E731
    cells = [[0, ring(0) + i, ring(0) + (i + 1) % meridians] for i in j]
    for r in range(rings - 2):
        cells += [[ring(r) + i, ring(r + 1) + i, ring(r + 1) + (i + 1) % meridians,
                   ring(r) + (i + 1) % meridians] for i in j]
    last = ring(rings - 2)
    cells += [[last + i, south, last + (i + 1) % meridians] for i in j]
    return points, cells


_TEMPLATES: dict[tuple[str, int], tuple] = {}


def _template(kind: str, resolution: int):
    key = (kind, resolution)
    if key not in _TEMPLATES:
        points, cells = _cylinder_template(resolution) if kind == "plates" else \
            _sphere_template(resolution)
        sizes = np.array([len(c) for c in cells])
        _TEMPLATES[key] = (points, np.concatenate(cells), np.r_[0, np.cumsum(sizes)])
    return _TEMPLATES[key]


def glyph_mesh(centres: np.ndarray, radius: np.ndarray, geo: WallGeometry,
               resolution: int | None = None):
    """Every grain as a cylinder (radius r, length the grain thickness, along y) for "plates", a
    sphere of radius r otherwise: float32 points, offsets, connectivity, and the number of
    points per grain (to repeat point data with np.repeat). resolution: sides of a cylinder
    (default CYLINDER_SIDES) or latitude bands of a sphere (default SPHERE_RINGS)."""
    if resolution is None:
        resolution = CYLINDER_SIDES if geo.kind == "plates" else SPHERE_RINGS
    points, conn, offsets = _template(geo.kind, resolution)
    n, m = len(centres), len(points)
    scale = np.repeat(radius[:, None], 3, axis=1)
    if geo.kind == "plates":
        scale[:, 1] = geo.thickness_m if geo.thickness_m is not None else 2 * radius
    mesh = (centres[:, None, :] + points[None] * scale[:, None, :]).astype(np.float32)
    connectivity = (conn[None, :] + m * np.arange(n)[:, None]).ravel()
    all_offsets = np.r_[(offsets[:-1][None, :] + len(conn) * np.arange(n)[:, None]).ravel(),
                        n * len(conn)]
    return mesh.reshape(-1, 3), all_offsets, connectivity, m


# ---------------------------------------------------------------------------------------------
# VTK export

def export_vtk(source: Run | str | Path, out_dir: str | Path, *, glyphs: bool = False,
               compression: str = "none", name: str | None = None, contacts: bool = True) -> Path:
    """Write the run's frames as a VTK time series (layout in the module docstring); return the
    .pvd path.

    source: a loaded Run, an HDF5 file written by `ingest`, or a run folder holding one.
    glyphs: also write each grain as a cylinder or sphere, so ParaView shows the packing as is
        (24 points per cylinder, 62 per sphere: some 10 MB a frame for 6000 grains).
    compression: of the appended binary data, one of COMPRESSIONS.
    name: of the .pvd and its folder (default: the HDF5 file's stem).
    contacts: write the contacts part of the frames that have contacts in the file.
    """
    if compression not in COMPRESSIONS:
        raise ViewError("compression", compression, f"must be one of {', '.join(COMPRESSIONS)}")
    run = _as_run(source)
    name = name or run.path.stem
    out_dir = Path(out_dir)
    folder = out_dir / name
    folder.mkdir(parents=True, exist_ok=True)
    geo = geometry(run)
    series = obstacle_series(run)
    times = frame_times(run)
    writer = _xml_writer(compression)
    written: list[tuple[float, str, str]] = []
    contact_steps = {kind: {int(s) for s in steps} for kind, steps in run.contact_steps.items()} \
        if contacts else {"pair": set(), "wall": set()}
    for k in range(run.n_frames):
        fields = frame_fields(run, k)
        field_data = _frame_field_data(run, series, k, times[k])
        parts = [("grains", _grains_polydata(fields, field_data))]
        boxes = obstacle_boxes(run, geo, series, k)
        if boxes:
            parts.append(("walls", _walls_polydata(boxes, field_data)))
        if glyphs:
            parts.append(("glyphs", _glyphs_polydata(fields, geo, field_data)))
        step = int(run.step[k])
        if step in contact_steps["pair"]:
            walls = read_contacts_h5(run.path, "wall", [step])[step] if step in contact_steps["wall"] else None
            parts.append(("contacts", contacts_polydata(read_contacts_h5(run.path, "pair", [step])[step], walls,
                                                        field_data)))
        for part, poly in parts:
            file = f"{part}_{k:06d}.vtp"
            _write_polydata(writer, poly, folder / file)
            written.append((times[k], part, f"{name}/{file}"))
    pvd = out_dir / f"{name}.pvd"
    write_text_atomic(pvd, _pvd_text(written))
    keep = {Path(rel).name for _, _, rel in written}
    for stale in folder.iterdir():  # frames of an earlier, longer export, or its glyphs
        if _FRAME_FILE.fullmatch(stale.name) and stale.name not in keep:
            stale.unlink()
    return pvd


def _as_run(source) -> Run:
    return source if isinstance(source, Run) else load(source)


def _xml_writer(compression: str) -> vtkXMLPolyDataWriter:
    writer = vtkXMLPolyDataWriter()
    writer.SetDataModeToAppended()
    writer.EncodeAppendedDataOff()  # raw bytes: base64 would cost a third more, and time
    writer.SetHeaderTypeToUInt64()
    writer.SetIdTypeToInt32()  # connectivity: half the bytes, room for 2e9 points a frame
    writer.SetBlockSize(1 << 20)  # the default 32 kB blocks cost some 15% in calls
    {"none": writer.SetCompressorTypeToNone, "lz4": writer.SetCompressorTypeToLZ4,
     "zlib": writer.SetCompressorTypeToZLib}[compression]()
    return writer


def _write_polydata(writer: vtkXMLPolyDataWriter, poly: vtkPolyData, path: Path) -> None:
    with atomic_path(path) as tmp:
        writer.SetInputData(poly)
        writer.SetFileName(str(tmp))
        if not writer.Write():
            raise OSError(f"{path}: VTK could not write this file (disk full or no permission?)")


def _pvd_text(entries: list[tuple[float, str, str]]) -> str:
    lines = ['<?xml version="1.0"?>',
             '<VTKFile type="Collection" version="1.0" byte_order="LittleEndian" '
             'header_type="UInt64">', "  <Collection>"]
    for time, part, rel in entries:
        lines.append(f'    <DataSet timestep="{float(time)!r}" group="" '
                     f'part="{PARTS.index(part)}" name="{part}" file={quoteattr(rel)}/>')
    lines += ["  </Collection>", "</VTKFile>", ""]
    return "\n".join(lines)


def _frame_field_data(run: Run, series: dict, k: int, time: float) -> dict[str, float]:
    data = {"TimeValue": float(time), "step": int(run.step[k])}
    if run.steps_per_cycle:
        data["cycle"], data["phase_rad"] = int(run.cycle[k]), float(run.phase[k])
    for key, values in series.items():
        data[key] = float(values[k])
    return data


def _int32(values: np.ndarray) -> np.ndarray:
    """int64 values (ids, types) as int32 when they fit: half the bytes on disk."""
    if values.dtype == np.int64 and (values.size == 0 or (values.min() >= -2**31 and
                                                          values.max() < 2**31)):
        return values.astype(np.int32)
    return values


def _vtk_array(name: str, values: np.ndarray):
    values = _int32(np.ascontiguousarray(values))
    array = numpy_to_vtk(values, deep=False)  # borrows the memory, keeps a reference to it
    array.SetName(name)
    return array


def _field_array(name: str, value: float):
    array = vtkDoubleArray()
    array.SetName(name)
    array.InsertNextValue(value)
    return array


def _polydata(points: np.ndarray, offsets: np.ndarray, connectivity: np.ndarray,
              point_data: dict, field_data: dict, cells: str = "polys") -> vtkPolyData:
    poly = vtkPolyData()
    vtk_points = vtkPoints()
    vtk_points.SetData(_vtk_array("Points", points))
    poly.SetPoints(vtk_points)
    cell_array = vtkCellArray()
    off, con = np.ascontiguousarray(offsets, np.int64), np.ascontiguousarray(connectivity,
                                                                              np.int64)
    cell_array.SetData(numpy_to_vtkIdTypeArray(off, deep=False),
                       numpy_to_vtkIdTypeArray(con, deep=False))
    {"verts": poly.SetVerts, "lines": poly.SetLines, "polys": poly.SetPolys}[cells](cell_array)
    for key, values in point_data.items():
        poly.GetPointData().AddArray(_vtk_array(key, values))
    for key, value in field_data.items():
        poly.GetFieldData().AddArray(_field_array(key, value))
    return poly


def _grains_polydata(fields: dict, field_data: dict) -> vtkPolyData:
    n = len(fields["points"])
    point_data = {k: v for k, v in fields.items() if k != "points"}
    return _polydata(fields["points"], np.arange(n + 1), np.arange(n), point_data, field_data,
                     cells="verts")


def _walls_polydata(boxes, field_data: dict) -> vtkPolyData:
    points, quads, objects = [], [], []
    for i, (obj, bounds) in enumerate(boxes):
        p, q = _box_mesh(bounds)
        points.append(p)
        quads.append(q + 8 * i)
        objects += [obj] * len(q)
    quads = np.vstack(quads)
    poly = _polydata(np.vstack(points), np.arange(0, quads.size + 1, 4), quads.ravel(), {},
                     field_data)
    poly.GetCellData().AddArray(_vtk_array("object", np.array(objects, np.int32)))
    return poly


def contacts_polydata(pairs, walls, field_data: dict) -> vtkPolyData:
    """The force network of one frame as a line set (cell data in the module docstring): pair
    and wall contact tables as `analysis.io.contacts` reads them (walls may be None)."""
    tables = [(CONTACT_PAIR, pairs, ("x_i", "y_i", "z_i"), ("x_j", "y_j", "z_j"), "id_i", "id_j")]
    if walls is not None:
        tables.append((CONTACT_WALL, walls, ("x", "y", "z"), ("cx", "cy", "cz"), "id", None))
    ends, cell = [], {n: [] for n in ("kind", "id_i", "id_j", "force_N", "force_normal_N",
                                      "force_tangential_N", "overlap_m")}
    for kind, t, a, b, id_i, id_j in tables:
        n = len(t)
        ends.append(np.stack([t[list(a)].to_numpy(), t[list(b)].to_numpy()], axis=1).reshape(-1, 3))
        cell["kind"].append(np.full(n, kind, np.int32))
        cell["id_i"].append(t[id_i].to_numpy(np.int64))
        cell["id_j"].append(t[id_j].to_numpy(np.int64) if id_j else np.full(n, -1, np.int64))
        cell["force_N"].append(t[["fx", "fy", "fz"]].to_numpy())
        cell["force_normal_N"].append(np.linalg.norm(t[["fnx", "fny", "fnz"]].to_numpy(), axis=1))
        cell["force_tangential_N"].append(np.linalg.norm(t[["ftx", "fty", "ftz"]].to_numpy(), axis=1))
        cell["overlap_m"].append(t["overlap_m"].to_numpy())
    points = np.concatenate(ends) if ends else np.zeros((0, 3))
    n_lines = len(points) // 2
    poly = _polydata(points, np.arange(0, 2 * n_lines + 1, 2), np.arange(2 * n_lines), {}, field_data,
                     cells="lines")
    for key, parts in cell.items():
        poly.GetCellData().AddArray(_vtk_array(key, np.concatenate(parts)))
    return poly


def _glyphs_polydata(fields: dict, geo: WallGeometry, field_data: dict) -> vtkPolyData:
    radius = fields["radius"] if "radius" in fields else \
        np.full(len(fields["points"]), geo.diameter_m / 2)
    points, offsets, connectivity, m = glyph_mesh(fields["points"], radius, geo)
    # a display mesh: single precision is plenty, and each value is repeated m times
    point_data = {k: np.repeat(v.astype(np.float32) if v.dtype == np.float64 else _int32(v),
                               m, axis=0) for k, v in fields.items() if k != "points"}
    return _polydata(points, offsets, connectivity, point_data, field_data)


def iter_frame_files(pvd: str | Path) -> Iterator[tuple[float, str, Path]]:
    """(time, part, path) of each entry of a .pvd written by `export_vtk`."""
    import xml.etree.ElementTree as ET

    pvd = Path(pvd)
    for item in ET.parse(pvd).getroot().iter("DataSet"):
        yield float(item.get("timestep")), item.get("name"), pvd.parent / item.get("file")
