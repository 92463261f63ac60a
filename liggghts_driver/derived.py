"""Quantities derived from a scene, computed in one place: grain mass, timestep, steps, box."""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from scipy.constants import g as GRAVITY_M_S2  # standard gravity, m/s^2: decks and analysis alike
# Area fraction of a settled random packing of slightly polydisperse disks, used only to
# estimate the grain count before the run; the real count is measured after settling.
RANDOM_AREA_FRACTION = 0.83
LATTICE_SLACK = 1.02  # fill-lattice spacing in largest diameters: no initial overlaps
FILL_FACTOR = 1.3  # the lattice is filled this much above h0, settled, then trimmed to h0
# random fill: the lattice's grains placed at random at this area fraction (random sequential
# addition of disks jams near 0.547; below it placement is quick), in a taller region
RANDOM_FILL_FRACTION = 0.4

# cylinders: a polydisperse pile is inserted from this many diameter classes (one template each)
CYLINDER_SIZES = 5
CYLINDER_END_SPHERES = 3  # default spheres on the rim of each end face
# with turned grains: top, bottom and both plates on each rim of a turned grain (an even count)
CYLINDER_TURNED_END_SPHERES = 4
CYLINDER_SETTLE_EXTRA_S = 0.1  # after the fall from the insertion region, before the first settling

# in D: the mesh behind a rough face, and the wall's lower edge above a rough floor; the gap keeps
# fixed grains out of contact with the mesh (and the face's column of D grains out of the floor
# row), and is too narrow for any grain
ROUGH_MESH_GAP = 1.02
# The overlap budget (numerics.max_overlap) and the Young's modulus derived from it, see
# `largest_contact_force`: a closed form the driver computes itself, calibrated on measured runs.
MAX_OVERLAP = 0.01  # default numerics.max_overlap, in mean diameters
PASSIVE_PHI_DEG = 30.0  # bulk friction angle for the passive coefficient when bulk_friction_deg is not given
FORCE_CHAIN_FACTOR = 10.0  # largest contact force over the mean one at the passive wall load

# LIGGGHTS atom types; the wall objects carry their own type so each pair has its own friction
TYPE_GRAIN, TYPE_BULLDOZER, TYPE_FLOOR, TYPE_PLATE, TYPE_LID = 1, 2, 3, 4, 5
N_TYPES = 5
# cylinders with grains.turned_fraction > 0: the spheres of turned grains, the grains' material;
# the type column of the dump tells them apart. Only then do decks declare a 6th type, so the
# decks (and the restarts) of every other scene keep their 5.
TYPE_TURNED = 6


def atom_types(scene) -> int:
    """The atom types a scene's deck and data file declare."""
    return TYPE_TURNED if scene.grains.turned_fraction > 0 else N_TYPES


def next_prime(n: int) -> int:
    def is_prime(k):
        if k < 2 or k % 2 == 0:
            return k == 2
        return all(k % p for p in range(3, int(math.isqrt(k)) + 1, 2))

    while not is_prime(n):
        n += 1
    return n


