"""What follows a finished LIGGGHTS run: ingest into HDF5, analysis and figures, the theory next
to it; and the HDF5 file of a run folder for the commands that read one."""
from __future__ import annotations

import sys
import warnings
from pathlib import Path

import h5py

from analysis.compute import analyze
from analysis.errors import IngestError
from analysis.io.ingest import default_output, ingest
from analysis.physics.coulomb import predict

from ..runfolder import FIGURES_DIR, MANIFEST, hdf5_path, ingest_inputs, is_run_folder


def ingest_folder(directory: str | Path, out: str | Path | None = None, **options) -> Path:
    """Ingest a run folder's dump and wall force series into its HDF5 file (or `out`)."""
    directory = Path(directory)
    try:
        inputs = ingest_inputs(directory)
    except ValueError as exc:
        raise IngestError(str(exc)) from None
    if inputs["force_missing"]:
        warnings.warn(f"{directory}: its wall force series is missing; the HDF5 file will have no "
                      "wall force", stacklevel=2)
    if not Path(inputs["dump"]).is_file():
        raise IngestError(f"{inputs['dump']}: no such dump file")
    return ingest(inputs["dump"], out if out is not None else hdf5_path(directory),
                  force=inputs["force"], force_columns=inputs["force_columns"],
                  manifest=inputs["manifest"], contacts=inputs["contacts"],
                  wall_contacts=inputs["wall_contacts"], **options)


def ingest_source(source: str | Path, out: str | Path | None = None, **options) -> Path:
    """Ingest a run folder (into its HDF5 file) or a bare dump or glob of dumps (into the dump's
    name with .h5), or into `out`; `options` go to `analysis.io.ingest.ingest`."""
    if Path(source).is_dir():
        if not is_run_folder(source):
            raise IngestError(f"{source}: no {MANIFEST}, so not a run folder; pass a dump file "
                              "to ingest a bare dump")
        return ingest_folder(source, out, **options)
    return ingest(source, out if out is not None else default_output(source), **options)


def run_file(source: str | Path, what: str = "RUN_DIR_OR_H5") -> Path:
    """The HDF5 file of a run folder (ingested first when missing), or the HDF5 file given."""
    source = Path(source)
    if source.is_dir():
        h5 = hdf5_path(source)
        if h5.is_file():
            return h5
        if not is_run_folder(source):
            raise IngestError(f"{what} {source}: neither a run folder (no {MANIFEST}) nor holding "
                              f"{h5.name}")
        print(f"ingesting {source} into {h5.name}", file=sys.stderr)
        return ingest_folder(source)
    if not source.is_file():
        raise IngestError(f"{what} {source}: no such run folder or HDF5 file")
    if not h5py.is_hdf5(source):
        raise IngestError(f"{what} {source}: not an HDF5 file; give a run folder or the .h5 file "
                          "that `embankment ingest` wrote")
    return source


def after_run(directory: Path, manifest: dict) -> dict:
    """Post-process a finished run; returns entries for its manifest.

    `metrics` are the analysis' JSON metrics, `report` the lines `embankment run` prints.
    """
    directory = Path(directory)
    h5 = ingest_folder(directory)
    metrics = analyze(h5, figures_dir=directory / FIGURES_DIR)
    return {"hdf5": h5.name, "figures": FIGURES_DIR, "metrics": metrics,
            "report": report_lines(manifest, metrics, h5.name)}


def report_lines(manifest: dict, metrics: dict, hdf5_name: str) -> list[str]:
    """The run's measured slope and forces next to the Coulomb prediction, where phi is known."""
    mat = manifest["scene"]["material"]
    lines = [f"hdf5: {hdf5_name}   figures: {FIGURES_DIR}/"]
    def g(key, unit=""):
        v = metrics.get(key)
        return "n/a" if v is None else f"{v:.3g}{unit}"

    lines.append(f"measured (last cycle): beta = {g('beta_deg', ' deg')}, P max = {g('P_max_N', ' N')}, "
                 f"P min = {g('P_min_N', ' N')}, mean convection = {g('mean_speed', ' m/cycle')}, "
                 f"D_xx = {g('D_xx')}, D_zz = {g('D_zz', ' m^2/cycle')}")
    phi = mat.get("bulk_friction_deg")
    if phi is None:
        lines.append("theory: give [material] bulk_friction_deg (the packing's macroscopic phi) for the Coulomb prediction")
        return lines
    phi_w = mat.get("bulk_wall_friction_deg", mat["wall_friction_deg"])
    t = predict(phi, phi_w)
    unit = metrics.get("force_unit_N")
    in_n = (lambda p: f" = {p * unit:.3g} N") if unit else (lambda p: "")
    lines.append(f"theory (phi = {phi:g}, phi_w = {phi_w:g} deg): flat surface P_passive = {t['P_passive']:.3g}"
                 f"{in_n(t['P_passive'])}, P_active = {t['P_active']:.3g}{in_n(t['P_active'])} (rho g h0^2/2 units)")
    if t["cyclic_reason"] is None:
        lines.append(f"theory cyclic: beta_cyclic = {t['beta_cyclic_deg']:.1f} deg at alpha = {t['alpha_cyclic_deg']:.1f} deg, "
                     f"P_passive = {t['P_passive_cyclic']:.3g}{in_n(t['P_passive_cyclic'])}, "
                     f"P_active = {t['P_active_cyclic']:.3g}{in_n(t['P_active_cyclic'])}")
    else:
        lines.append(f"theory cyclic: no cyclic solution ({t['cyclic_reason']})")
    return lines
