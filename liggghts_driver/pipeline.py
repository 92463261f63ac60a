"""What follows a finished LIGGGHTS run: ingest into HDF5, analysis, the theory next to it."""
from __future__ import annotations

from pathlib import Path


def after_run(directory: Path, manifest: dict) -> dict:
    """Post-process a finished run; returns entries for its manifest (a `report` of lines to print)."""
    return {"report": []}
