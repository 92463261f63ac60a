"""Run folders and result files named by an earlier version of a run's id.

A run id is a readable prefix of the overrides and a hash of the scene. Versions before
`Scene.stated` hashed every field, defaults included, so each new scene option renamed every run.
`adopt_earlier_ids` finds, for each run of a study without a folder (or a result file) of its own
id, one of the same prefix whose recorded scene states the same as the run's, and renames it to
the run's id, recording the new hash: nothing finished is lost or run again. A finished folder
whose scene differs from the run's only in where it stops (`checkpoints.RUN_LENGTH_KEYS`: a study
that asks one of its settings for more cycles, or for a later steady window) is renamed too, its
manifest unchanged, so that the run extends it from its last checkpoint rather than starting
again; its result file stays until the extended run's own supersedes it (`drop_superseded`).
"""
from __future__ import annotations

import os
from pathlib import Path

from ..checkpoints import but_length, same_but_length
from ..runfolder import hdf5_path, is_locked, read_manifest, write_manifest, write_text_atomic
from ..runner import same_scene, scene_hash
from ..scene import stated_of
from .results import is_extendable, read_record, record_path, record_text, results_dir
from .spec import DEFAULT_ROOT, Study


def _prefix(run_id: str) -> str:
    return run_id.rsplit("-", 1)[0] + "-"


def _renamed_hdf5(folder: Path, old_name: str, manifest: dict) -> dict:
    """The run's HDF5 file is named after its folder: rename it with the folder, and its entries
    in the manifest."""
    old, new = folder / f"{old_name}.h5", hdf5_path(folder)
    if not old.exists():
        return {}
    os.rename(old, new)
    sums = dict(manifest.get("file_sha256") or {})
    if old.name in sums:
        sums[new.name] = sums.pop(old.name)
    return {"hdf5": new.name, "file_sha256": sums}


def adopt_earlier_ids(study: Study, root: str | Path = DEFAULT_ROOT) -> list[tuple[str, str]]:
    """Rename run folders and result files of earlier ids to the study's ids; return the
    (old name, new name) pairs."""
    renamed = []
    study_dir = study.directory(root)
    rdir = results_dir(study, root)
    ids = study.run_ids
    orphans = {o: read_manifest(o) for o in (sorted(study_dir.iterdir()) if study_dir.is_dir() else [])
               if o.is_dir() and o.name not in ids and not is_locked(o)}   # a live run keeps its folder
    # the orphans by their scene but for where it stops, each read once: a run looks up its own only
    by_shape: dict[str, list[Path]] = {}
    for o, m in orphans.items():
        stated = stated_of((m or {}).get("scene"))
        if stated is not None:
            by_shape.setdefault(but_length(stated), []).append(o)
    for run in study.runs:
        digest = scene_hash(run.scene)
        folder = study_dir / run.id
        if not folder.exists():
            same = [o for o, m in orphans.items() if o.name.startswith(_prefix(run.id)) and m and same_scene(m, run.scene)]
            # an extended run's id may have another prefix: its overrides name where it stops
            longer = [] if same else [o for o in by_shape.get(but_length(run.scene.stated()), [])
                                      if o in orphans and is_extendable(orphans[o], run.scene)]
            for other in (same or longer)[:1]:
                m = orphans.pop(other)
                os.rename(other, folder)
                write_manifest(folder, {**m, **({"scene_sha256": digest} if same else {}),
                                        **_renamed_hdf5(folder, other.name, m)})
                renamed.append((other.name, run.id))
        target = record_path(study, run.id, root)
        if rdir.is_dir() and not target.exists():
            for other in sorted(rdir.glob(_prefix(run.id) + "*.json")):
                rec = read_record(other)
                if other.stem not in ids and rec and same_scene(rec, run.scene):
                    rec.update(run_id=run.id, scene_sha256=digest)
                    write_text_atomic(target, record_text(rec))
                    other.unlink()
                    renamed.append((other.name, target.name))
                    break
    return renamed


def drop_superseded(study: Study, runs, root: str | Path = DEFAULT_ROOT) -> list[Path]:
    """Remove the result files that the records of `runs` (StudyRuns) supersede: of no run of the
    study, for the same scene as one of them but for where it stops (the run it extended). Each
    record of the study is read once."""
    ids = study.run_ids
    wanted = [r.scene.stated() for r in runs]
    dropped = []
    for other in sorted(results_dir(study, root).glob("*.json")) if wanted else []:
        if other.stem in ids:
            continue
        stated = stated_of((read_record(other) or {}).get("scene"))
        if stated is not None and any(same_but_length(stated, w) for w in wanted):
            other.unlink()
            dropped.append(other)
    return dropped