@dataclass(frozen=True)
class Derived:
    diameter_min_m: float  # smallest grain (of the small size in a mixture)
    diameter_max_m: float
    thickness_m: float  # layer thickness: the cylinder length L
    grain_mass_kg: float  # of a grain of mean diameter: a cylinder D x L
    sphere_density_kg_m3: float  # of the mean sphere carrying the cylinder's mass
    shear_modulus_pa: float
    rayleigh_time_s: float  # of the smallest grain
    timestep_s: float
    rayleigh_fraction: float
    steps_per_half_cycle: int
    steps_per_force_sample: int
    cycle_steps: int
    settle_steps: int
    frames_per_cycle: int
    n_frames: int
    n_grains_estimate: int
    lattice_spacing_m: float
    lattice_nx: int
    lattice_nz: int
    fill_height_m: float
    box_x_m: tuple[float, float]
    box_y_m: tuple[float, float]
    box_z_m: tuple[float, float]
    plate_y_m: float | None  # plates at +/- this y
    wall_height_m: float
    skin_m: float
    lid_spacing_m: float | None
    lid_x_m: tuple[float, float] | None
    lid_z_m: float | None
    lid_count: int | None
    lid_sphere_density_kg_m3: float | None
    seeds: tuple[int, int]  # primes above 10000 for LIGGGHTS' random()
    particle_steps_estimate: float
    inertial_number: float  # estimate at the wall's top speed, sheared over h0, at mid-depth pressure
    spheres_per_grain: int  # 1 for the sphere kinds; the spheres of one cylinder
    fill_steps: int  # cylinders: steps of the insertion stage (fall included); 0 for the lattice fill
    fill: str  # lattice or random
    fill_count: int  # grains written to the fill (= lattice_nx * lattice_nz sites for either fill)
    fill_top_m: float  # top of the filled region: the lattice or the random-placement region
    small_count: int  # small grains among fill_count (0 without a mixture)
    turned_count: int  # cylinders: turned grains (axis along x) among fill_count inserted (0 without)
    rough_floor_x_m: tuple[float, float] | None  # centres of the first and last fixed floor grain
    rough_floor_count: int  # fixed floor grains, of diameter D, at most D apart, centred at z = D/2
    rough_face_count: int  # grains carried by the wall, the lowest one included (`face_layout`)
    face_bottom_diameter_m: float | None  # the face's lowest grain: the smallest grains' diameter
    face_bottom_z_m: float | None  # its centre: as low as any loose grain's centre at the wall
    face_column_z_m: float | None  # centre of the lowest grain of diameter D above it
    initial_surface_wall_m: float  # height of the initial free surface at the wall (`initial_surface`)
    initial_surface_top_m: float | None  # its height beyond the sloped stretch, None when it slopes all the way
    wall_mesh_x_m: float  # the mesh plane at rest: 0, or behind the rough face's grains
    wall_bottom_m: float  # the wall's lower edge (its mesh and rough face): 0, or above a rough floor
    youngs_modulus_pa: float  # as given, or the softest within the overlap budget
    youngs_modulus_source: str  # "scene" or "overlap budget"
    predicted_max_overlap_m: float  # Hertz at the largest contact force (`largest_contact_force`)
    predicted_max_overlap_rel: float  # the same in mean diameters

    def to_dict(self) -> dict:
        return asdict(self)


def rayleigh_time(radius_m: float, density_kg_m3: float, shear_modulus_pa: float, poisson: float) -> float:
    """Rayleigh time of a sphere, as LIGGGHTS' check/timestep/gran computes it."""
    return math.pi * radius_m * math.sqrt(density_kg_m3 / shear_modulus_pa) / (0.1631 * poisson + 0.8766)


