"""Render a scene into a LIGGGHTS deck (Jinja2, strict undefined) and the bulldozer mesh."""
from __future__ import annotations

import math
from importlib import resources

import jinja2
import numpy as np

from . import checkpoints as ck
from . import derived as dv
from .derived import Derived, cylinder_layout, derive, next_prime
from .errors import InvalidInput
from .runfolder import (BODIES_FILE, CONTACTS_FILE, FACE_FILE, FILL_FILE, FLOOR_FILE, FORCE_FILE, PACKING_FILE, SETTLED_FILE,
                        WALL_CONTACTS_FILE, WALL_STL, force_columns, strobe_file)
from .scene import Scene

TEMPLATE = "bulldozer.in.j2"
# columns of the contact dumps (output.contacts) as LIGGGHTS 3.8 orders them; analysis/io/contacts.py reads them
PAIR_CONTACT_COLUMNS = 22
WALL_CONTACT_COLUMNS = 19
CONTACT_DELTA_COLUMN = 19
TRIANGLE_ORDER = 15  # odd harmonics kept in the triangle wave (1, 3, ..., 29)
# cylinders: LIGGGHTS' timestep check rates the small rim spheres as free spheres; they move with
# the body's mass, so its warning is raised from this fraction of their Rayleigh time instead of 0.25
CYLINDER_CHECK_FRACTION = 0.5


def _environment() -> jinja2.Environment:
    loader = jinja2.FileSystemLoader(str(resources.files("liggghts_driver.templates")))
    return jinja2.Environment(loader=loader, undefined=jinja2.StrictUndefined,
                              trim_blocks=True, lstrip_blocks=True, keep_trailing_newline=True)


def _pair_matrix(values: dict[tuple[int, int], float], default: float, n_types: int = dv.N_TYPES) -> list[list[str]]:
    rows = []
    for i in range(1, n_types + 1):
        row = []
        for j in range(1, n_types + 1):
            v = values.get((i, j), values.get((j, i), default))
            row.append(f"{v:.10g}")
        rows.append(row)
    return rows


def _tan(deg: float) -> float:
    return math.tan(math.radians(deg))


def motion_command(scene: Scene, d: Derived | None = None) -> str:
    """The move/mesh fix: x(t) = x0 (1 - cos wt) / 2 for cosine, or a constant-speed triangle.

    viblin moves by sum_k C_k [cos(k w t + p_k) - cos(p_k)]; at t = T/2 every odd term
    contributes -2 C_k, so normalising the C_k to sum to -x0/2 puts the pushed extreme at x0
    exactly, whatever the number of harmonics kept.
    """
    b = scene.bulldozer
    if b.drive == "box":
        return shake_command(scene, d or derive(scene))
    ks, cs = _harmonics(scene)
    amps = " ".join(f"{c:.12g}" for c in cs)
    phases = " ".join("0" for _ in ks)
    periods = " ".join(f"{b.period_s / k:.12g}" for k in ks)
    return (f"fix wallmove all move/mesh mesh bulldozer viblin axis 1.0 0.0 0.0 order {len(ks)} "
            f"amplitude {amps} phase {phases} period {periods}")


def shake_command(scene: Scene, d: Derived) -> str:
    """drive = box: the box moves by x(t) = x0 (1 - cos wt) / 2 and the grains are followed in its
    frame, where every grain feels the inertial acceleration -x''(t) = -(x0/2) w^2 cos(wt) along x
    (a second gravity, evaluated every step from t = step * dt: continuous across a restart, whose
    step it keeps). The wall's mesh stays at rest."""
    b = scene.bulldozer
    w = 2 * math.pi / b.period_s
    return (f"variable        shake equal {-b.amplitude_m / 2 * w**2:.12g}*cos({w:.12g}*step*{d.timestep_s:.17g})     "
            "# the box's inertial acceleration along x (m/s^2)\n"
            "fix shake       all gravity v_shake vector 1.0 0.0 0.0     # the box is shaken; the wall is at rest in it")


