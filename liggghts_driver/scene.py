"""The scene: a validated, typed description of one cyclic-bulldozing simulation, loaded from TOML.

Units are SI, angles in degrees (conventions: x from the wall's rest position into the pile, z up,
y the thin direction). Every check happens here, before anything is rendered or run; the
quantities derived from a scene (grain mass, timestep, steps per half cycle, box) are computed in
`derived.py`, in one place.
"""
from __future__ import annotations

import dataclasses
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import SceneError

MODEL_KINDS = ("inplane", "plates", "cylinders")
WAVEFORMS = ("cosine", "triangle")
DRIVES = ("wall", "box")
DUMP_FORMATS = ("text", "binary")
FILLS = ("lattice", "random")
SLOPE_PIVOTS = ("wall", "middle")
DUMP_COLUMNS = ("id", "type", "x", "y", "z", "vx", "vy", "vz", "fx", "fy", "fz",
                "omegax", "omegay", "omegaz", "radius", "mass")
REQUIRED_COLUMNS = ("id", "type", "x", "y", "z", "radius")


def _rule(check, text: str, **extra):
    return {"check": check, "rule": text, **extra}


non_negative = _rule(lambda v: v >= 0, "must be >= 0")
angle = _rule(lambda v: 0 <= v < 89, "must be an angle in degrees within [0, 89)")
fraction = _rule(lambda v: 0 <= v <= 1, "must lie within [0, 1]")
# Physical ranges wide enough for any lab or field pile, narrow enough that nothing derived
# from them overflows (1e300 m, 1e-300 m and the like are refused here, naming the key).
length = _rule(lambda v: 0 < v <= 1e3, "must lie within (0, 1e3] m")
grain_size = _rule(lambda v: 1e-6 <= v <= 1.0, "must lie within [1e-6, 1] m")
density = _rule(lambda v: 1.0 <= v <= 1e5, "must lie within [1, 1e5] kg/m^3")
duration = _rule(lambda v: 1e-6 <= v <= 1e6, "must lie within [1e-6, 1e6] s")
# LIGGGHTS 3.8 reads `run N` and every output interval (thermo, dump, fix print every N) as a
# 32-bit int: `run 2147483648` stops with "Invalid run command N value", `thermo 2147483648`
# with "Illegal thermo command" (checked with /usr/bin/liggghts)
INT32_MAX = 2**31 - 1