def cylinder_layout(scene) -> dict:
    """The cylinders' sphere model: diameter classes and, for each, the spheres of one d x L body.

    Each cylinder (axis along y, centre at the origin) is
    - a core of `n_core` spheres of diameter c = min(d, L) on the axis (odd, one at the centre,
      at most c/2 apart), the disc where the grains touch in the plane (of diameter L, not d, for
      grains wider than L: the rims below then reach d/2 at 2 x `end` points);
    - two rims of `end` spheres of radius min(d, L)/4, centred at y = +/-(L/2 - r) and a distance
      d/2 - r from the axis, so that they reach the end faces (y = +/-L/2) and the edge of the disc
      (d/2); the two rims are staggered by half a step. They rest on the plates off the axis, so the
      plate friction resists the grain's rotation in the plane as on a flat end.
    The body has the mass and inertia tensor of a solid d x L cylinder. The first sphere of every
    body is the central core sphere: the stroboscopic dump writes that one, at the body's centre.
    It turns about y only (`tflag off on off`), as a real cylinder between the plates nearly does
    (the gap leaves a 5 x 5 mm cylinder 2.9 degrees of tilt, a 3 x 5 mm one 5.2): the sphere model
    has rounded, gapped rims, and with its tilts free it tumbled through the gap (10-16% of the
    upright grains of a bidisperse pile beyond 10 degrees, some to 90), and with 42 degree plate
    friction a tilted 3 mm grain wedged a sphere's centre past a plate, where the plane wall pushes
    it outwards, until the run lost it.

    With grains.turned_fraction > 0, `turned` holds a second family, one template per class, of
    cylinders lying in the plane of the layer (axis along x): the same spheres with x and y
    swapped, except that both rims start at the top of the side (angle measured from +z about the
    axis) and are not staggered, so that with an even `end` each rim has a sphere at the top and
    the bottom of the side in the mid-plane (the corners of the L x d rectangle the grain shows in
    the x-z plane) and, for end = 4, one against each plate (the side's line of contact with a
    plate, at both ends). Across the layer a turned grain spans d. Its inertia tensor is the same
    cylinder's with the axis along x; it too turns about y only (on its angular momentum in the box
    frame): the sphere model is not round about its axis, and a roll would move
    the rims out of the mid-plane (with x alone locked, rolls of up to 35 degrees were seen in the
    test pile, through the yaw the plates allow); the plates leave a turned grain a yaw of a few
    degrees only. Number fractions: (1 - turned_fraction) of each class upright, turned_fraction turned.
    """
    gr = scene.grains
    D, p = gr.diameter_m, gr.polydispersity
    L = gr.length_m if gr.length_m is not None else D
    turned = gr.turned_fraction
    end = scene.model.end_spheres or (CYLINDER_TURNED_END_SPHERES if turned > 0 else CYLINDER_END_SPHERES)
    n_sizes = CYLINDER_SIZES if p > 0 else 1
    classes = [(dc * (1 + p * (2 * k + 1 - n_sizes) / n_sizes), f / n_sizes)
               for dc, f in size_classes(gr) for k in range(n_sizes)]
    c_min = min(min(d for d, _ in classes), L)
    n_core = 1 if L <= 1.5 * c_min else 2 * math.ceil((L - c_min) / c_min) + 1
    sizes, lying = [], []
    for d, number_fraction in classes:
        c = min(d, L)
        core_y = [0.0] if n_core == 1 else [(j - (n_core - 1) / 2) * (L - c) / (n_core - 1) for j in range(n_core)]
        core_y.sort(key=abs)  # the central sphere first
        r = min(d, L) / 4
        arm = d / 2 - r
        mass = gr.density_kg_m3 * math.pi * d**2 / 4 * L
        i_axis = mass * d**2 / 8
        i_cross = mass * (3 * d**2 / 4 + L**2) / 12
        base = {"diameter_m": d, "mass_kg": mass, "core_radius_m": c / 2, "rim_radius_m": r}
        spheres = [(0.0, y, 0.0, c / 2) for y in core_y]
        for side, offset in ((1, 0.0), (-1, 0.5)):
            for j in range(end):
                a = 2 * math.pi * (j + offset) / end
                spheres.append((arm * math.cos(a), side * (L / 2 - r), arm * math.sin(a), r))
        spheres = _zeros_cleaned(spheres, d)
        sizes.append({**base, "inertia": (i_cross, 0.0, 0.0, i_axis, 0.0, i_cross), "spheres": spheres,
                      "number_fraction": number_fraction * (1 - turned), "turned": False})
        if turned > 0:
            spheres = [(x, 0.0, 0.0, c / 2) for x in core_y]
            for side in (1, -1):
                for j in range(end):
                    a = 2 * math.pi * j / end
                    spheres.append((side * (L / 2 - r), arm * math.sin(a), arm * math.cos(a), r))
            spheres = _zeros_cleaned(spheres, d)
            lying.append({**base, "inertia": (i_axis, 0.0, 0.0, i_cross, 0.0, i_cross), "spheres": spheres,
                          "number_fraction": number_fraction * turned, "turned": True})
    return {"sizes": sizes, "turned": lying, "n_core": n_core, "end_spheres": end, "spheres": n_core + 2 * end,
            "length_m": L}


