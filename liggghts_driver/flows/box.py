"""Whether a scene's box holds the Coulomb wedge of the cyclic solution (a warning, not an error).

The wedge at beta_cyclic, with the failure plane at alpha_cyclic through the wall's foot, meets
the free surface at h0 / (tan alpha - tan beta) beyond the pushed wall's face; a box shorter than
that cuts the wedge, and the slopes and failure angles the run measures are then the box's as much
as the packing's. It needs the packing's macroscopic phi (`[material] bulk_friction_deg`).
"""
from __future__ import annotations

from analysis.errors import InvalidParameter
from analysis.physics.coulomb import box_holds_cyclic_wedge

from ..scene import Scene


def wedge_warning(scene: Scene) -> str | None:
    """A one-line warning when the cyclic wedge reaches the far wall; None when it fits or when
    the scene gives no bulk friction (or its angles have no cyclic solution)."""
    mat, g = scene.material, scene.geometry
    if mat.bulk_friction_deg is None:
        return None
    phi_w = mat.bulk_wall_friction_deg if mat.bulk_wall_friction_deg is not None else mat.wall_friction_deg
    try:
        check = box_holds_cyclic_wedge(g.length_m, g.height_m, mat.bulk_friction_deg, phi_w,
                                       stroke_m=scene.bulldozer.amplitude_m)
    except InvalidParameter:  # angles at the edge of the theory's domain: no wedge to place
        return None
    if check.holds is not False:
        return None
    return (f"warning: the Coulomb wedge at beta_cyclic = {check.beta_deg:.1f} deg (alpha = {check.alpha_deg:.1f} deg, "
            f"phi = {mat.bulk_friction_deg:g}, phi_w = {phi_w:g} deg) reaches the far wall: [geometry] length_m = "
            f"{g.length_m:g} m, {check.length_needed_m:.3g} m needed for h0 = {g.height_m:g} m and the stroke")