def _harmonics(scene: Scene) -> tuple[list[int], list[float]]:
    b = scene.bulldozer
    if b.waveform == "cosine":
        return [1], [-b.amplitude_m / 2]
    ks = list(range(1, 2 * TRIANGLE_ORDER, 2))
    w = [1 / k**2 for k in ks]
    return ks, [-b.amplitude_m / 2 * wk / sum(w) for wk in w]


def face_motion(scene: Scene, d: Derived) -> tuple[str, str]:
    """(displacement, velocity) formulas of the wall's motion for `fix move variable`, the same
    sum of harmonics as the mesh's viblin motion; t = step * dt from the start of the cycles."""
    ks, cs = _harmonics(scene)
    t = f"(step*{d.timestep_s:.17g})"
    w = [2 * math.pi * k / scene.bulldozer.period_s for k in ks]
    dx = "+".join(f"({c:.12g})*(cos({wk:.12g}*{t})-1)" for c, wk in zip(cs, w))
    vx = "+".join(f"({-c * wk:.12g})*sin({wk:.12g}*{t})" for c, wk in zip(cs, w))
    return dx, vx


def _dump_format(columns: list[str]) -> str:
    return " ".join("%d" if c in ("id", "type") else "%.10e" for c in columns)


def cylinders_context(scene: Scene, d: Derived) -> dict:
    """The multisphere templates (one per diameter class, and as many again for turned grains),
    their seeds and the insertion region."""
    lay = cylinder_layout(scene)
    L = lay["length_m"]
    seed = d.seeds[1]
    sizes = []
    templates = lay["sizes"] + lay["turned"]
    total = sum(s["number_fraction"] * s["mass_kg"] for s in templates)
    for s in templates:
        seed = next_prime(seed + 1)
        # LIGGGHTS takes mass fractions: these give the classes' number fractions
        sizes.append({**s, "seed": seed, "mass_fraction": s["number_fraction"] * s["mass_kg"] / total,
                      "inertia": [f"{v:.10g}" for v in s["inertia"]],
                      "atom_type": dv.TYPE_TURNED if s["turned"] else dv.TYPE_GRAIN})
    dist_seed = next_prime(seed + 1)
    insert_seed = next_prime(dist_seed + 1)
    margin = 0.6 * d.diameter_max_m
    # half the body's reach across the gap: L/2 upright, d/2 turned
    reach = max([L] + [s["diameter_m"] for s in lay["turned"]]) / 2
    half_y = 0.5 * (d.plate_y_m - reach)  # centres this close to mid-gap: no body starts in a plate
    region = (margin, scene.geometry.length_m - margin, -half_y, half_y, margin, d.box_z_m[1] - 2 * d.diameter_max_m)
    return {"sizes": sizes, "spheres": lay["spheres"], "n_core": lay["n_core"], "end_spheres": lay["end_spheres"],
            "dist_seed": dist_seed, "insert_seed": insert_seed, "fill_region": region,
            "check_fraction": CYLINDER_CHECK_FRACTION, "turned": bool(lay["turned"]),
            "upright_templates": len(lay["sizes"])}


