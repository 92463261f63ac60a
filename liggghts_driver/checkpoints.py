"""Checkpoints of the cyclic stage: when they are written, which one a run resumes from, what a
LIGGGHTS restart carries, and how a run folder is cut back to a checkpoint before it goes on.

The deck writes a restart (`write_restart`, then renamed into place, so any
`checkpoint.<step>.restart` is complete) every `numerics.checkpoint_every_cycles` cycles and at
the end of the run, always at the pulled-back extreme (phase 0), and removes all but the last two.
Checked with LIGGGHTS 3.8 (tests/test_longruns.py): after `read_restart` and the same fix ids,
`fix move/mesh` continues its motion from the restart's time (the extremes stay exact), the
grain-grain, primitive-wall and mesh-wall contact histories are restored, and the lid's
`fix rigid single` rebuilds its body from the grains' positions and velocities, and `fix
multisphere` restores the cylinders' bodies (the pile goes on as the uninterrupted one). A changed
contact model is not carried (LIGGGHTS refuses the restart): the scene, but for the number of
cycles and of processes, must be the one the checkpoints were written for. `fix print`
does not print at the first step of a run and `dump ... append yes` writes the checkpoint's frame
again: so the force series is kept up to the checkpoint step, the dumps up to the step before it.
A binary dump cannot be appended to (`append yes` is ignored for it): its earlier frames wait
aside (`runfolder.resume_head`) and are joined to the new ones when the attempt ends.
"""
from __future__ import annotations

import json
import mmap
import os
import re
import struct
from dataclasses import dataclass
from pathlib import Path

from .errors import InvalidInput
from .scene import stated_of
from .runfolder import (
    CHECKPOINT_GLOB,
    CHECKPOINT_TMP,
    CONTACTS_FILE,
    DECK_FILE,
    FORCE_FILE,
    WALL_CONTACTS_FILE,
    atomic_path,
    checkpoint_file,
    resume_head,
    strobe_file,
)

KEPT = 2  # checkpoints kept in a run folder
EVERY_CYCLES = 5  # default numerics.checkpoint_every_cycles (its cost: docs/benchmarks.md)
# scene keys that say where a run stops, not how its grains move
RUN_LENGTH_KEYS = (("bulldozer", "cycles"), ("bulldozer", "until_steady"), ("bulldozer", "min_cycles"),
                   ("bulldozer", "steady_window_cycles"), ("bulldozer", "steady_check_cycles"))
# scene keys that may differ between the run that wrote a checkpoint and the one that goes on from it
FREE_KEYS = (("numerics", "np"), ("numerics", "checkpoint_every_cycles")) + RUN_LENGTH_KEYS
_CHECKPOINT_RE = re.compile(r"^checkpoint\.(\d+)\.restart$")


@dataclass(frozen=True)
class Plan:
    """How a run goes: `fresh` from the fill, `resume` an unfinished run or `extend` a finished one
    from the checkpoint at `step` of the cyclic stage (cycle `cycle`)."""

    mode: str = "fresh"
    step: int = 0
    cycle: int = 0

    @property
    def goes_on(self) -> bool:
        return self.mode != "fresh"


def steps_per_cycle(d) -> int:
    return 2 * d.steps_per_half_cycle


def schedule(scene, d) -> list[int]:
    """The steps of the cyclic stage at which the deck writes a checkpoint (the last: its end)."""
    every = every_cycles(scene) * steps_per_cycle(d)
    steps = list(range(every, d.cycle_steps, every))
    return steps + [d.cycle_steps]


def every_cycles(scene) -> int:
    return scene.numerics.checkpoint_every_cycles or EVERY_CYCLES


def kept(directory: Path) -> list[int]:
    """Steps of the complete checkpoints in the folder, oldest first."""
    steps = []
    for p in Path(directory).glob(CHECKPOINT_GLOB):
        if m := _CHECKPOINT_RE.match(p.name):
            steps.append(int(m.group(1)))
    return sorted(steps)


def _comparable(scene_dict: dict, keys=FREE_KEYS) -> dict:
    out = {k: dict(v) if isinstance(v, dict) else v for k, v in scene_dict.items()}
    for table, key in keys:
        out.get(table, {}).pop(key, None)
    return out


