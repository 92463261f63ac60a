"""The temporary files of the HDF5 writers: `.NAME.PID.tmp` next to `NAME`, renamed into place
once complete. A writer killed by SIGKILL (or the machine going down) leaves its temporary
behind; `remove_stale` drops those whose owner process is gone."""
from __future__ import annotations

import os
import re
from pathlib import Path


def temporary_path(path: str | Path) -> Path:
    """Where this process writes `path` before renaming it into place (the name `H5MDWriter`
    gives its temporary too)."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def remove_stale(path: str | Path) -> list[Path]:
    """Remove the temporaries of `path` whose owner process no longer exists (on this machine);
    return what was removed. A live owner's temporary, another process still writing, is kept."""
    path = Path(path)
    pattern = re.compile(rf"^\.{re.escape(path.name)}\.(\d+)\.tmp$")
    removed = []
    try:
        entries = list(path.parent.iterdir())
    except OSError:
        return removed
    for entry in entries:
        m = pattern.match(entry.name)
        if m and int(m.group(1)) != os.getpid() and not _alive(int(m.group(1))):
            try:
                entry.unlink()
                removed.append(entry)
            except FileNotFoundError:
                pass
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True
