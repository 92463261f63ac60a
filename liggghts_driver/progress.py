"""Follow LIGGGHTS' screen output: stage markers, thermo steps, loop times, warnings; a progress bar."""
from __future__ import annotations

import re

from tqdm import tqdm

# printed by viblin for every move/mesh fix, and harmless
IGNORED_WARNINGS = ("Movement type wiggle requires only",)
MARKER = re.compile(r"^EMBANKMENT stage=(\w+)(.*)$")
LOOP = re.compile(r"^Loop time of ([\d.eE+-]+) on (\d+) procs for (\d+) steps with (\d+) atoms")
THERMO_COLUMNS = 7  # step atoms ke c_rke v_P v_wallx c_maxdelta, as the deck's thermo_style sets them


class LogWatcher:
    """Fed line by line; keeps what the driver checks afterwards and moves a tqdm bar."""

    def __init__(self, total_steps: int | None = None, steps_per_cycle: int | None = None,
                 enabled: bool | None = None):
        self.markers: dict[str, dict[str, int]] = {}
        self.min_atoms: dict[str, int] = {}
        self.max_overlap_m: dict[str, float] = {}
        self.max_kinetic_j: dict[str, float] = {}
        self.warnings: list[str] = []
        self.loop_seconds_by_stage: dict[str, float] = {}  # keyed by the stage a `run` belongs to
        self.particle_steps = 0
        self.stage: str | None = None
        self.stage_steps = 0            # steps the current stage runs, from its marker
        self.last_step: int | None = None  # the last thermo step of the current stage
        self._stage_first: int | None = None
        self._run_before = 0            # steps run (first to last thermo step) by earlier stages
        self._done_before = 0
        self.steps_per_cycle = steps_per_cycle
        # disable=None: a bar only on a terminal
        self.bar = tqdm(total=total_steps, unit="step", unit_scale=True, disable=None if enabled is None else not enabled,
                        dynamic_ncols=True, leave=True)

    def feed(self, line: str) -> None:
        line = line.rstrip()
        if m := MARKER.match(line):
            stage = m.group(1)
            values = dict(kv.split("=", 1) for kv in m.group(2).split())
            self.markers[stage] = {k: int(v) for k, v in values.items()}
            if "steps" in values:
                self._done_before += self.stage_steps
                self._run_before += self._stage_run()
                self.stage_steps = int(values["steps"])
                self.stage, self.last_step, self._stage_first = stage, None, None
                self.bar.set_description(stage)
            return
        if m := LOOP.match(line):
            stage = self.stage or "setup"
            self.loop_seconds_by_stage[stage] = self.loop_seconds_by_stage.get(stage, 0.0) + float(m.group(1))
            self.particle_steps += int(m.group(3)) * int(m.group(4))
            return
        if line.startswith("WARNING"):
            if any(w in line for w in IGNORED_WARNINGS):
                return
            if len(self.warnings) < 50 and line not in self.warnings:
                self.warnings.append(line)
            return
        parts = line.split()
        if len(parts) == THERMO_COLUMNS and parts[0].isdigit() and parts[1].isdigit() and self.stage:
            step, atoms = int(parts[0]), int(parts[1])
            self.last_step = step
            self._stage_first = step if self._stage_first is None else self._stage_first
            self.min_atoms[self.stage] = min(atoms, self.min_atoms.get(self.stage, atoms))
            try:
                overlap, ke = float(parts[6]), float(parts[2])
            except ValueError:
                overlap = ke = float("nan")
            self.max_kinetic_j[self.stage] = max(ke, self.max_kinetic_j.get(self.stage, ke))
            self.max_overlap_m[self.stage] = max(overlap, self.max_overlap_m.get(self.stage, overlap))
            self.bar.n = self._done_before + step
            if self.stage == "cycles" and self.steps_per_cycle:
                self.bar.set_postfix_str(f"cycle {step / self.steps_per_cycle:.2f}", refresh=False)
            self.bar.refresh()

    @property
    def loop_seconds(self) -> float:
        """LIGGGHTS' loop seconds of every `run`, all stages."""
        return sum(self.loop_seconds_by_stage.values())

    @property
    def steps_run(self) -> int:
        """Steps between the first and the last thermo line of each stage, summed: what this
        output shows LIGGGHTS to have run (a resumed stage starts at its checkpoint's step)."""
        return self._run_before + self._stage_run()

    def _stage_run(self) -> int:
        if self.last_step is None or self._stage_first is None:
            return 0
        return self.last_step - self._stage_first

    def close(self) -> None:
        self.bar.close()
