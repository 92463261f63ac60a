"""What follows a finished LIGGGHTS run: ingest into HDF5, analysis and figures, the theory next to it."""
from __future__ import annotations

from pathlib import Path

FIGURES_DIR = "figures"


def after_run(directory: Path, manifest: dict) -> dict:
    """Post-process a finished run; returns entries for its manifest.

    `metrics` are the analysis' JSON metrics, `report` the lines `embankment run` prints.
    """
    from analysis.ingest import ingest
    from analysis.summary import analyze

    directory = Path(directory)
    h5 = ingest(directory)
    metrics = analyze(h5, figures_dir=directory / FIGURES_DIR)
    return {"hdf5": h5.name, "figures": FIGURES_DIR, "metrics": metrics,
            "report": report_lines(manifest, metrics)}


def report_lines(manifest: dict, metrics: dict) -> list[str]:
    """The run's measured slope and forces next to the Coulomb prediction, where phi is known."""
    from analysis.theory_cli import predict

    mat = manifest["scene"]["material"]
    lines = [f"hdf5: {manifest['name']}.h5   figures: {FIGURES_DIR}/"]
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
