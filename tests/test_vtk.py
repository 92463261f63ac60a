"""VTK time series read back by pyvista as ParaView would, pictures rendered off-screen, the
`view` command; on a synthetic run file and on a real LIGGGHTS run."""
from __future__ import annotations

import json
import shutil

import h5py
import imageio.v3 as iio
import numpy as np
import pytest
import pyvista as pv

from liggghts_driver.cli import view as view_cli
from analysis.views import render as R
from analysis.views import vtk_export as V
from analysis.io.dumps import Frame, write_text_frame
from liggghts_driver.flows.postprocess import ingest_source as ingest
from analysis.io.h5md import load
from liggghts_driver import cli
from liggghts_driver.cli import build_parser

HALF = 100  # steps per half cycle
DT = 1e-4
AMPLITUDE = 0.004
D = 0.004
LID_X = (0.01, 0.05)
N = 40
POINT_ARRAYS = {"id", "species", "radius", "velocity", "displacement_per_cycle",
                "displacement_total"}


def make_run(folder, n_frames=5, kind="plates", missing=None):
    """A run folder as the driver writes it: N grains in a pile drifting away from the wall,
    two species, a lid, frames at both extremes; grain `missing` (an index) is left out of
    frame 2."""
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(7)
    k = np.arange(N)
    position = np.column_stack([0.006 + (k % 10) * 1.05 * D, rng.uniform(-2e-4, 2e-4, N),
                                D / 2 + (k // 10) * 1.05 * D])
    radius = rng.uniform(0.45, 0.55, N) * D
    box = np.array([[-0.01, 0.06], [-0.003, 0.003], [-0.004, 0.1]])
    with open(folder / "strobe.dump", "wb") as fh:
        for f in range(n_frames):
            velocity = rng.normal(0, 1e-3, (N, 3))
            position = position + [1e-4, 0, 2e-5] + rng.normal(0, 2e-5, (N, 3))
            keep = np.ones(N, bool)
            if missing is not None and f == 2:
                keep[missing] = False
            cols = {"id": k + 1, "type": 1 + k % 2, "x": position[:, 0], "y": position[:, 1],
                    "z": position[:, 2], "vx": velocity[:, 0], "vy": velocity[:, 1],
                    "vz": velocity[:, 2], "radius": radius}
            write_text_frame(fh, Frame(f * HALF, box, {c: v[keep] for c, v in cols.items()}),
                             fmt="%d %d %.10e %.10e %.10e %.10e %.10e %.10e %.10e")
    steps = np.arange(10, (n_frames - 1) * HALF + 1, 10)
    wall = AMPLITUDE * (1 - np.cos(np.pi * steps / HALF)) / 2
    lid_x, lid_z = 0.03 + 1e-6 * steps, 0.02 - 1e-7 * steps
    with open(folder / "wall_force.txt", "w") as fh:
        fh.write("# step time_s wall_x_m P_N Fz_N lid_x_m lid_z_m\n")
        for row in zip(steps, steps * DT, wall, np.sin(steps), 0 * steps, lid_x, lid_z):
            fh.write(" ".join(f"{v:.10g}" for v in row) + "\n")
    scene = {"name": folder.name, "grains": {"diameter_m": D}, "model": {"kind": kind},
             "bulldozer": {"amplitude_m": AMPLITUDE, "period_s": 2 * HALF * DT},
             "lid": {"mass_kg": 0.01}}
    derived = {"timestep_s": DT, "steps_per_half_cycle": HALF, "frames_per_cycle": 2,
               "thickness_m": 1.2 * D, "wall_height_m": 0.09, "lid_x_m": list(LID_X)}
    (folder / "manifest.json").write_text(json.dumps(
        {"name": folder.name, "status": "done", "scene": scene, "derived": derived,
         "files": {"strobe": "strobe.dump", "wall_force": "wall_force.txt"}}))
    return folder


@pytest.fixture(scope="module")
def h5(tmp_path_factory):
    return ingest(make_run(tmp_path_factory.mktemp("synthetic") / "pile", missing=3))


def stored(path):
    """The HDF5 arrays, read with h5py rather than the loader the export uses."""
    with h5py.File(path, "r") as f:
        t = f["particles/trajectory"]
        return {name: t[f"{name}/value"][()] for name in
                ("position", "velocity", "id", "species", "radius")} | \
            {"time": t["position/time"][()]}


def read_pvd(pvd):
    reader = pv.get_reader(str(pvd))
    for t in reader.time_values:
        reader.set_active_time_value(t)
        yield t, reader.read()


def blocks(multiblock, pvd):
    """Blocks of one time step by part name (pyvista drops the names ParaView reads)."""
    names = [part for _, part, _ in V.iter_frame_files(pvd)]
    return dict(zip(names[:multiblock.n_blocks], multiblock))


# ---------------------------------------------------------------------------------------------
# export

def test_pvd_holds_every_frame_at_its_time_with_the_hdf5_values(h5, tmp_path):
    pvd = V.export_vtk(h5, tmp_path / "vtk")
    data = stored(h5)
    frames = list(read_pvd(pvd))
    assert len(frames) == len(data["time"]) == 5
    np.testing.assert_allclose([t for t, _ in frames], data["time"], rtol=1e-15)
    for k, (_, mb) in enumerate(frames):
        grains = blocks(mb, pvd)["grains"]
        present = data["id"][k] >= 0
        assert grains.n_points == present.sum() == (N - 1 if k == 2 else N)
        assert grains.n_cells == grains.n_points  # one vertex each: ParaView draws them as is
        assert set(grains.point_data.keys()) == POINT_ARRAYS
        np.testing.assert_array_equal(grains.points, data["position"][k][present])
        for name in ("id", "species", "radius", "velocity"):
            np.testing.assert_array_equal(grains.point_data[name], data[name][k][present])
        previous = data["position"][k - 2] if k >= 2 else data["position"][k]
        np.testing.assert_array_equal(grains.point_data["displacement_per_cycle"],
                                      (data["position"][k] - previous)[present])
        np.testing.assert_array_equal(grains.point_data["displacement_total"],
                                      (data["position"][k] - data["position"][0])[present])
    # grain 3 is missing from frame 2, so its displacements over that frame are undefined
    _, mb4 = frames[4]
    assert np.isnan(blocks(mb4, pvd)["grains"].point_data["displacement_per_cycle"][3]).all()


def test_wall_and_lid_follow_the_force_series(h5, tmp_path):
    pvd = V.export_vtk(h5, tmp_path / "vtk")
    box_y = load(h5).box[0, 1]
    for k, (_, mb) in enumerate(read_pvd(pvd)):
        walls = blocks(mb, pvd)["walls"]
        objects = walls.cell_data["object"]
        wall = walls.extract_cells(np.flatnonzero(objects == V.WALL))
        lid = walls.extract_cells(np.flatnonzero(objects == V.LID))
        x0, x1, y0, y1, z0, z1 = wall.bounds
        assert x1 == pytest.approx(AMPLITUDE if k % 2 else 0.0, abs=1e-12)  # the wall's face
        assert (x1 - x0, y0, y1, z0, z1) == pytest.approx((D, *box_y, 0.0, 0.09))
        step = k * HALF
        cx, cz = (0.03 + 1e-6 * step, 0.02 - 1e-7 * step) if k else (0.03 + 1e-5, 0.02 - 1e-6)
        x0, x1, _, _, z0, z1 = lid.bounds
        assert ((x0 + x1) / 2, (z0 + z1) / 2) == pytest.approx((cx, cz))
        assert (x1 - x0, z1 - z0) == pytest.approx((LID_X[1] - LID_X[0] + D, D))


def test_pvd_paths_are_relative_so_the_folder_can_move(h5, tmp_path):
    pvd = V.export_vtk(h5, tmp_path / "a")
    assert all(not str(p.relative_to(pvd.parent)).startswith(("/", ".."))
               for _, _, p in V.iter_frame_files(pvd))
    moved = shutil.copytree(tmp_path / "a", tmp_path / "b") / pvd.name
    shutil.rmtree(tmp_path / "a")
    assert len(list(read_pvd(moved))) == 5


def test_glyphs_are_cylinders_of_the_grain_radius_and_thickness(h5, tmp_path):
    pvd = V.export_vtk(h5, tmp_path / "vtk", glyphs=True, compression="lz4")
    data = stored(h5)
    _, mb = next(read_pvd(pvd))
    glyphs = blocks(mb, pvd)["glyphs"]
    per_grain = 2 * V.CYLINDER_SIDES
    assert glyphs.n_points == N * per_grain
    assert set(glyphs.point_data.keys()) == POINT_ARRAYS
    first = glyphs.points[:per_grain]
    x, y, z = data["position"][0][0]
    r = data["radius"][0][0]
    assert np.ptp(first[:, 1]) == pytest.approx(1.2 * D, rel=1e-6)  # the grain thickness
    assert np.hypot(first[:, 0] - x, first[:, 2] - z) == pytest.approx(r, rel=1e-6)
    np.testing.assert_array_equal(glyphs.point_data["id"][:per_grain], 1)


def test_inplane_glyphs_are_spheres(tmp_path):
    h5 = ingest(make_run(tmp_path / "inplane", n_frames=3, kind="inplane"))
    pvd = V.export_vtk(h5, tmp_path / "vtk", glyphs=True)
    _, mb = next(read_pvd(pvd))
    glyphs = blocks(mb, pvd)["glyphs"]
    data = stored(h5)
    per_grain = glyphs.n_points // N
    distance = np.linalg.norm(glyphs.points[:per_grain] - data["position"][0][0], axis=1)
    np.testing.assert_allclose(distance, data["radius"][0][0], rtol=1e-6)


def test_export_again_replaces_the_series_and_leaves_no_temporary_file(h5, tmp_path):
    out = tmp_path / "vtk"
    V.export_vtk(h5, out, glyphs=True)
    run = load(h5)
    run.positions, run.step, run.time = run.positions[:3], run.step[:3], run.time[:3]
    run.elements = {k: v[:3] for k, v in run.elements.items()}
    pvd = V.export_vtk(run, out)
    names = sorted(p.name for p in (out / "pile").iterdir())
    assert names == [f"{part}_{k:06d}.vtp" for part in ("grains", "walls") for k in range(3)]
    assert sorted(p.name for p in out.iterdir()) == ["pile", "pile.pvd"]
    assert len(list(read_pvd(pvd))) == 3


def test_compressed_files_read_back_the_same(h5, tmp_path):
    plain = V.export_vtk(h5, tmp_path / "none")
    for compression in ("lz4", "zlib"):
        packed = V.export_vtk(h5, tmp_path / compression, compression=compression)
        for (_, a), (_, b) in zip(read_pvd(plain), read_pvd(packed)):
            ga, gb = blocks(a, plain)["grains"], blocks(b, packed)["grains"]
            for name in POINT_ARRAYS:
                np.testing.assert_array_equal(ga.point_data[name], gb.point_data[name])


def test_bad_options_are_named_with_their_rule(h5, tmp_path):
    run = load(h5)
    with pytest.raises(V.ViewError, match=r"compression='gzip': must be one of none, lz4"):
        V.export_vtk(run, tmp_path, compression="gzip")
    with pytest.raises(V.ViewError, match=r"frame=5: the run has 5 frames: 0..4, or -5..-1"):
        R.frame_index(run, 5)
    assert R.frame_index(run, -1) == 4
    with pytest.raises(V.ViewError, match="color='pressure': must be one of"):
        R.check_color(run, "pressure")
    run.elements.pop("velocity")
    with pytest.raises(V.ViewError, match="no velocities"):
        R.check_color(run, "speed")


# ---------------------------------------------------------------------------------------------
# pictures

def assert_picture(path, size):
    """Not blank: many colours (the viridis grains, the grey wall), not mostly background."""
    image = iio.imread(path)[..., :3]
    assert image.shape == (size[1], size[0], 3)
    colours = np.unique(image.reshape(-1, 3), axis=0)
    background = (image == 255).all(axis=2).mean()
    assert len(colours) > 20
    assert 0.1 < 1 - background < 0.9
    wall_grey = (np.abs(image.astype(int) - 0x4D).max(axis=2) <= 2).mean()
    assert wall_grey > 0.005
    return image


def test_png_is_rendered_off_screen_and_not_blank(h5, tmp_path):
    png = R.render_png(h5, tmp_path / "last.png", size=(640, 360))
    image = assert_picture(png, (640, 360))
    speed = assert_picture(R.render_png(h5, tmp_path / "speed.png", frame=1, color="speed",
                                        size=(640, 360)), (640, 360))
    assert not np.array_equal(image, speed)


def test_gif_has_one_picture_per_cycle(h5, tmp_path):
    gif = R.render_gif(h5, tmp_path / "cycles.gif", size=(320, 180), color="species")
    frames = iio.imread(gif, index=None)
    assert frames.shape[:3] == (3, 180, 320)  # frames 0, 2, 4: pulled back
    assert len(np.unique(frames[-1].reshape(-1, frames.shape[-1]), axis=0)) > 3


# ---------------------------------------------------------------------------------------------
# the command

def test_view_command_is_registered():
    args = build_parser().parse_args(["view", "runs/x", "--png", "--frame", "2"])
    assert args._main is view_cli.main and args.png == view_cli.DEFAULT and args.frame == 2


def test_view_help_lists_every_colour():
    assert all(c in view_cli.COLOR_HELP for c in R.COLORS)


def run_view(argv):
    return cli.main(["view", *map(str, argv)])


def test_view_ingests_a_run_folder_and_writes_the_last_picture(tmp_path, capsys):
    folder = make_run(tmp_path / "fresh", n_frames=3)
    assert run_view([folder, "--size", "320x180"]) == 0
    assert (folder / "fresh.h5").is_file()
    assert_picture(folder / "fresh_displacement_per_cycle_frame0002.png", (320, 180))
    assert run_view([folder / "fresh.h5", "--vtk", tmp_path / "v", "--png", tmp_path / "p.png",
                     "--frame", "1", "--color", "species", "--size", "320x180"]) == 0
    assert (tmp_path / "v" / "fresh.pvd").is_file() and (tmp_path / "p.png").is_file()


@pytest.mark.parametrize("argv, message", [
    (["--frame", "9"], "--frame 9: the run has 5 frames: 0..4, or -5..-1 from the end"),
    (["--color", "pressure"], "--color pressure: must be one of displacement_per_cycle"),
    (["--size", "10x10"], "--size 10x10: must be two pixel counts"),
    (["--size", "large"], "--size large: must be WIDTHxHEIGHT in pixels"),
    (["--vtk", "--compression", "gzip"], "--compression gzip: must be one of none, lz4, zlib"),
    (["--glyphs"], "--glyphs and --compression go with --vtk"),
])
def test_view_rejects_bad_options_naming_option_value_and_rule(h5, tmp_path, capsys, argv,
                                                               message):
    assert run_view([h5, *argv]) == 2
    assert message in capsys.readouterr().err


def test_view_rejects_what_is_not_a_run(tmp_path, capsys):
    assert run_view([tmp_path / "nothing"]) == 2
    assert "RUN_DIR_OR_H5" in capsys.readouterr().err
    assert run_view([tmp_path]) == 2
    assert "no manifest.json" in capsys.readouterr().err


# ---------------------------------------------------------------------------------------------
# a real run

@pytest.mark.liggghts
def test_real_run_with_a_lid_exports_and_renders(tiny_dict, tmp_path):
    from liggghts_driver.derived import derive
    from liggghts_driver.runner import run_scene
    from liggghts_driver.scene import apply_overrides, scene_from_dict

    scene = scene_from_dict(apply_overrides(tiny_dict, {"lid": {"mass_kg": 0.02}}))
    folder = tmp_path / "tiny"
    manifest = run_scene(scene, folder, progress=False)
    assert run_view([folder, "--vtk", "--png", "--size", "640x360"]) == 0
    d = derive(scene)
    h5 = folder / "tiny.h5"
    data = stored(h5)
    pvd = folder / "vtk" / "tiny.pvd"
    frames = list(read_pvd(pvd))
    assert len(frames) == d.n_frames == 3
    for k, (t, mb) in enumerate(frames):
        parts = blocks(mb, pvd)
        grains = parts["grains"]
        assert grains.n_points == manifest["grains"]
        np.testing.assert_array_equal(grains.points, data["position"][k])
        np.testing.assert_array_equal(grains.point_data["velocity"], data["velocity"][k])
        assert t == pytest.approx(k * d.steps_per_half_cycle * d.timestep_s)
        objects = parts["walls"].cell_data["object"]
        assert sorted(set(objects)) == [V.WALL, V.LID]
        wall = parts["walls"].extract_cells(np.flatnonzero(objects == V.WALL))
        assert wall.bounds[1] == pytest.approx(scene.bulldozer.amplitude_m if k % 2 else 0.0,
                                               abs=1e-8)
    assert_picture(folder / "tiny_displacement_per_cycle_frame0002.png", (640, 360))
