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
from .runfolder import (CONTACTS_FILE, FILL_FILE, FORCE_FILE, PACKING_FILE, SETTLED_FILE, WALL_CONTACTS_FILE,
                        WALL_STL, force_columns, strobe_file)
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


def _pair_matrix(values: dict[tuple[int, int], float], default: float) -> list[list[str]]:
    rows = []
    for i in range(1, dv.N_TYPES + 1):
        row = []
        for j in range(1, dv.N_TYPES + 1):
            v = values.get((i, j), values.get((j, i), default))
            row.append(f"{v:.10g}")
        rows.append(row)
    return rows


def _tan(deg: float) -> float:
    return math.tan(math.radians(deg))


def motion_command(scene: Scene) -> str:
    """The move/mesh fix: x(t) = x0 (1 - cos wt) / 2 for cosine, or a constant-speed triangle.

    viblin moves by sum_k C_k [cos(k w t + p_k) - cos(p_k)]; at t = T/2 every odd term
    contributes -2 C_k, so normalising the C_k to sum to -x0/2 puts the pushed extreme at x0
    exactly, whatever the number of harmonics kept.
    """
    b = scene.bulldozer
    if b.waveform == "cosine":
        ks, cs = [1], [-b.amplitude_m / 2]
    else:
        ks = list(range(1, 2 * TRIANGLE_ORDER, 2))
        w = [1 / k**2 for k in ks]
        cs = [-b.amplitude_m / 2 * wk / sum(w) for wk in w]
    amps = " ".join(f"{c:.12g}" for c in cs)
    phases = " ".join("0" for _ in ks)
    periods = " ".join(f"{b.period_s / k:.12g}" for k in ks)
    return (f"fix wallmove all move/mesh mesh bulldozer viblin axis 1.0 0.0 0.0 order {len(ks)} "
            f"amplitude {amps} phase {phases} period {periods}")


def _dump_format(columns: list[str]) -> str:
    return " ".join("%d" if c in ("id", "type") else "%.10e" for c in columns)


def cylinders_context(scene: Scene, d: Derived) -> dict:
    """The multisphere templates (one per diameter class), their seeds and the insertion region."""
    lay = cylinder_layout(scene)
    L = lay["length_m"]
    seed = d.seeds[1]
    sizes = []
    total = sum(s["mass_kg"] for s in lay["sizes"])
    for s in lay["sizes"]:
        seed = next_prime(seed + 1)
        sizes.append({**s, "seed": seed, "mass_fraction": s["mass_kg"] / total,  # LIGGGHTS takes mass fractions: these give equal numbers
                      "inertia": [f"{v:.10g}" for v in s["inertia"]]})
    dist_seed = next_prime(seed + 1)
    insert_seed = next_prime(dist_seed + 1)
    margin = 0.6 * d.diameter_max_m
    half_y = 0.5 * (d.plate_y_m - L / 2)  # centres this close to mid-gap: no body starts in a plate
    region = (margin, scene.geometry.length_m - margin, -half_y, half_y, margin, d.box_z_m[1] - 2 * d.diameter_max_m)
    return {"sizes": sizes, "spheres": lay["spheres"], "n_core": lay["n_core"], "end_spheres": lay["end_spheres"],
            "dist_seed": dist_seed, "insert_seed": insert_seed, "fill_region": region,
            "check_fraction": CYLINDER_CHECK_FRACTION}


