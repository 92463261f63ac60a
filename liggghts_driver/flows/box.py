"""Whether a scene's box holds the Coulomb wedge of the cyclic solution (a warning, not an error).

The wedge at beta_cyclic, with the failure plane at alpha_cyclic through the wall's foot, meets
the free surface at h0 / (tan alpha - tan beta) beyond the pushed wall's face; a box shorter than
that cuts the wedge, and the slopes and failure angles the run measures are then the box's as much
as the packing's. It needs the packing's macroscopic phi (`[material] bulk_friction_deg`).
"""
from __future__ import annotations

from analysis.errors import InvalidParameter
from analysis.physics.coulomb import BoxCheck, box_holds_cyclic_wedge

from ..scene import Scene


def wedge_check(scene: Scene) -> BoxCheck | None:
    """The scene's box against the cyclic wedge of its stated bulk friction (`[material]
    bulk_friction_deg`, and `bulk_wall_friction_deg` or else the contact wall friction) at its
    stroke; None without a bulk friction or when the angles sit at the edge of the theory's domain."""
    mat, g = scene.material, scene.geometry
    if mat.bulk_friction_deg is None:
        return None
    try:
        return box_holds_cyclic_wedge(g.length_m, g.height_m, mat.bulk_friction_deg, bulk_wall_friction(scene),
                                      stroke_m=scene.bulldozer.amplitude_m)
    except InvalidParameter:  # angles at the edge of the theory's domain: no wedge to place
        return None


def bulk_wall_friction(scene: Scene) -> float:
    """phi_w of the theory (deg): the stated bulk wall friction, else the contact wall friction."""
    mat = scene.material
    return mat.bulk_wall_friction_deg if mat.bulk_wall_friction_deg is not None else mat.wall_friction_deg


def wedge_warning(scene: Scene) -> str | None:
    """A one-line warning when the cyclic wedge reaches the far wall; None when it fits or when
    the scene gives no bulk friction (or its angles have no cyclic solution)."""
    check = wedge_check(scene)
    if check is None or check.holds is not False:
        return None
    mat, g = scene.material, scene.geometry
    return (f"warning: the Coulomb wedge at beta_cyclic = {check.beta_deg:.1f} deg (alpha = {check.alpha_deg:.1f} deg, "
            f"phi = {mat.bulk_friction_deg:g}, phi_w = {bulk_wall_friction(scene):g} deg) reaches the far wall: "
            f"[geometry] length_m = {g.length_m:g} m, {check.length_needed_m:.3g} m needed for h0 = {g.height_m:g} m "
            "and the stroke")