def but_length(stated: dict) -> str:
    """A stated scene without where its run stops (`RUN_LENGTH_KEYS`), as canonical JSON, a key to
    index folders by: scenes with the same one are `same_but_length`, and for validated scenes
    (whose values the schema makes floats, ints or strings alike) the converse holds too."""
    return json.dumps(_comparable(stated, RUN_LENGTH_KEYS), sort_keys=True)


def same_but_length(stated_a: dict, stated_b: dict) -> bool:
    """Whether two stated scenes differ at most in where their runs stop (`RUN_LENGTH_KEYS`)."""
    return _comparable(stated_a, RUN_LENGTH_KEYS) == _comparable(stated_b, RUN_LENGTH_KEYS)


def stopped_as_asked(steady: dict | None, bulldozer) -> bool:
    """Whether a run folder's `until_steady` record is a stop this until-steady scene asks for: it
    stopped (steady, or at the bound) with the scene's upper bound and its `min_cycles`."""
    steady = steady or {}
    return bool(bulldozer.until_steady and steady.get("stopped") and steady.get("max_cycles") == bulldozer.cycles
                and steady.get("min_cycles") == bulldozer.min_cycles)


def on_the_way(steady: dict | None, cycles: int, bulldozer) -> bool:
    """Whether a finished run of `cycles` (its `until_steady` record `steady`, None for a fixed
    length) ends no later than this scene's run could have stopped, so that extending it is that
    run: within the scene's cycles, and under an until-steady scene with its steady checks begun no
    later (`min_cycles`) over the same window, or, run to a fixed length, ending before the scene's
    first check (`min_cycles`). A run forced past a check this scene makes would stand for a later
    stop than the scene's."""
    if cycles > bulldozer.cycles:
        return False
    if not bulldozer.until_steady:
        return True
    if not steady:
        return cycles <= (bulldozer.min_cycles or 0)
    return ((steady.get("min_cycles") or 0) <= (bulldozer.min_cycles or 0)
            and steady.get("window_cycles") == bulldozer.window_cycles)