def context(scene: Scene, d: Derived | None = None, packing: bool = False, resume: ck.Plan | None = None,
            directory=None) -> dict:
    d = d or derive(scene)
    mat = scene.material
    T = {"grain": dv.TYPE_GRAIN, "bulldozer": dv.TYPE_BULLDOZER, "floor": dv.TYPE_FLOOR,
         "plate": dv.TYPE_PLATE, "lid": dv.TYPE_LID}
    plate_deg = mat.plate_friction_deg if mat.plate_friction_deg is not None else mat.wall_friction_deg
    floor_deg = mat.floor_friction_deg if mat.floor_friction_deg is not None else mat.friction_deg
    mu = _tan(mat.friction_deg)
    friction = _pair_matrix({(T["grain"], T["bulldozer"]): _tan(mat.wall_friction_deg),
                             (T["grain"], T["floor"]): _tan(floor_deg),
                             (T["grain"], T["plate"]): _tan(plate_deg),
                             (T["lid"], T["bulldozer"]): _tan(mat.wall_friction_deg),
                             (T["lid"], T["floor"]): _tan(mat.wall_friction_deg),
                             (T["lid"], T["plate"]): _tan(plate_deg)}, mu)
    rolling = (_pair_matrix({(i, j): 0.0 for i in range(1, dv.N_TYPES + 1) for j in range(1, dv.N_TYPES + 1)
                             if (i, j) != (T["grain"], T["grain"])}, mat.rolling_friction)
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
        "types": T, "n_types": dv.N_TYPES,
        "restitution": _pair_matrix({}, mat.restitution), "friction": friction, "rolling": rolling,
        "thermo_every": thermo,
        "sin_slope": math.sin(math.radians(scene.geometry.initial_slope_deg)),
        "cos_slope": math.cos(math.radians(scene.geometry.initial_slope_deg)), "motion": motion_command(scene),
        "packing": packing, "packing_file": PACKING_FILE, "settled_file": SETTLED_FILE,
        "fill_file": FILL_FILE, "fill_count": d.lattice_nx * d.lattice_nz,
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
    """The bulldozer: a rectangle in the plane x = 0 spanning the box across y and up to the top."""
    d = d or derive(scene)
    eps = 0.1 * scene.grains.diameter_m
    y0, y1 = d.box_y_m[0] + eps, d.box_y_m[1] - eps
    z0, z1 = 0.0, d.wall_height_m
    corners = [(0.0, y0, z0), (0.0, y1, z0), (0.0, y1, z1), (0.0, y0, z1)]
    lines = ["solid bulldozer"]
    for tri in ((0, 1, 2), (0, 2, 3)):
        lines.append("  facet normal 1 0 0\n    outer loop")
        lines += [f"      vertex {x:.10g} {y:.10g} {z:.10g}" for x, y, z in (corners[i] for i in tri)]
        lines.append("    endloop\n  endfacet")
    lines.append("endsolid bulldozer")
    return "\n".join(lines) + "\n"


def fill_data(scene: Scene, d: Derived | None = None) -> str:
    """The initial packing as a LIGGGHTS data file: a square lattice of grains with uniform random
    diameters D (1 +/- polydispersity), drawn from the scene's seed (the same on any process count).
    For cylinders, the box alone: multisphere bodies are inserted by the deck."""
    d = d or derive(scene)
    if scene.model.kind == "cylinders":
        (x0, x1), (y0, y1), (z0, z1) = d.box_x_m, d.box_y_m, d.box_z_m
        return "\n".join([f"LIGGGHTS data file: the box of scene {scene.name} (cylinders are inserted)", "",
                          "0 atoms", f"{dv.N_TYPES} atom types", "",
                          f"{x0:.10g} {x1:.10g} xlo xhi", f"{y0:.10g} {y1:.10g} ylo yhi",
                          f"{z0:.10g} {z1:.10g} zlo zhi"]) + "\n"
    gr = scene.grains
    rng = np.random.default_rng(scene.model.seed)
    s = d.lattice_spacing_m
    ix, iz = np.meshgrid(np.arange(d.lattice_nx), np.arange(d.lattice_nz), indexing="ij")
    n = ix.size
    x = (ix.ravel() + 0.5) * s + rng.uniform(-0.01, 0.01, n) * s
    z = (iz.ravel() + 0.5) * s
    y = (rng.uniform(-0.02, 0.02, n) * gr.diameter_m if scene.model.kind == "plates" else np.zeros(n))
    diam = gr.diameter_m * (1 + gr.polydispersity * rng.uniform(-1, 1, n))
    density = 1.5 * gr.density_kg_m3 * d.thickness_m / diam
    (x0, x1), (y0, y1), (z0, z1) = d.box_x_m, d.box_y_m, d.box_z_m
    head = [f"LIGGGHTS data file: initial lattice of scene {scene.name}", "",
            f"{n} atoms", f"{dv.N_TYPES} atom types", "",
            f"{x0:.10g} {x1:.10g} xlo xhi", f"{y0:.10g} {y1:.10g} ylo yhi", f"{z0:.10g} {z1:.10g} zlo zhi",
            "", "Atoms", ""]
    rows = [f"{i + 1} {dv.TYPE_GRAIN} {diam[i]:.10g} {density[i]:.10g} {x[i]:.10g} {y[i]:.10g} {z[i]:.10g}"
            for i in range(n)]
    return "\n".join(head + rows) + "\n"