def context(scene: Scene, d: Derived | None = None, packing: bool = False, resume: ck.Plan | None = None,
            directory=None) -> dict:
    d = d or derive(scene)
    mat = scene.material
    T = {"grain": dv.TYPE_GRAIN, "bulldozer": dv.TYPE_BULLDOZER, "floor": dv.TYPE_FLOOR,
         "plate": dv.TYPE_PLATE, "lid": dv.TYPE_LID, "turned": dv.TYPE_TURNED}
    n_types = dv.atom_types(scene)
    grain_types = [T["grain"]] + ([T["turned"]] if n_types >= T["turned"] else [])
    plate_deg = mat.plate_friction_deg if mat.plate_friction_deg is not None else mat.wall_friction_deg
    floor_deg = mat.floor_friction_deg if mat.floor_friction_deg is not None else mat.friction_deg
    mu = _tan(mat.friction_deg)
    pairs = {(T["lid"], T["bulldozer"]): _tan(mat.wall_friction_deg),
             (T["lid"], T["floor"]): _tan(mat.wall_friction_deg),
             (T["lid"], T["plate"]): _tan(plate_deg)}
    for g in grain_types:  # turned grains are of the grains' material
        pairs.update({(g, T["bulldozer"]): _tan(mat.wall_friction_deg), (g, T["floor"]): _tan(floor_deg),
                      (g, T["plate"]): _tan(plate_deg)})
    friction = _pair_matrix(pairs, mu, n_types)
    rolling = (_pair_matrix({(i, j): 0.0 for i in range(1, n_types + 1) for j in range(1, n_types + 1)
                             if not (i in grain_types and j in grain_types)}, mat.rolling_friction, n_types)
               if mat.rolling_friction > 0 else None)
    thermo = scene.numerics.thermo_every or max(100, d.steps_per_half_cycle // 10)
    columns = list(scene.output.dump_columns)
    cylinders = scene.model.kind == "cylinders"
    if cylinders and packing:
        raise InvalidInput("a settled pile cannot be reused by a cylinders run: a LIGGGHTS data file does not "
                           "keep multisphere bodies (run it without a packing)")
    return {
        "scene": scene, "d": d, "g": scene.geometry, "gr": scene.grains, "mat": mat,
        "b": scene.bulldozer, "lid": scene.lid, "plates": scene.model.kind in ("plates", "cylinders"),
        "cylinders": cylinders, "cyl": cylinders_context(scene, d) if cylinders else None,
        "types": T, "n_types": n_types,
        "restitution": _pair_matrix({}, mat.restitution, n_types), "friction": friction, "rolling": rolling,
        "thermo_every": thermo,
        "sin_slope": math.sin(math.radians(scene.geometry.initial_slope_deg)),
        "cos_slope": math.cos(math.radians(scene.geometry.initial_slope_deg)), "motion": motion_command(scene, d),
        "packing": packing, "packing_file": PACKING_FILE, "settled_file": SETTLED_FILE,
        "fill_file": FILL_FILE, "fill_count": d.fill_count, "floor_file": FLOOR_FILE, "face_file": FACE_FILE,
        "face_motion": (face_motion(scene, d) if scene.bulldozer.drive == "wall" else ("0.0", "0.0"))
        if d.rough_face_count else None,
        "bodies_file": BODIES_FILE,
        "turned_marker": " turned=${nturned}" if cylinders and scene.grains.turned_fraction > 0 else "",
        "wall_stl": WALL_STL, "strobe_file": strobe_file(scene.output.dump_format), "force_file": FORCE_FILE,
        "force_columns": force_columns(scene.lid is not None), "gravity_m_s2": dv.GRAVITY_M_S2,
        "dump_columns": columns,
        "contacts": scene.output.contacts, "contacts_file": CONTACTS_FILE, "wall_contacts_file": WALL_CONTACTS_FILE,
        "pair_contact_columns": PAIR_CONTACT_COLUMNS, "wall_contact_columns": WALL_CONTACT_COLUMNS,
        "contact_delta_column": CONTACT_DELTA_COLUMN,
        "dump_format_line": _dump_format(columns) if scene.output.dump_format == "text" else "",
        **ck.deck_context(scene, d, resume, directory), "kept": ck.KEPT, "checkpoint_every": ck.every_cycles(scene),
    }


def render_deck(scene: Scene, d: Derived | None = None, packing: bool = False, resume: ck.Plan | None = None,
                directory=None) -> str:
    """The deck; with `packing`, it starts from a settled pile (packing.data) instead of the lattice;
    with a `resume` plan that goes on, from that checkpoint of the run folder `directory`."""
    return _environment().get_template(TEMPLATE).render(**context(scene, d, packing, resume, directory))


def wall_stl(scene: Scene, d: Derived | None = None) -> str:
    """The bulldozer: a rectangle in the plane x = 0 (behind the grains of a rough face) spanning
    the box across y, from the floor (above the row of a rough floor) to the top."""
    d = d or derive(scene)
    eps = 0.1 * scene.grains.diameter_m
    y0, y1 = d.box_y_m[0] + eps, d.box_y_m[1] - eps
    z0, z1 = d.wall_bottom_m, d.wall_height_m
    x = d.wall_mesh_x_m
    corners = [(x, y0, z0), (x, y1, z0), (x, y1, z1), (x, y0, z1)]
    lines = ["solid bulldozer"]
    for tri in ((0, 1, 2), (0, 2, 3)):
        lines.append("  facet normal 1 0 0\n    outer loop")
        lines += [f"      vertex {x:.10g} {y:.10g} {z:.10g}" for x, y, z in (corners[i] for i in tri)]
        lines.append("    endloop\n  endfacet")
    lines.append("endsolid bulldozer")
    return "\n".join(lines) + "\n"


def _diameters(scene: Scene, d: Derived, rng: np.random.Generator) -> np.ndarray:
    """Every grain's diameter: d_class (1 + polydispersity U(-1, 1)), exactly d.small_count small
    ones at random places in the list."""
    gr = scene.grains
    n = d.fill_count
    base = np.full(n, gr.diameter_m)
    if d.small_count:
        base[rng.permutation(n)[:d.small_count]] = gr.diameter_m * gr.small_diameter_ratio
    return base * (1 + gr.polydispersity * rng.uniform(-1, 1, n))


def _lattice_positions(d: Derived, rng: np.random.Generator, z_base: float) -> tuple[np.ndarray, np.ndarray]:
    s = d.lattice_spacing_m
    ix, iz = np.meshgrid(np.arange(d.lattice_nx), np.arange(d.lattice_nz), indexing="ij")
    x = (ix.ravel() + 0.5) * s + rng.uniform(-0.01, 0.01, ix.size) * s
    return x, z_base + (iz.ravel() + 0.5) * s


def random_placement(diameters_m: np.ndarray, x_range_m: tuple[float, float], z_range_m: tuple[float, float],
                     rng: np.random.Generator, max_tries_per_grain: int = 2000) -> tuple[np.ndarray, np.ndarray]:
    """Random sequential addition of disks (largest first) in a rectangle, no two overlapping:
    each disk lies wholly inside; raises InvalidInput when a disk finds no room."""
    order = np.argsort(-diameters_m, kind="stable")
    r = diameters_m / 2
    cell = diameters_m.max()
    grid: dict[tuple[int, int], list[int]] = {}
    x, z = np.full(len(r), np.nan), np.full(len(r), np.nan)
    for i in order:
        lo_x, hi_x = x_range_m[0] + r[i], x_range_m[1] - r[i]
        lo_z, hi_z = z_range_m[0] + r[i], z_range_m[1] - r[i]
        for _ in range(max_tries_per_grain):
            cx, cz = rng.uniform(lo_x, hi_x), rng.uniform(lo_z, hi_z)
            kx, kz = int(cx // cell), int(cz // cell)
            near = [j for a in (kx - 1, kx, kx + 1) for b in (kz - 1, kz, kz + 1) for j in grid.get((a, b), ())]
            if not near or np.all(np.hypot(x[near] - cx, z[near] - cz) >= r[near] + r[i]):
                x[i], z[i] = cx, cz
                grid.setdefault((kx, kz), []).append(i)
                break
        else:
            raise InvalidInput(f"random fill: no room for grain {i + 1} of {len(r)} after {max_tries_per_grain} "
                               f"tries in x {x_range_m}, z {z_range_m} m (raise the region or lower the count)")
    return x, z


def fill_data(scene: Scene, d: Derived | None = None) -> str:
    """The initial packing as a LIGGGHTS data file, drawn from the scene's seed (the same on any
    process count): the grains (a square lattice, or placed at random in a taller region, with
    diameters of one size or a mixture, each uniform in d (1 +/- polydispersity)), then the fixed
    floor row (type floor) when the floor is rough. For cylinders, the box alone: multisphere
    bodies are inserted by the deck."""
    d = d or derive(scene)
    (x0, x1), (y0, y1), (z0, z1) = d.box_x_m, d.box_y_m, d.box_z_m
    box = [f"{x0:.10g} {x1:.10g} xlo xhi", f"{y0:.10g} {y1:.10g} ylo yhi", f"{z0:.10g} {z1:.10g} zlo zhi"]
    if scene.model.kind == "cylinders":
        return "\n".join([f"LIGGGHTS data file: the box of scene {scene.name} (cylinders are inserted)", "",
                          "0 atoms", f"{dv.atom_types(scene)} atom types", "", *box]) + "\n"
    gr = scene.grains
    rng = np.random.default_rng(scene.model.seed)
    n = d.fill_count
    z_base = gr.diameter_m if scene.geometry.rough_floor else 0.0
    # draws in this order: a lattice fill of one size is the same as before these options existed
    if d.fill == "random":
        diam = _diameters(scene, d, rng)
        x, z = random_placement(diam, (0.0, scene.geometry.length_m), (z_base, d.fill_top_m), rng)
    else:
        x, z = _lattice_positions(d, rng, z_base)
    y = (rng.uniform(-0.02, 0.02, n) * gr.diameter_m if scene.model.kind == "plates" else np.zeros(n))
    if d.fill != "random":
        diam = _diameters(scene, d, rng)
    types = np.full(n, dv.TYPE_GRAIN)
    if d.rough_floor_count:
        fx = np.linspace(*d.rough_floor_x_m, d.rough_floor_count)
        x, y, z = np.concatenate([x, fx]), np.concatenate([y, np.zeros_like(fx)]), np.concatenate([z, np.full_like(fx, gr.diameter_m / 2)])
        diam = np.concatenate([diam, np.full_like(fx, gr.diameter_m)])
        types = np.concatenate([types, np.full(fx.size, dv.TYPE_FLOOR)])
    if d.rough_face_count:
        # the lowest grain (`derived.face_layout`), then the column of diameter D
        fz = np.concatenate([[d.face_bottom_z_m],
                             d.face_column_z_m + np.arange(d.rough_face_count - 1) * gr.diameter_m])
        fd = np.concatenate([[d.face_bottom_diameter_m], np.full(d.rough_face_count - 1, gr.diameter_m)])
        x, y, z = np.concatenate([x, -fd / 2]), np.concatenate([y, np.zeros_like(fz)]), np.concatenate([z, fz])
        diam = np.concatenate([diam, fd])
        types = np.concatenate([types, np.full(fz.size, dv.TYPE_BULLDOZER)])
    density = 1.5 * gr.density_kg_m3 * d.thickness_m / diam
    head = [f"LIGGGHTS data file: initial {d.fill} fill of scene {scene.name}"
            + (f", {d.rough_floor_count} fixed floor grains" if d.rough_floor_count else "")
            + (f", {d.rough_face_count} grains of the wall's rough face" if d.rough_face_count else ""), "",
            f"{len(x)} atoms", f"{dv.N_TYPES} atom types", "", *box, "", "Atoms", ""]
    rows = [f"{i + 1} {types[i]} {diam[i]:.10g} {density[i]:.10g} {x[i]:.10g} {y[i]:.10g} {z[i]:.10g}"
            for i in range(len(x))]
    return "\n".join(head + rows) + "\n"
