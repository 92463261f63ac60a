"""What produced a run: versions of embankment, Python, numpy, h5py and LIGGGHTS, the git commit
of the code when it runs from a checkout, the host; and the sha256 of each output file.

Recorded in `manifest.json` under `provenance` and `file_sha256`, so that a result can be traced
to the code and the data it came from.
"""
from __future__ import annotations

import hashlib
import importlib.metadata
import platform
import socket
import subprocess
import sys
from pathlib import Path

HASH_BLOCK = 1 << 20
_PACKAGE_DIR = Path(__file__).resolve().parent


def _version(distribution: str) -> str | None:
    try:
        return importlib.metadata.version(distribution)
    except importlib.metadata.PackageNotFoundError:
        return None


def git_commit(where: Path = _PACKAGE_DIR) -> str | None:
    """The commit of the checkout holding the code, with `-dirty` when it has local changes;
    None outside a checkout or without git."""
    try:
        head = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"], check=False, capture_output=True,
                              text=True, timeout=10)
        if head.returncode != 0:
            return None
        dirty = subprocess.run(["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"], check=False,
                               capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return head.stdout.strip() + ("-dirty" if dirty.returncode == 0 and dirty.stdout.strip() else "")


def collect(liggghts_version: str | None = None) -> dict:
    """The `provenance` entry of a manifest."""
    return {
        "embankment": _version("embankment"),
        "git_commit": git_commit(),
        "python": platform.python_version(),
        "python_executable": sys.executable,
        "numpy": _version("numpy"),
        "h5py": _version("h5py"),
        "liggghts": liggghts_version,
        "host": socket.gethostname(),
        "platform": platform.platform(),
    }


def sha256_file(path: str | Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(HASH_BLOCK):
            digest.update(block)
    return digest.hexdigest()


def file_hashes(directory: str | Path, names) -> dict[str, str]:
    """{file name: sha256} of the named files of `directory` that exist."""
    directory = Path(directory)
    return {name: sha256_file(directory / name) for name in sorted(set(names))
            if (directory / name).is_file()}