def _zeros_cleaned(spheres, scale_m: float) -> list[tuple[float, ...]]:
    """Sphere coordinates with the rounding noise of cos(pi/2) and the like (1e-19 m) set to 0."""
    return [tuple(0.0 if abs(v) < 1e-12 * scale_m else v for v in s) for s in spheres]


def size_classes(grains) -> list[tuple[float, float]]:
    """(diameter_m, number fraction) of each size: one, or the large and the small of a mixture."""
    if grains.small_fraction == 0:
        return [(grains.diameter_m, 1.0)]
    return [(grains.diameter_m, 1 - grains.small_fraction),
            (grains.diameter_m * grains.small_diameter_ratio, grains.small_fraction)]


def mean_disk_area(grains) -> float:
    """Mean grain cross-section (m^2), each size uniform in d (1 +/- polydispersity)."""
    p = grains.polydispersity
    return sum(f * math.pi / 4 * d**2 * (1 + p**2 / 3) for d, f in size_classes(grains))


def derive(scene) -> Derived:
    g, gr, mat, b, num = scene.geometry, scene.grains, scene.material, scene.bulldozer, scene.numerics
    D = gr.diameter_m
    d_min, d_max = min(d for d, _ in size_classes(gr)) * (1 - gr.polydispersity), D * (1 + gr.polydispersity)
    L = gr.length_m if gr.length_m is not None else D
    mass = gr.density_kg_m3 * math.pi * D**2 / 4 * L
    # a sphere of diameter d with the mass of a d x L cylinder has density rho * 3 L / (2 d)
    sphere_rho = gr.density_kg_m3 * 1.5 * L / D
    rho_small = gr.density_kg_m3 * 1.5 * L / d_min
    E = mat.youngs_modulus_pa if mat.youngs_modulus_pa is not None else overlap_budget_modulus(scene)
    G = E / (2 * (1 + mat.poisson_ratio))
    t_r = rayleigh_time(d_min / 2, rho_small, G, mat.poisson_ratio)

    samples_half = scene.output.force_samples_per_cycle // 2
    dt_max = num.timestep_s if num.timestep_s is not None else num.rayleigh_fraction * t_r
    half = b.period_s / 2
    # dt divides the half period exactly, so the stroboscopic frames fall on the extremes
    n_half = math.ceil(half / dt_max / samples_half) * samples_half
    dt = half / n_half
    settle_steps = math.ceil(num.settle_s / dt)

    s = d_max * LATTICE_SLACK
    surface_wall, t, sloped = initial_surface(g)
    top_surface = initial_depth(g)
    fill_h = FILL_FACTOR * top_surface + 2 * s
    nx = int((g.length_m - s) // s)
    mean_area = mean_disk_area(gr)
    nz = int(fill_h // s)
    if gr.small_fraction > 0:  # as many more sites as keep the grains' total area that of one size D
        nz = math.ceil(nz * math.pi / 4 * D**2 * (1 + gr.polydispersity**2 / 3) / mean_area)
    fill = gr.fill or ("random" if scene.model.kind == "cylinders" else "lattice")
    fill_count = nx * nz
    if fill == "random" and scene.model.kind != "cylinders":
        fill_top = d_max / 2 + fill_count * mean_area / (RANDOM_FILL_FRACTION * (g.length_m - d_max))
    else:
        fill_top = nz * s
    if g.rough_floor:
        fill_top += D  # the fill starts on top of the fixed floor row
    small_count = round(gr.small_fraction * fill_count)
    turned_count = round(gr.turned_fraction * fill_count)
    n_est = int(RANDOM_AREA_FRACTION * initial_area(g) / mean_area)

    if scene.model.kind == "plates":
        plate_y = scene.model.plate_gap * max(d_max, L if gr.length_m is not None else d_max) / 2
        box_y = (-plate_y - d_max, plate_y + d_max)
    elif scene.model.kind == "cylinders":
        plate_y = scene.model.plate_gap * L / 2  # the gap fits the length, the same for every grain
        box_y = (-plate_y - d_max, plate_y + d_max)
    else:
        plate_y = None
        box_y = (-d_max, d_max)
    top = max(2 * top_surface + 0.6 * g.length_m + b.amplitude_m, fill_top) + 4 * d_max
    box_x = (-2 * d_max, g.length_m + d_max)
    box_z = (-d_max, top)

    lid = scene.lid
    if lid is not None:
        ls = D / 2
        x_a = math.ceil((b.amplitude_m + 1.5 * d_max) / ls) * ls
        x_b = math.floor((g.length_m - d_max) / ls) * ls
        z_l = math.ceil((g.height_m + 1.5 * d_max) / ls) * ls
        n_lid = int(round((x_b - x_a) / ls)) + 1
        lid_rho = lid.mass_kg / (n_lid * math.pi / 6 * D**3)
        lid_fields = (ls, (x_a, x_b), z_l, n_lid, lid_rho)
    else:
        lid_fields = (None, None, None, None, None)

    seed_base = 10007 + 1000 * scene.model.seed
    s1 = next_prime(seed_base)
    s2 = next_prime(s1 + 1)
    cycle_steps = 2 * b.cycles * n_half
    if g.rough_floor:
        # from under the wall at rest to the far wall, at most D apart: no smooth strip is left
        # where a grain could sit (in front of the wall, one pinched between the wall's foot and the
        # first fixed grain jams the push); the wall's mesh and rough face start above the row
        first, last = -D / 2, g.length_m - D / 2
        n_floor = math.ceil((last - first) / D) + 1
        floor_x = (first, last)
        wall_bottom = ROUGH_MESH_GAP * D
    else:
        n_floor, floor_x, wall_bottom = 0, None, 0.0
    face = face_layout(D, d_min, wall_bottom, n_floor, floor_x, top - d_max) if b.rough_face else None
    if scene.model.kind == "cylinders":
        spheres = cylinder_layout(scene)["spheres"]
        # inserted up to the top of the box: the time to fall from there, then a little more
        fall_s = math.sqrt(2 * (top - 2 * d_max) / GRAVITY_M_S2)
        fill_steps = math.ceil((fall_s + CYLINDER_SETTLE_EXTRA_S) / dt)
    else:
        spheres, fill_steps = 1, 0
    return Derived(
        diameter_min_m=d_min, diameter_max_m=d_max, thickness_m=L, grain_mass_kg=mass,
        sphere_density_kg_m3=sphere_rho, shear_modulus_pa=G, rayleigh_time_s=t_r,
        timestep_s=dt, rayleigh_fraction=dt / t_r, steps_per_half_cycle=n_half,
        steps_per_force_sample=n_half // samples_half, cycle_steps=cycle_steps,
        settle_steps=settle_steps, frames_per_cycle=2, n_frames=2 * b.cycles + 1,
        n_grains_estimate=n_est, lattice_spacing_m=s, lattice_nx=nx, lattice_nz=nz,
        fill_height_m=fill_h, box_x_m=box_x, box_y_m=box_y, box_z_m=box_z, plate_y_m=plate_y,
        wall_height_m=top - d_max, skin_m=num.skin_diameters * D,
        lid_spacing_m=lid_fields[0], lid_x_m=lid_fields[1], lid_z_m=lid_fields[2],
        lid_count=lid_fields[3], lid_sphere_density_kg_m3=lid_fields[4],
        seeds=(s1, s2),
        particle_steps_estimate=float(n_est) * spheres * (cycle_steps + 2 * settle_steps + fill_steps),
        inertial_number=inertial_number(scene), spheres_per_grain=spheres, fill_steps=fill_steps,
        fill=fill, fill_count=fill_count, fill_top_m=fill_top, small_count=small_count,
        turned_count=turned_count,
        rough_floor_x_m=floor_x, rough_floor_count=n_floor,
        rough_face_count=face["count"] if face else 0,
        face_bottom_diameter_m=face["bottom_diameter_m"] if face else None,
        face_bottom_z_m=face["bottom_z_m"] if face else None,
        face_column_z_m=face["column_z_m"] if face else None,
        initial_surface_wall_m=surface_wall,
        initial_surface_top_m=surface_wall + sloped * t if sloped < g.length_m else None,
        wall_mesh_x_m=-ROUGH_MESH_GAP * D if b.rough_face else 0.0, wall_bottom_m=wall_bottom,
        youngs_modulus_pa=E, youngs_modulus_source="scene" if mat.youngs_modulus_pa is not None else "overlap budget",
        predicted_max_overlap_m=predicted_overlap(scene, E), predicted_max_overlap_rel=predicted_overlap(scene, E) / D,
    )


def initial_surface(geometry) -> tuple[float, float, float]:
    """The initial free surface z = h_wall + min(x, l) tan(beta), sloped over the stretch l from
    the wall (`initial_slope_length_m`, default the whole pile) and flat beyond: (h_wall in m,
    tan beta, l in m). It passes through height_m at the wall, or with `initial_slope_pivot =
    "middle"` holds the grains of the flat pile of height_m over the length L, which puts it at
    h_wall = h0 - tan(beta) l (L - l / 2) / L (a plane, l = L, through h0 at x = L / 2)."""
    t = math.tan(math.radians(geometry.initial_slope_deg))
    length = geometry.length_m
    sloped = min(geometry.initial_slope_length_m or length, length)
    drop = t * sloped * (length - sloped / 2) / length if geometry.initial_slope_pivot == "middle" else 0.0
    return geometry.height_m - drop, t, sloped


def initial_depth(geometry) -> float:
    """The initial surface's greatest height (m): at the wall, or where its rise ends."""
    h_wall, t, sloped = initial_surface(geometry)
    return h_wall + max(0.0, sloped * t)


def initial_area(geometry) -> float:
    """Area (m^2) under the initial surface of `initial_surface`, cut at the floor."""
    h_wall, t, sloped = initial_surface(geometry)
    if t < 0 and h_wall < -t * sloped:  # it reaches the floor within the sloped stretch
        x_end = h_wall / -t
        return h_wall * x_end + 0.5 * t * x_end**2
    return h_wall * sloped + 0.5 * t * sloped**2 + (h_wall + t * sloped) * (geometry.length_m - sloped)


def face_layout(D: float, d_min: float, wall_bottom: float, n_floor: int, floor_x, top: float) -> dict:
    """The grains of a rough bulldozer face, their fronts at the wall's face (x = 0 at rest).

    The wall moves only along x, so a loose grain that touches a face grain below that grain's
    centre is pressed down against the floor while the face advances: caught under a grain of
    diameter D, a small grain is pinched (overlaps of ~30% of D, the push jammed). The lowest face
    grain therefore has the smallest loose grains' diameter d_min and its centre as low as a loose
    grain's centre can be: d_min / 2 on the flat floor; in a dip between two fixed grains of a rough
    floor (spacing s), D/2 + sqrt(((D + d_min)/2)^2 - (s/2)^2), where it passes through the fixed
    row (the deck excludes face-floor pairs). Every loose grain it meets is then pushed level or
    upward. (Over a rough floor a grain pushed out of a dip can still lock against the next fixed
    grain when the face's friction holds it from climbing: seen at 42 deg.) Above it stands a column of touching grains of diameter D, the first one touching it
    (and clear of a rough floor's row).
    """
    if n_floor:
        spacing = (floor_x[1] - floor_x[0]) / (n_floor - 1)
        z_bottom = D / 2 + math.sqrt(((D + d_min) / 2) ** 2 - (spacing / 2) ** 2)
    else:
        z_bottom = d_min / 2
    # fronts both at x = 0: centres (D - d_min)/2 apart in x, touching
    z_column = max(z_bottom + math.sqrt(D * d_min), wall_bottom + D / 2)
    return {"count": 1 + int((top - z_column + D / 2) // D), "bottom_diameter_m": d_min,
            "bottom_z_m": z_bottom, "column_z_m": z_column}


def inertial_number(scene) -> float:
    """I = gamma_dot D / sqrt(p / rho): quasi-static below about 1e-3, dynamic above about 1e-2."""
    b, g, gr = scene.bulldozer, scene.geometry, scene.grains
    top_speed = math.pi * b.amplitude_m / b.period_s
    rho_bulk = RANDOM_AREA_FRACTION * gr.density_kg_m3
    pressure = rho_bulk * GRAVITY_M_S2 * g.height_m / 2
    if scene.lid is not None:
        pressure += scene.lid.mass_kg * GRAVITY_M_S2 / (g.length_m * (gr.length_m or gr.diameter_m))
    return top_speed / g.height_m * gr.diameter_m / math.sqrt(pressure / gr.density_kg_m3)


def hertz_overlap(force_n: float, radius_m: float, youngs_modulus_pa: float, poisson: float) -> float:
    """Overlap (m) of two equal spheres of radius `radius_m` pressed by `force_n` (Hertz):
    F = 4/3 E* sqrt(R*) delta^(3/2), with R* = R / 2 and E* = E / (2 (1 - nu^2))."""
    e_eff = youngs_modulus_pa / (2 * (1 - poisson**2))
    return (3 * force_n / (4 * e_eff * math.sqrt(radius_m / 2))) ** (2 / 3)


def largest_contact_force(scene) -> float:
    """A closed-form estimate (N) of the largest grain-grain contact force while the wall pushes.

    At the deepest point of the pile, H = h0 (+ the rise of a sloped surface), the vertical
    stress is rho_bulk g H (plus a lid's weight over the pile); the pushing wall raises the
    horizontal one to the passive value K_p rho_bulk g H, with Rankine's K_p = (1 + sin phi) /
    (1 - sin phi) for phi = bulk_friction_deg (30 degrees when it is not given: contact friction
    0.5 behaves like some 24). A grain of the largest diameter carries that stress over its
    section D_max L, and force chains concentrate it: the largest contact force is
    FORCE_CHAIN_FACTOR times that mean. The factor is calibrated on measured runs (the largest
    grain-grain overlap of the cyclic stage of piles 0.04-0.1 m deep: tests/test_longruns.py);
    it is not a strict bound, and the run records the measured overlap next to the prediction.
    """
    g, gr, mat = scene.geometry, scene.grains, scene.material
    L = gr.length_m if gr.length_m is not None else gr.diameter_m
    depth = initial_depth(g)
    sigma_v = RANDOM_AREA_FRACTION * gr.density_kg_m3 * GRAVITY_M_S2 * depth
    if scene.lid is not None:
        sigma_v += scene.lid.mass_kg * GRAVITY_M_S2 / (g.length_m * L)
    s = math.sin(math.radians(mat.bulk_friction_deg or PASSIVE_PHI_DEG))
    k_passive = (1 + s) / (1 - s)
    d_max = gr.diameter_m * (1 + gr.polydispersity)
    return FORCE_CHAIN_FACTOR * k_passive * sigma_v * d_max * L


def predicted_overlap(scene, youngs_modulus_pa: float) -> float:
    """The largest grain-grain overlap (m) predicted for this Young's modulus (Hertz between two
    of the smallest grains at `largest_contact_force`)."""
    d_min = scene.grains.diameter_m * (1 - scene.grains.polydispersity)
    return hertz_overlap(largest_contact_force(scene), d_min / 2, youngs_modulus_pa, scene.material.poisson_ratio)


def overlap_budget_modulus(scene) -> float:
    """The softest Young's modulus (Pa, rounded up to two significant digits) whose predicted
    largest overlap stays within numerics.max_overlap mean diameters."""
    budget = (scene.numerics.max_overlap or MAX_OVERLAP) * scene.grains.diameter_m
    d_min = scene.grains.diameter_m * (1 - scene.grains.polydispersity)
    nu = scene.material.poisson_ratio
    e_eff = 3 * largest_contact_force(scene) / (4 * math.sqrt(d_min / 4) * budget**1.5)
    e = 2 * (1 - nu**2) * e_eff
    digits = 10 ** (math.floor(math.log10(e)) - 1)
    return min(max(math.ceil(e / digits) * digits, 1e4), 1e12)