def spec(rule=None, default=dataclasses.MISSING, doc: str = ""):
    meta = {"doc": doc}
    if rule:
        meta.update(rule)
    if isinstance(default, list):
        return field(default_factory=lambda d=default: list(d), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class Geometry:
    length_m: float = spec(length, doc="length of the pile from the wall's rest position to the far wall")
    height_m: float = spec(length, doc="pile height at the wall, h0")
    initial_slope_deg: float = spec(_rule(lambda v: -30 <= v <= 45, "must lie within [-30, 45] degrees"), 0.0,
                                    doc="slope beta of the initial free surface, rising away from the wall "
                                        "(e.g. the theory's beta_cyclic, to skip transient cycles)")
    initial_slope_pivot: str = spec(_rule(lambda v: v in SLOPE_PIVOTS, f"must be one of {', '.join(SLOPE_PIVOTS)}"),
                                    "wall", doc="where the sloped initial surface passes through height_m: at the "
                                                "wall, or so that it holds the grains of the flat pile of that height "
                                                "(middle: for starts compared at equal mass; a plane over the whole "
                                                "pile then passes through height_m at x = length_m / 2)")
    initial_slope_length_m: float | None = spec(length, None,
                                                doc="the stretch from the wall over which the initial surface is "
                                                    "sloped, flat beyond it (default: the whole pile, a plane); with "
                                                    "the middle pivot it still holds the flat pile's grains, so that a "
                                                    "start steeper than a plane allows (its surface would reach the "
                                                    "floor at the wall) fits the box")
    rough_floor: bool = spec(None, False,
                             doc="a row of grains of diameter D fixed on the floor (not integrated), at most D apart, from "
                                 "under the wall at rest to the far wall; the wall passes over it; inplane and plates only")


@dataclass(frozen=True)
class Grains:
    diameter_m: float = spec(grain_size, doc="grain diameter D (of the large grains in a mixture)")
    density_kg_m3: float = spec(density, doc="density of the grain material")
    polydispersity: float = spec(_rule(lambda v: 0 <= v < 0.5, "must lie within [0, 0.5)"), 0.1,
                                 doc="half-width of the uniform diameter distribution, relative to D")
    length_m: float | None = spec(grain_size, None,
                                  doc="cylinder length L (the layer thickness); default D")
    small_fraction: float = spec(_rule(lambda v: 0 <= v < 1, "must lie within [0, 1)"), 0.0,
                                 doc="number fraction of small grains in a bidisperse mixture (0: one size)")
    small_diameter_ratio: float = spec(_rule(lambda v: 0.3 <= v <= 1, "must lie within [0.3, 1]"), 1.0,
                                       doc="diameter of the small grains over D (the paper's 3 and 5 mm cylinders: 0.6); "
                                           "each size keeps the polydispersity")
    fill: str | None = spec(_rule(lambda v: v in FILLS, f"must be one of {', '.join(FILLS)}"), None,
                            doc="initial placement before settling: lattice (a square lattice) or random (random "
                                "sequential placement of the same grains in a taller region, from the seed); default "
                                "lattice; cylinders are always inserted at random")
    turned_fraction: float = spec(_rule(lambda v: 0 <= v <= 0.5, "must lie within [0, 0.5]"), 0.0,
                                  doc="cylinders: number fraction of grains turned to lie with their axis along x, "
                                      "parallel to the plates (an L x d rectangle in the x-z plane, spanning d across "
                                      "the gap), to break the hexagonal order of equal grains; the dump's type column "
                                      "marks them (type 6)")


@dataclass(frozen=True)
class Material:
    poisson_ratio: float = spec(_rule(lambda v: 0 <= v < 0.5, "must lie within [0, 0.5)"))
    restitution: float = spec(_rule(lambda v: 0 < v <= 1, "must lie within (0, 1]"))
    friction_deg: float = spec(angle, doc="grain-grain contact friction angle (atan of the coefficient); not the macroscopic phi")
    wall_friction_deg: float = spec(angle, doc="grain-bulldozer contact friction angle")
    youngs_modulus_pa: float | None = spec(_rule(lambda v: 1e4 <= v <= 1e12, "must lie within [1e4, 1e12] Pa"), None,
                                           doc="Young's modulus of the grains; default: the softest within the overlap "
                                               "budget [numerics] max_overlap")
    plate_friction_deg: float | None = spec(angle, None, doc="grain-plate contact friction angle; default wall_friction_deg")
    floor_friction_deg: float | None = spec(angle, None, doc="grain-floor contact friction angle; default friction_deg")
    rolling_friction: float = spec(_rule(lambda v: 0 <= v < 1, "must lie within [0, 1)"), 0.0,
                                   doc="rolling friction coefficient (epsd2 model) between grains; 0 switches it off")
    bulk_friction_deg: float | None = spec(_rule(lambda v: 0 < v < 89, "must be an angle in degrees within (0, 89)"), None,
                                           doc="macroscopic friction angle phi of the packing (measured by calibration); "
                                               "only for the Coulomb prediction next to the run")
    bulk_wall_friction_deg: float | None = spec(angle, None,
                                                doc="macroscopic wall friction angle phi_w for the prediction; default wall_friction_deg")


@dataclass(frozen=True)
class Bulldozer:
    amplitude_m: float = spec(_rule(lambda v: 1e-9 <= v <= 1e3, "must lie within [1e-9, 1e3] m"),
                              doc="peak-to-peak stroke x0")
    period_s: float = spec(duration, doc="cycle period T")
    cycles: int = spec(_rule(lambda v: 1 <= v <= 100000, "must be an integer within [1, 100000]"))
    waveform: str = spec(_rule(lambda v: v in WAVEFORMS, f"must be one of {', '.join(WAVEFORMS)}"),
                         "cosine", doc="wall motion x(t): cosine = x0 (1 - cos wt)/2; triangle = constant speed")
    rough_face: bool = spec(None, False,
                            doc="a column of touching grains of diameter D carried by the wall, their front at its "
                                "face (the mesh moves behind them), on a lowest grain of the smallest grains' diameter "
                                "as low as they sit, so none is pinched under the face; their friction with the pile is wall_friction_deg, "
                                "their roughness adds to it (phi_w ~ phi); inplane and plates only")
    drive: str = spec(_rule(lambda v: v in DRIVES, f"must be one of {', '.join(DRIVES)}"), "wall",
                      doc="what x(t) moves: wall = the bulldozer, in a box at rest; box = the whole box (floor, "
                          "walls, plates and the bulldozer at rest in it), a horizontally shaken box, simulated in "
                          "its own frame by the inertial acceleration -x''(t) on every grain: the angle of repose "
                          "under the same shaking as the wall's; cosine waveform, inplane and plates only")
    until_steady: bool | None = spec(None, None,
                                     doc="stop before `cycles` (then an upper bound) once the free-surface slope and "
                                         "the peak push force are both steady over the last `steady_window_cycles` "
                                         "(checked every `steady_check_cycles`); default false")
    steady_window_cycles: int | None = spec(_rule(lambda v: 3 <= v <= 10000, "must be an integer within [3, 10000]"),
                                            None, doc="until_steady: the cycles over which both series must be steady; "
                                                      "default 6")
    steady_check_cycles: int | None = spec(_rule(lambda v: 1 <= v <= 10000, "must be an integer within [1, 10000]"),
                                           None, doc="until_steady: cycles between two checks; default "
                                                     "[numerics] checkpoint_every_cycles")
    min_cycles: int | None = spec(_rule(lambda v: 1 <= v <= 100000, "must be an integer within [1, 100000]"),
                                  None, doc="until_steady: no check before this many cycles, so that a steady window "
                                            "can be asked to lie beyond a slow transient (a finished run of the scene "
                                            "without it is extended); default none")

    @property
    def window_cycles(self) -> int:
        """until_steady: the cycles of the steady window, `steady_window_cycles` or its default."""
        return self.steady_window_cycles or STEADY_WINDOW_CYCLES


@dataclass(frozen=True)
class Lid:
    mass_kg: float = spec(_rule(lambda v: 0 < v <= 1e6, "must lie within (0, 1e6] kg"),
                          doc="mass of the free lid resting on the pile (per layer); at most "
                              "10 times the pile's")


@dataclass(frozen=True)
class Model:
    kind: str = spec(_rule(lambda v: v in MODEL_KINDS, f"must be one of {', '.join(MODEL_KINDS)}"), "inplane",
                     doc="inplane: spheres held in the x-z plane; plates: a monolayer of spheres between two glass plates; "
                         "cylinders: d x L cylinders (axis along y; some along x with grains.turned_fraction) made of overlapping "
                         "spheres, between the plates")
    seed: int = spec(_rule(lambda v: 0 <= v < 10**9, "must be an integer within [0, 1e9)"), 1)
    plate_gap: float = spec(_rule(lambda v: 1.0 < v <= 2.0, "must lie within (1, 2] (in largest grain diameters; in lengths L for cylinders)"),
                            1.05, doc="plate gap in units of the largest grain diameter (plates) or of the length L (cylinders)")
    end_spheres: int | None = spec(_rule(lambda v: 2 <= v <= 12, "must be an integer within [2, 12]"), None,
                                   doc="cylinders: spheres on the rim of each end face (they give the flat ends their "
                                       "friction on the plates); default 3, so 7 spheres per cylinder when L <= 1.5 d (4 and 9 "
                                       "with grains.turned_fraction > 0)")


@dataclass(frozen=True)
class Numerics:
    rayleigh_fraction: float = spec(_rule(lambda v: 0.01 <= v <= 0.3,
                                          "must lie within [0.01, 0.3]: above, contacts are unresolved; "
                                          "below, a contact takes thousands of steps for nothing"),
                                    0.15, doc="timestep as a fraction of the Rayleigh time of the smallest grain")
    timestep_s: float | None = spec(_rule(lambda v: 1e-12 <= v <= 1.0, "must lie within [1e-12, 1] s"), None,
                                    doc="explicit timestep; within [0.01, 0.3] of the Rayleigh time")
    settle_s: float = spec(duration, 0.4, doc="time to settle the filled pile under gravity (twice: before and after trimming)")
    skin_diameters: float = spec(_rule(lambda v: 0.05 <= v <= 2, "must lie within [0.05, 2]"), 0.3,
                                 doc="neighbour skin in grain diameters")
    np: int = spec(_rule(lambda v: 1 <= v <= 1024, "must be an integer within [1, 1024]"), 1,
                   doc="MPI processes (mpirun -np)")
    thermo_every: int | None = spec(_rule(lambda v: 1 <= v <= INT32_MAX,
                                          f"must be an integer within [1, {INT32_MAX}] (LIGGGHTS' int)"), None,
                                    doc="thermo output interval in steps; default about 1% of a stage")
    checkpoint_every_cycles: int | None = spec(_rule(lambda v: 1 <= v <= 100000, "must be an integer within [1, 100000]"),
                                               None, doc="cycles between LIGGGHTS restarts (written at the pulled-back "
                                                         "extreme, the last two kept, and at the end of the run), default 5: "
                                                         "a run that stops resumes from the last one, a finished run is "
                                                         "extended from its end")
    max_overlap: float | None = spec(_rule(lambda v: 1e-4 <= v <= 0.1, "must lie within [1e-4, 0.1] (of D)"), None,
                                     doc="largest grain overlap allowed, in mean diameters, default 0.01: without "
                                         "[material] youngs_modulus_pa, the softest Young's modulus whose predicted "
                                         "largest overlap stays within it is used (derived.py says how it is predicted); "
                                         "0.02 stays within 1 run-to-run SD of 0.005 at 0.6 of the default's cost "
                                         "(docs/speed-vs-error.md)")


@dataclass(frozen=True)
class Output:
    dump_format: str = spec(_rule(lambda v: v in DUMP_FORMATS, f"must be one of {', '.join(DUMP_FORMATS)}"), "text")
    dump_columns: list = spec(_rule(lambda v: all(c in DUMP_COLUMNS for c in v) and all(c in v for c in REQUIRED_COLUMNS),
                                    f"must list columns among {', '.join(DUMP_COLUMNS)}, including {', '.join(REQUIRED_COLUMNS)}"),
                              ["id", "type", "x", "y", "z", "vx", "vy", "vz", "radius"])
    force_samples_per_cycle: int = spec(_rule(lambda v: 2 <= v <= 10000 and v % 2 == 0, "must be an even integer within [2, 10000]"), 100)
    contacts: bool = spec(None, False,
                          doc="also dump the grain-grain and bulldozer-grain contacts (ids, positions, forces, contact "
                              "point) at the strobe steps, to contacts.dump and wall_contacts.dump (not with cylinders)")


@dataclass(frozen=True)
class Scene:
    name: str
    geometry: Geometry
    grains: Grains
    material: Material
    bulldozer: Bulldozer
    model: Model = field(default_factory=Model)
    numerics: Numerics = field(default_factory=Numerics)
    output: Output = field(default_factory=Output)
    lid: Lid | None = None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        if d["lid"] is None:
            del d["lid"]
        return _drop_none(d)

    def stated(self) -> dict[str, Any]:
        """The scene as its file needs to state it: every field that differs from its default
        (the tables the file must have are kept even when empty). A new option with a default
        leaves this, and the run ids hashed from it, unchanged."""
        out: dict[str, Any] = {"name": self.name}
        for name in TABLES:
            table = getattr(self, name)
            if table is None:
                continue
            kept = {f.name: getattr(table, f.name) for f in dataclasses.fields(table)
                    if not _is_default(f, getattr(table, f.name))}
            if kept or name in REQUIRED_TABLES:
                out[name] = kept
        return out

    def replace(self, **changes) -> "Scene":
        return dataclasses.replace(self, **changes)


TABLES = {"geometry": Geometry, "grains": Grains, "material": Material, "bulldozer": Bulldozer,
          "lid": Lid, "model": Model, "numerics": Numerics, "output": Output}
REQUIRED_TABLES = ("geometry", "grains", "material", "bulldozer")
NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$")


def _is_default(f: dataclasses.Field, value) -> bool:
    if f.default is not dataclasses.MISSING:
        return value == f.default
    if f.default_factory is not dataclasses.MISSING:
        return value == f.default_factory()
    return False


def _drop_none(d):
    if isinstance(d, dict):
        return {k: _drop_none(v) for k, v in d.items() if v is not None}
    return d


def _coerce(key: str, value, annotation: str, problems) -> Any:
    """Check the TOML value's type against the field's annotation (given as a string)."""
    base = annotation.replace(" | None", "")
    if base == "bool":
        if not isinstance(value, bool):
            problems.append((key, value, "must be true or false"))
            return None
        return value
    if base == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            problems.append((key, value, "must be a number"))
            return None
        if not math.isfinite(value):
            problems.append((key, value, "must be a finite number"))
            return None
        return float(value)
    if base == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            problems.append((key, value, "must be an integer"))
            return None
        return value
    if base == "bool":
        if not isinstance(value, bool):
            problems.append((key, value, "must be true or false"))
            return None
        return value
    if base == "str":
        if not isinstance(value, str):
            problems.append((key, value, "must be a string"))
            return None
        return value
    if base == "list":
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            problems.append((key, value, "must be a list of strings"))
            return None
        return value
    raise TypeError(annotation)


def _build_table(table: str, cls, raw: dict, problems) -> Any:
    known = {f.name: f for f in dataclasses.fields(cls)}
    for key in raw:
        if key not in known:
            problems.append((f"[{table}] {key}", raw[key],
                             f"unknown key; known keys: {', '.join(known)}"))
    values = {}
    for name, f in known.items():
        key = f"[{table}] {name}"
        if name not in raw:
            if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
                problems.append((key, None, "is required"))
            continue
        value = _coerce(key, raw[name], f.type, problems)
        if value is None:
            continue
        check = f.metadata.get("check")
        if check and not check(value):
            problems.append((key, raw[name], f.metadata["rule"]))
            continue
        values[name] = value
    try:
        return cls(**values)
    except TypeError:
        return None  # a required key is missing: already reported


def stated_of(recorded) -> dict | None:
    """What a recorded scene (a manifest's `scene`, perhaps written by an earlier version, before
    options that default) states (`Scene.stated`); None if this version no longer reads it."""
    try:
        return scene_from_dict(recorded).stated()
    except (TypeError, ValueError, AttributeError):
        return None


def scene_from_dict(data: dict, source: str | None = None) -> Scene:
    """Build and validate a scene from a dict of TOML tables; raise SceneError listing every problem."""
    problems: list[tuple[str, object, str]] = []
    if not isinstance(data, dict):
        raise SceneError([("scene", data, "must be a table")], source)
    for key in data:
        if key != "name" and key not in TABLES:
            problems.append((key, data[key], f"unknown key or table; known: name, {', '.join(TABLES)}"))
    name = data.get("name")
    if name is None:
        problems.append(("name", None, "is required"))
    elif not isinstance(name, str) or not NAME_RE.match(name):
        problems.append(("name", name, "must be 1-100 characters of letters, digits, '_', '-', '.', starting with a letter or digit"))
    parts = {}
    for table, cls in TABLES.items():
        raw = data.get(table)
        if raw is None:
            if table in REQUIRED_TABLES:
                problems.append((f"[{table}]", None, "table is required"))
            continue
        if not isinstance(raw, dict):
            problems.append((f"[{table}]", raw, "must be a table"))
            continue
        parts[table] = _build_table(table, cls, raw, problems)
    if problems:
        raise SceneError(problems, source)
    scene = Scene(name=name, **parts)
    _check_consistency(scene, source)
    return scene


def _check_consistency(scene: Scene, source: str | None) -> None:
    """Rules that relate several keys; the derived quantities come from derived.py."""
    from .derived import GRAVITY_M_S2, derive

    g, gr, b, m = scene.geometry, scene.grains, scene.bulldozer, scene.model
    problems = []
    d_max = gr.diameter_m * (1 + gr.polydispersity)
    if b.amplitude_m > 0.5 * g.length_m:
        problems.append(("[bulldozer] amplitude_m", b.amplitude_m,
                         f"must be at most half the pile length ({0.5 * g.length_m:g} m)"))
    if b.amplitude_m > g.height_m:
        problems.append(("[bulldozer] amplitude_m", b.amplitude_m,
                         f"must be at most the pile height ({g.height_m:g} m)"))
    if g.height_m < 4 * d_max:
        problems.append(("[geometry] height_m", g.height_m, f"must hold at least 4 of the largest grains ({4 * d_max:g} m)"))
    if g.length_m < 8 * d_max:
        problems.append(("[geometry] length_m", g.length_m, f"must hold at least 8 of the largest grains ({8 * d_max:g} m)"))
    if m.kind == "plates" and gr.length_m is not None and gr.length_m > m.plate_gap * d_max:
        problems.append(("[grains] length_m", gr.length_m,
                         f"grains wider than the plate gap ({m.plate_gap * d_max:g} m) cannot fit between the plates"))
    if m.kind != "cylinders" and gr.turned_fraction > 0:
        problems.append(("[grains] turned_fraction", gr.turned_fraction, "applies to kind = cylinders only"))
    if m.kind != "cylinders" and m.end_spheres is not None:
        problems.append(("[model] end_spheres", m.end_spheres, "applies to kind = cylinders only"))
    if m.kind == "cylinders" and scene.output.contacts:
        problems.append(("[output] contacts", True, "is not available with cylinders: the contacts of a body's "
                         "spheres are not contacts between grains"))
    if m.kind == "cylinders":
        problems += _cylinder_problems(scene)
    problems += _mixture_problems(scene)
    problems += _steady_problems(b)
    if problems:
        raise SceneError(problems, source)
    try:
        d = derive(scene)
    except (OverflowError, ZeroDivisionError, ValueError) as exc:  # a combination of extremes
        raise SceneError([("scene", scene.name, f"its values overflow the derived quantities ({exc}): "
                           "bring the lengths, times and the timestep closer to a granular pile's")],
                         source) from None
    problems += _integer_problems(scene, d)
    if scene.numerics.timestep_s is not None and d.rayleigh_fraction < MIN_RAYLEIGH_FRACTION:
        problems.append(("[numerics] timestep_s", scene.numerics.timestep_s,
                         f"is {d.rayleigh_fraction:.3g} of the Rayleigh time ({d.rayleigh_time_s:.3g} s): "
                         f"must be at least {MIN_RAYLEIGH_FRACTION} of it (smaller steps resolve nothing "
                         "more and multiply the step counts)"))
    if scene.lid is not None:
        pile_kg = d.n_grains_estimate * d.grain_mass_kg
        if scene.lid.mass_kg > LID_MAX_PILE_MASSES * pile_kg:
            problems.append(("[lid] mass_kg", scene.lid.mass_kg,
                             f"must be at most {LID_MAX_PILE_MASSES:g} times the pile's mass (about "
                             f"{pile_kg:.3g} kg, so {LID_MAX_PILE_MASSES * pile_kg:.3g} kg): a heavier lid "
                             "sinks into the pile and LIGGGHTS loses atoms"))
    if d.n_grains_estimate < 50:
        problems.append(("[geometry]", f"{g.length_m} x {g.height_m} m",
                         f"holds about {d.n_grains_estimate} grains of {gr.diameter_m} m: at least 50 are needed"))
    if d.n_grains_estimate > 5_000_000:
        problems.append(("[geometry]", f"{g.length_m} x {g.height_m} m",
                         f"holds about {d.n_grains_estimate} grains: more than 5e6 is beyond this driver"))
    if scene.numerics.timestep_s is not None and d.rayleigh_fraction > 0.3:
        problems.append(("[numerics] timestep_s", scene.numerics.timestep_s,
                         f"is {d.rayleigh_fraction:.2f} of the Rayleigh time ({d.rayleigh_time_s:.3g} s): "
                         "must be at most 0.3 of it for stable contacts"))
    accel = 0.5 * b.amplitude_m * (2 * math.pi / b.period_s) ** 2
    if accel > GRAVITY_M_S2:
        problems.append(("[bulldozer] period_s", b.period_s,
                         f"gives a peak wall acceleration of {accel:.3g} m/s^2: it must stay below g "
                         "(beyond it the wall shakes the pile instead of bulldozing it)"))
    if scene.numerics.np > 1 and scene.numerics.np > d.n_grains_estimate // 50:
        problems.append(("[numerics] np", scene.numerics.np, "must leave at least 50 grains per process"))
    if g.initial_slope_length_m is not None:
        if g.initial_slope_length_m > g.length_m:
            problems.append(("[geometry] initial_slope_length_m", g.initial_slope_length_m,
                             f"must be at most length_m = {g.length_m:g} m (the stretch sloped from the wall)"))
        if g.initial_slope_deg == 0:
            problems.append(("[geometry] initial_slope_length_m", g.initial_slope_length_m,
                             "needs a sloped start: initial_slope_deg is 0"))
    if g.initial_slope_pivot == "middle" and d.initial_surface_wall_m < 4 * d_max:
        problems.append(("[geometry] initial_slope_pivot", g.initial_slope_pivot,
                         f"puts the initial surface at {d.initial_surface_wall_m:.3g} m at the wall with "
                         f"initial_slope_deg = {g.initial_slope_deg:g}: it must stay at least 4 grain diameters "
                         f"({4 * d_max:g} m) above the floor (a smaller slope, a shorter sloped stretch "
                         "initial_slope_length_m, or the pivot at the wall)"))
    if scene.lid is not None and g.initial_slope_deg != 0:
        problems.append(("[geometry] initial_slope_deg", g.initial_slope_deg,
                         "must be 0 with a lid: the lid is laid flat on the pile"))
    if scene.lid is not None:
        lid_x = g.length_m - b.amplitude_m - 2 * d_max
        if lid_x < 4 * d_max:
            problems.append(("[lid] mass_kg", scene.lid.mass_kg,
                             "the lid needs a pile longer than the stroke by at least 6 grain diameters"))
    if problems:
        raise SceneError(problems, source)


def _mixture_problems(scene: Scene) -> list[tuple[str, object, str]]:
    """A mixture needs both keys; plates must not let two small grains pass each other across the gap."""
    gr, m = scene.grains, scene.model
    problems = []
    if gr.small_fraction > 0 and gr.small_diameter_ratio == 1:
        problems.append(("[grains] small_diameter_ratio", gr.small_diameter_ratio,
                         "must be < 1 when small_fraction > 0 (the small grains need their own size)"))
    if gr.small_diameter_ratio < 1 and gr.small_fraction == 0:
        problems.append(("[grains] small_fraction", gr.small_fraction,
                         "must be > 0 when small_diameter_ratio < 1 (or leave the ratio at 1)"))
    if m.kind == "plates" and gr.small_fraction > 0:
        d_max = gr.diameter_m * (1 + gr.polydispersity)
        d_small = gr.diameter_m * gr.small_diameter_ratio * (1 - gr.polydispersity)
        gap = m.plate_gap * max(d_max, gr.length_m or d_max)
        if gap >= 2 * d_small:
            problems.append(("[grains] small_diameter_ratio", gr.small_diameter_ratio,
                             f"the plate gap ({gap:g} m) must be below twice the smallest grain ({2 * d_small:g} m), "
                             "or two small grains sit side by side across the layer (lower [model] plate_gap or "
                             "[grains] polydispersity, or raise small_diameter_ratio)"))
    if m.kind == "cylinders" and gr.fill == "lattice":
        problems.append(("[grains] fill", gr.fill, "cylinders are always inserted at random: use random or leave it out"))
    if m.kind == "cylinders" and scene.geometry.rough_floor:
        problems.append(("[geometry] rough_floor", True, "applies to kind = inplane or plates only"))
    if m.kind == "cylinders" and scene.bulldozer.rough_face:
        problems.append(("[bulldozer] rough_face", True, "applies to kind = inplane or plates only"))
    if scene.bulldozer.drive == "box":
        if m.kind == "cylinders":
            problems.append(("[bulldozer] drive", "box", "applies to kind = inplane or plates only"))
        if scene.bulldozer.waveform != "cosine":
            problems.append(("[bulldozer] drive", "box", f"needs waveform = cosine (the {scene.bulldozer.waveform}'s "
                             "acceleration is a train of kicks, not a force a shaken box can be given)"))
    return problems


STEADY_WINDOW_CYCLES = 6  # default bulldozer.steady_window_cycles


def _steady_problems(b: Bulldozer) -> list[tuple[str, object, str]]:
    problems = []
    if not b.until_steady:
        for key in ("steady_window_cycles", "steady_check_cycles", "min_cycles"):
            if getattr(b, key) is not None:
                problems.append((f"[bulldozer] {key}", getattr(b, key), "applies with until_steady = true only"))
        return problems
    window = b.window_cycles
    if b.cycles <= window:
        problems.append(("[bulldozer] cycles", b.cycles, f"must exceed steady_window_cycles ({window}) with "
                         "until_steady: the series must reach the window before it can be steady over it"))
    if b.min_cycles is not None and b.min_cycles > b.cycles:
        problems.append(("[bulldozer] min_cycles", b.min_cycles, f"must not exceed cycles ({b.cycles}), the upper bound"))
    return problems


CYLINDER_MAX_GAP = 1.2  # in lengths L: a wider gap lets the cylinders tilt out of the layer
MIN_RAYLEIGH_FRACTION = 0.01
# measured on the 154-grain test pile (E = 2e6 Pa, 0.018 kg): a lid of 11 pile masses ran with a
# 15% overlap, one of 22 lost atoms inside LIGGGHTS ("Lost atoms: original 185 current 185")
LID_MAX_PILE_MASSES = 10.0


def _integer_problems(scene: Scene, d) -> list[tuple[str, object, str]]:
    """Step counts and output intervals that LIGGGHTS reads as a 32-bit int, each named by the
    key that sets it."""
    b, num = scene.bulldozer, scene.numerics
    why = (f"LIGGGHTS takes at most {INT32_MAX} steps in one run: fewer cycles, a shorter period "
           "or a larger timestep")
    checks = [
        ("[bulldozer] period_s", b.period_s, 2 * b.cycles * d.steps_per_half_cycle,
         f"with {b.cycles} cycles and a timestep of {d.timestep_s:.3g} s gives "
         f"{2 * b.cycles * d.steps_per_half_cycle:.3g} steps in the cyclic stage; {why}"),
        ("[numerics] settle_s", num.settle_s, d.settle_steps,
         f"gives {d.settle_steps:.3g} steps per settling stage at a timestep of {d.timestep_s:.3g} s; {why}"),
        ("[numerics] timestep_s", num.timestep_s if num.timestep_s is not None else d.timestep_s,
         d.fill_steps, f"gives {d.fill_steps:.3g} steps for the fill stage; {why}"),
    ]
    return [(key, value, rule) for key, value, steps, rule in checks if steps > INT32_MAX]


def _cylinder_problems(scene: Scene) -> list[tuple[str, object, str]]:
    """Rules of the cylinders kind: a shape the sphere model can build, a gap that fits L, serial runs."""
    gr, m = scene.grains, scene.model
    problems = []
    L = gr.length_m if gr.length_m is not None else gr.diameter_m
    if not 0.5 * gr.diameter_m <= L <= 2 * gr.diameter_m:
        problems.append(("[grains] length_m", L, "must lie within [0.5, 2] grain diameters for cylinders"))
    elif L > 2 * gr.diameter_m * gr.small_diameter_ratio:
        problems.append(("[grains] length_m", L, "must be at most 2 diameters of the small cylinders "
                         f"({2 * gr.diameter_m * gr.small_diameter_ratio:g} m)"))
    if m.plate_gap > CYLINDER_MAX_GAP:
        problems.append(("[model] plate_gap", m.plate_gap,
                         f"must be at most {CYLINDER_MAX_GAP} lengths L for cylinders: a wider gap "
                         "lets them tilt out of the layer"))
    if scene.numerics.np != 1:
        problems.append(("[numerics] np", scene.numerics.np,
                         "must be 1 for cylinders: multisphere bodies run serially in LIGGGHTS-PUBLIC"))
    if scene.lid is not None:
        problems.append(("[lid] mass_kg", scene.lid.mass_kg, "a lid is not available with cylinders"))
    if gr.turned_fraction > 0:
        d_max = gr.diameter_m * (1 + gr.polydispersity)
        if d_max >= m.plate_gap * L:
            problems.append(("[grains] turned_fraction", gr.turned_fraction,
                             f"a turned cylinder spans its diameter across the layer: the largest diameter "
                             f"D (1 + polydispersity) = {d_max:g} m must be below the plate gap (plate_gap x L "
                             f"= {m.plate_gap * L:g} m); lower polydispersity or raise [model] plate_gap"))
        if m.end_spheres is not None and m.end_spheres % 2:
            problems.append(("[model] end_spheres", m.end_spheres,
                             "must be even with turned_fraction > 0: each rim of a turned cylinder needs a sphere "
                             "at the top and at the bottom of its side"))
    return problems


def load_scene(path: str | Path, overrides: dict[str, Any] | None = None) -> Scene:
    """Read and validate a TOML scene file, with optional dotted-key overrides ("numerics.np": 2)."""
    path = Path(path)
    try:
        data = read_toml(path)
    except TomlFileProblem as e:
        raise SceneError([("file", str(path), e.rule)], str(path)) from None
    return scene_from_dict(apply_overrides(data, overrides or {}), source=str(path))


class TomlFileProblem(ValueError):
    """A TOML file that cannot be read, is not UTF-8 text or not TOML; `rule` says which."""

    def __init__(self, rule: str):
        super().__init__(rule)
        self.rule = rule


_BOMS = ((b"\xef\xbb\xbf", "a UTF-8 byte-order mark"), (b"\xff\xfe", "a UTF-16 byte-order mark"),
         (b"\xfe\xff", "a UTF-16 byte-order mark"))


def read_toml(path: Path) -> dict:
    """A scene or study file's tables; TomlFileProblem names what is wrong with the file."""
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise TomlFileProblem(f"cannot be read: {e.strerror}") from None
    for bom, what in _BOMS:
        if raw.startswith(bom):
            raise TomlFileProblem(f"starts with {what}: save it as UTF-8 without BOM")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw[:e.start].count(b"\n") + 1
        raise TomlFileProblem(f"is not UTF-8 text (byte 0x{raw[e.start]:02x} on line {line}): "
                              "save it as UTF-8") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise TomlFileProblem(f"is not valid TOML: {e}") from None


def apply_overrides(data: dict, overrides: dict[str, Any]) -> dict:
    """Return a copy of scene tables with dotted-key overrides ("bulldozer.amplitude_m": 0.01)."""
    import copy

    out = copy.deepcopy(data)
    for dotted, value in overrides.items():
        *tables, key = dotted.split(".")
        node = out
        for t in tables:
            node = node.setdefault(t, {})
        node[key] = value
    return out


def scene_reference() -> str:
    """Markdown reference of every scene key: type, default, rule and meaning (docs/scene.md)."""
    out = ["# Scene file reference", "",
           "Generated from `liggghts_driver/scene.py` (`python -m liggghts_driver.scene`).",
           "SI units, angles in degrees. `name` (letters, digits, `_-.`) is required.", ""]
    for table, cls in TABLES.items():
        need = "required" if table in REQUIRED_TABLES else "optional"
        out += [f"## [{table}] ({need})", "", "| key | type | default | rule | meaning |", "|---|---|---|---|---|"]
        for f in dataclasses.fields(cls):
            if f.default is not dataclasses.MISSING:
                default = "derived" if f.default is None else f"`{f.default}`"
            elif f.default_factory is not dataclasses.MISSING:
                default = f"`{f.default_factory()}`"
            else:
                default = "required"
            out.append(f"| `{f.name}` | {f.type.replace(' | None', '')} | {default} | "
                       f"{f.metadata.get('rule', '')} | {f.metadata.get('doc', '')} |")
        out.append("")
    out += ["## Rules across keys", "",
            "- `amplitude_m` at most half of `length_m` and at most `height_m`;",
            "- `height_m` at least 4 and `length_m` at least 8 of the largest grains, D (1 + polydispersity);",
            "- at least 50 grains in the pile (and at most 5e6), at least 50 grains per MPI process;",
            "- `plates`: grains no longer than the plate gap; with a mixture, the gap below twice the smallest grain;",
            "- a mixture sets both `small_fraction` > 0 and `small_diameter_ratio` < 1;",
            "- `rough_floor` and `rough_face` with inplane and plates only; `fill = lattice` not with cylinders;",
            "- `drive = box` with inplane and plates only, and the cosine waveform;",
            "- `cylinders`: `length_m` within [0.5, 2] diameters (default D), the gap (`plate_gap` times L) at most",
            f"  {CYLINDER_MAX_GAP} L, one MPI process, no lid;"
            " `end_spheres` only with cylinders;",
            "- `turned_fraction` > 0 with cylinders only, the largest diameter D (1 + polydispersity) below the",
            "  gap (`plate_gap` times L), and `end_spheres` even (default 4 then: both families have the same spheres);",
            "- the timestep (given or derived) within [0.01, 0.3] of the Rayleigh time of the smallest grain;",
            "  it is then shortened so that a half period is a whole number of steps (the extremes fall on steps);",
            "- the peak wall acceleration x0/2 (2 pi / T)^2 below g;",
            "- a lid needs a pile longer than the stroke by at least 6 grain diameters, and a flat initial surface;",
            f"  its mass at most {LID_MAX_PILE_MASSES:g} times the pile's (estimated grain count times grain mass);",
            f"- every stage at most {INT32_MAX} steps (LIGGGHTS' `run N` is a 32-bit int), and so every",
            "  output interval (thermo, dumps, the force series);",
            "- `output.contacts` not with cylinders;",
            "- `steady_window_cycles`, `steady_check_cycles` and `min_cycles` only with `until_steady = true`, and",
            "  then `cycles` (the upper bound) above the window and not below `min_cycles`.", ""]
    return "\n".join(out)


if __name__ == "__main__":
    print(scene_reference(), end="")