def plan_run(scene, d, directory: Path, old: dict | None, *, from_scratch: bool = False) -> Plan:
    """Decide how a run in `directory` (whose manifest is `old`) goes on.

    An unfinished run (failed, interrupted, or running in a process that is gone) of the same
    scene resumes from its last good checkpoint; a finished one asked for more cycles, the rest of
    the scene unchanged, is extended from its end. An unfinished run that cannot go on (its checkpoints
    lie beyond the cycles asked, its dumps do not reach them, or they were written for another scene)
    is refused rather than discarded; everything else starts fresh; a finished run is left to the
    caller.
    """
    if old is None or from_scratch:
        return Plan()
    recorded = old.get("scene") or {}
    same_rest = _comparable(stated_of(recorded) or recorded) == _comparable(scene.stated())
    old_cycles = (recorded.get("bulldozer") or {}).get("cycles")
    new_cycles = scene.bulldozer.cycles
    done = old.get("status") == "done"
    if done:
        if not same_rest or old_cycles is None or new_cycles == old_cycles:
            return Plan()
        if new_cycles < old_cycles:
            raise InvalidInput(f"{directory} holds a finished run of {old_cycles} cycles: [bulldozer] cycles = "
                               f"{new_cycles} cannot shorten it (use --force to run it again, or another --out)")
    steps = kept(directory)
    if not same_rest:
        if steps:
            raise InvalidInput(f"{directory} holds an unfinished run of a different scene, with checkpoints: "
                               "resuming it would mix two scenes; --from-scratch discards it and starts this one")
        return Plan()
    spc = steps_per_cycle(d)
    for step in reversed(steps):
        if step % spc or step >= d.cycle_steps:
            continue
        if _consistent(directory, scene, d, step):
            _refuse_free_tilts(directory, scene)
            return Plan("extend" if done else "resume", step, step // spc)
    if done:
        raise InvalidInput(f"{directory}: the finished run has no checkpoint at its last cycle to extend from "
                           "(it was run before checkpoints existed, or they were removed); use --force to run "
                           f"{new_cycles} cycles from the start")
    beyond = [step for step in steps if step >= d.cycle_steps]
    if beyond:   # starting again would discard a run that already got further than asked
        raise InvalidInput(f"{directory} holds an unfinished run with a checkpoint at cycle {max(beyond) // spc}: "
                           f"[bulldozer] cycles = {new_cycles} cannot shorten it (resume it with at least "
                           f"{max(beyond) // spc + 1} cycles, or --from-scratch to discard it)")
    if steps:   # its dumps do not reach any checkpoint: starting again would discard them
        raise InvalidInput(f"{directory} holds an unfinished run whose checkpoints (at cycle "
                           f"{', '.join(str(s // spc) for s in steps)}) its dumps and force series do not "
                           "reach, so it cannot resume; --from-scratch discards it and starts again")
    return Plan()


def _refuse_free_tilts(directory: Path, scene) -> None:
    """A cylinders checkpoint carries its bodies' turning flags: one written by a deck whose bodies
    could tilt out of the plane (before each turned about y only, `tflag off on off`) would go on
    with grains that tumble through the gap, so it is refused rather than continued."""
    if scene.model.kind != "cylinders":
        return
    deck = Path(directory) / DECK_FILE
    lines = [ln for ln in deck.read_text().splitlines() if "use_density" in ln] if deck.is_file() else []
    free = [ln for ln in lines if "tflag off on off" not in ln]
    if free or not lines:
        raise InvalidInput(f"{directory}: its checkpoints were written by a deck ({DECK_FILE}) whose cylinder "
                           "bodies may tilt out of the plate plane (no `tflag off on off`), and a restart keeps "
                           "that; use --force (or --from-scratch) to run it again with bodies that turn about y only")


def _series_files(scene) -> list[tuple[str, str]]:
    """The dumps written at the strobe steps and their kind."""
    files = [(strobe_file(scene.output.dump_format), scene.output.dump_format)]
    if scene.output.contacts:
        files += [(CONTACTS_FILE, "text"), (WALL_CONTACTS_FILE, "text")]
    return files


def _consistent(directory: Path, scene, d, step: int) -> bool:
    """The folder's series reach the checkpoint: every frame up to `step`, every force sample."""
    for name, kind in _series_files(scene):
        # a binary dump may still be in two parts (its driver was killed): prepare() joins them
        head = frame_steps(directory / resume_head(name), kind) if kind == "binary" else []
        steps = head + frame_steps(directory / name, kind)
        if [s for s in steps if s <= step] != list(range(0, step + 1, d.steps_per_half_cycle)):
            return False
    rows = force_steps(directory / FORCE_FILE)
    return [s for s in rows if s <= step] == list(range(d.steps_per_force_sample, step + 1, d.steps_per_force_sample))


def _frame_offsets(path: Path, kind: str) -> list[tuple[int, int]]:
    """(step, byte offset) of every complete frame header of a dump."""
    if not path.exists() or path.stat().st_size == 0:
        return []
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as buf:
        if kind == "binary":
            return _binary_offsets(buf)
        return [(int(m.group(1)), m.start()) for m in re.finditer(rb"ITEM: TIMESTEP\n(\d+)\n", buf)]


_BIN_HEAD = struct.Struct("<qqi6i6d")  # LIGGGHTS binary dump: step natoms triclinic boundary[6] box[6]
_BIN_TILT = struct.Struct("<3d")
_BIN_SIZES = struct.Struct("<ii")  # size_one nchunk
_BIN_COUNT = struct.Struct("<i")


def _binary_offsets(buf) -> list[tuple[int, int]]:
    out, pos, end = [], 0, len(buf)
    while pos + _BIN_HEAD.size <= end:
        start = pos
        step, _natoms, triclinic, *_ = _BIN_HEAD.unpack_from(buf, pos)
        pos += _BIN_HEAD.size + (_BIN_TILT.size if triclinic else 0)
        if pos + _BIN_SIZES.size > end:
            break
        _size_one, nchunk = _BIN_SIZES.unpack_from(buf, pos)
        pos += _BIN_SIZES.size
        for _ in range(nchunk):
            if pos + _BIN_COUNT.size > end:
                return out
            (n,) = _BIN_COUNT.unpack_from(buf, pos)
            pos += _BIN_COUNT.size + 8 * n
        if pos > end:
            break
        out.append((step, start))
    return out


def frame_steps(path: Path, kind: str = "text") -> list[int]:
    return [s for s, _ in _frame_offsets(Path(path), kind)]


def force_steps(path: Path) -> list[int]:
    if not Path(path).exists():
        return []
    steps = []
    with open(path, "rb") as f:
        for line in f:
            if line[:1].isdigit() and line.endswith(b"\n"):
                steps.append(int(line.split(None, 1)[0]))
    return steps


def _truncate_dump(path: Path, kind: str, step: int) -> None:
    """Drop the frames at and after `step`: the resumed run writes its first frame again."""
    cut = next((off for s, off in _frame_offsets(path, kind) if s >= step), None)
    if cut is not None:
        os.truncate(path, cut)


def _truncate_force(path: Path, step: int) -> None:
    """Keep the samples up to `step` (fix print does not print at the first step of a run)."""
    if not path.exists():
        return
    offset = 0
    with open(path, "rb") as f:
        for line in f:
            if line[:1].isdigit() and (not line.endswith(b"\n") or int(line.split(None, 1)[0]) > step):
                break
            offset += len(line)
    os.truncate(path, offset)


def prepare(directory: Path, scene, plan: Plan) -> None:
    """Cut the run folder back to the plan's checkpoint: its series end there, newer checkpoints
    (there should be none) and a half-written one go, and only the last `KEPT` remain."""
    directory = Path(directory)
    join_heads(directory, scene)
    for name, kind in _series_files(scene):
        _truncate_dump(directory / name, kind, plan.step)
        if kind == "binary" and (directory / name).exists():
            os.replace(directory / name, directory / resume_head(name))
    _truncate_force(directory / FORCE_FILE, plan.step)
    (directory / CHECKPOINT_TMP).unlink(missing_ok=True)
    steps = kept(directory)
    older = [s for s in steps if s < plan.step][-(KEPT - 1):] if KEPT > 1 else []
    for s in steps:
        if s != plan.step and s not in older:
            (directory / checkpoint_file(s)).unlink()


def join_heads(directory: Path, scene) -> None:
    """Put a binary dump's frames from before a resume back in front of those written since."""
    for name, kind in _series_files(scene):
        head = Path(directory) / resume_head(name)
        if kind != "binary" or not head.exists():
            continue
        tail = Path(directory) / name
        with atomic_path(tail) as tmp, open(tmp, "wb") as out:
            for part in (head, tail):
                if part.exists():
                    with open(part, "rb") as f:
                        while chunk := f.read(1 << 24):
                            out.write(chunk)
        head.unlink()


def clear(directory: Path) -> None:
    """Remove every checkpoint: the run starts from the fill."""
    for s in kept(directory):
        (Path(directory) / checkpoint_file(s)).unlink()
    (Path(directory) / CHECKPOINT_TMP).unlink(missing_ok=True)
    (Path(directory) / resume_head(strobe_file("binary"))).unlink(missing_ok=True)


def deck_context(scene, d, plan: Plan | None, directory: Path | None = None) -> dict:
    """What the deck needs: the restart to read (or None), and the checkpoints to write, each
    with the one it makes redundant (the third newest), so that the last `KEPT` remain."""
    plan = plan or Plan()
    todo = [s for s in schedule(scene, d) if s > plan.step]
    earlier = [s for s in (kept(directory) if directory is not None and plan.goes_on else []) if s <= plan.step]
    sequence = earlier + todo
    spc = steps_per_cycle(d)
    points = []
    for s in todo:
        i = sequence.index(s)
        drop = checkpoint_file(sequence[i - KEPT]) if i >= KEPT else None
        points.append({"step": s, "cycle": s // spc, "file": checkpoint_file(s), "drop": drop})
    return {"resume": ({"file": checkpoint_file(plan.step), "step": plan.step, "cycle": plan.cycle}
                       if plan.goes_on else None),
            "checkpoints": points, "checkpoint_tmp": CHECKPOINT_TMP}


def after_attempt(directory: Path, scene, d) -> dict:
    """Once LIGGGHTS has stopped, however it ended: join a binary dump, and return the
    manifest's `checkpoints` (the cycles of those kept)."""
    join_heads(directory, scene)
    return record(directory, d)


def record(directory: Path, d) -> dict:
    """The manifest's `checkpoints`: the cycles of those kept."""
    spc = steps_per_cycle(d)
    return {"kept_cycles": [s // spc for s in kept(directory)]}
