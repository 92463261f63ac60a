"""Errors of the driver: setup errors (bad scene, missing binary) apart from run failures."""
from __future__ import annotations

from pathlib import Path


class EmbankmentError(Exception):
    """Base of every error the driver raises."""


class InvalidInput(EmbankmentError, ValueError):
    """Input rejected before anything runs (a scene, a study file, an option)."""


class UsageError(InvalidInput):
    """A command-line option or argument that cannot be used; the message names it."""


class SceneError(InvalidInput):
    """An invalid scene: one or more (key, value, rule) problems, found before LIGGGHTS starts."""

    def __init__(self, problems: list[tuple[str, object, str]], source: str | None = None):
        self.problems = problems
        self.source = source
        where = f"{source}: " if source else ""
        lines = [f"{where}{key} = {value!r}: {rule}" for key, value, rule in problems]
        super().__init__("invalid scene\n  " + "\n  ".join(lines))


class LiggghtsNotFound(EmbankmentError):
    """The LIGGGHTS binary (or mpirun) is not on PATH."""


class LiggghtsFailed(EmbankmentError):
    """A LIGGGHTS run ended badly: ERROR line, non-zero exit, lost atoms, or killed."""

    def __init__(self, reason: str, log_path: Path | None = None, returncode: int | None = None):
        self.reason = reason
        self.log_path = log_path
        self.returncode = returncode
        where = f" (log: {log_path})" if log_path else ""
        super().__init__(f"LIGGGHTS failed: {reason}{where}")


class RunInterrupted(EmbankmentError):
    """The run was stopped by the user (Ctrl-C or a signal); the run folder is marked so."""


class RunFolderBusy(EmbankmentError):
    """The run folder is locked by a live run (its driver holds the folder's lock file)."""


class PostProcessError(EmbankmentError):
    """The LIGGGHTS run is done, but ingest or analysis after it failed (the run folder is kept)."""


# exit codes of the commands, most specific first
EXIT_CODES = ((InvalidInput, 2), (LiggghtsNotFound, 3), (RunInterrupted, 130), (EmbankmentError, 1))


def exit_code(error: EmbankmentError) -> int:
    return next(code for kind, code in EXIT_CODES if isinstance(error, kind))
