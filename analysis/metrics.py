"""The JSON-ready metrics of one run's analysis: the numbers `embankment analyze --json` prints,
with the Coulomb prediction next to them and the warnings a reader needs.

Keys are listed in docs/analysis.md. NaN and infinities become None.
"""
from __future__ import annotations


import numpy as np

from .io.store import jsonable
from .physics import coulomb
from .physics.convection import HALVES, divergence_ratio, mean_speed
from .physics.coulomb import predict
from .physics.inertial import band_summary
from .physics.transient import steady_window
from .physics.stress import failure_plane_angle_deg


INERTIAL_DYNAMIC = 1e-2      # above: not quasi-static (flagged)
INERTIAL_WARN = 1e-3         # above: warned


def metrics(res, run, manifest, bin_size, window, layer, diffusion_info,
             rho_bulk, packing, thickness, wall_source, notes) -> dict:
    """The JSON-ready metrics of `res` (a `compute.Analysis`) of `run` (an `io.h5md.Run`);
    `packing` is the area fraction (first frame, last frame)."""
    k = res.frames_per_cycle
    derived = manifest.get("derived") or {}
    m = {
        "path": str(run.path),
        "n_grains": int(run.n_grains), "n_frames": int(run.n_frames),
        "n_cycles": res.n_cycles, "frames_per_cycle": k,
        "bin_size_m": bin_size,
        "mean_speed": mean_speed(res.field),
        "divergence_ratio": _ratio(res.field),
    }
    for half, f in (("push", res.push), ("pull", res.pull)):
        m[f"mean_speed_{half}"] = mean_speed(f) if f is not None else None

    m.update(diffusion_info)
    m["D_layer_m"] = layer
    if res.D is not None:
        row = res.D.loc["all"]
        m.update({name: float(row[name]) for name in ("D_xx", "D_xx_err", "D_zz", "D_zz_err")})
        m["D_regions"] = {r: {c: (int(res.D.loc[r, c]) if c == "n_grains" else
                                 float(res.D.loc[r, c]))
                              for c in ("D_xx", "D_xx_err", "D_zz", "D_zz_err", "n_grains")}
                          for r in res.D.index if r != "all"}
    else:
        m.update(D_xx=None, D_xx_err=None, D_zz=None, D_zz_err=None, D_regions={})

    surf = res.surface
    last_pulled = surf[surf["phase_rad"] == 0].iloc[-1]
    pushed = surf[np.isclose(surf["phase_rad"], np.pi)] if k % 2 == 0 else surf.iloc[:0]
    m.update({
        "beta_deg": float(last_pulled["beta_deg"]),
        "beta_err_deg": float(last_pulled["beta_err_deg"]),
        "beta_pushed_deg": float(pushed["beta_deg"].iloc[-1]) if len(pushed) else None,
        "beta_initial_deg": float(surf["beta_deg"].iloc[0]),
        "h0_m": float(last_pulled["h_wall_m"]),
        "h0_fit_m": float(last_pulled["h0_m"]),
        "h0_initial_m": float(surf["h_wall_m"].iloc[0]),
        "slope_window_m": list(window),
        "wall_position_from": wall_source,
    })
    if res.failure is not None:
        for half in HALVES:
            rows = res.failure[res.failure["half"] == half]
            m[f"alpha_{half}_deg"] = float(rows["alpha_deg"].iloc[-1]) if len(rows) else None
            # the same half cycle's plane from the localisation of the shear strain
            m[f"alpha_strain_{half}_deg"] = float(rows["alpha_strain_deg"].iloc[-1]) if len(rows) else None
    else:
        m["alpha_push_deg"] = m["alpha_pull_deg"] = None
        m["alpha_strain_push_deg"] = m["alpha_strain_pull_deg"] = None

    m.update({"bulk_density_kg_m3": rho_bulk, "packing_fraction": packing[0],
              "packing_fraction_last": packing[1], "thickness_m": thickness})
    # the packing table holds the first and the last frame among those it measured
    psi6 = res.packing["psi6_mean"]
    m.update(psi6_mean=float(psi6.iloc[-1]), psi6_mean_initial=float(psi6.iloc[0]),
             psi6_mean_max=float(psi6.max()))
    unit = None
    if res.force is not None:
        complete = res.force[res.force["complete"]]
        last = complete.iloc[-1] if len(complete) else res.force.iloc[-1]
        unit = float(last["force_unit_N"])
        m.update({
            "force_cycle": int(last.name),
            "P_max_N": float(last["P_max_N"]), "P_min_N": float(last["P_min_N"]),
            "P_pushed_N": float(last["P_pushed_N"]), "P_pulled_N": float(last["P_pulled_N"]),
            "P_max_rel": float(last["P_max_rel"]), "P_min_rel": float(last["P_min_rel"]),
            "force_unit_N": unit,
        })
    else:
        m.update({key: None for key in ("force_cycle", "P_max_N", "P_min_N", "P_pushed_N",
                                        "P_pulled_N", "P_max_rel", "P_min_rel", "force_unit_N")})

    m.update(_theory_metrics(res.theory, m["beta_deg"], unit))

    estimate = derived.get("inertial_number")
    overlap = manifest.get("max_overlap_rel")
    limit = manifest.get("max_overlap_limit_rel")  # the run's own bound on the overlap
    m["inertial_number_estimate"] = estimate
    m.update(band_summary(res.band_inertial, steady_window(res.n_cycles)))
    measured = m["inertial_number_band_median"]
    inertial = measured if measured is not None else estimate
    what = ("measured inertial number (median in the shear band)" if measured is not None
            else "estimated inertial number")
    m["max_overlap_rel"] = overlap
    m["quasi_static"] = None if inertial is None else bool(inertial <= INERTIAL_DYNAMIC)
    m["overlap_ok"] = None if overlap is None or limit is None else bool(overlap <= limit)
    if inertial is not None and inertial > INERTIAL_DYNAMIC:
        notes.append(f"{what} {inertial:.3g} > {INERTIAL_DYNAMIC:g}: the run is not "
                     "quasi-static (slow the wall: longer period_s or smaller amplitude_m); the "
                     "Coulomb theory does not apply")
    elif inertial is not None and inertial > INERTIAL_WARN:
        notes.append(f"{what} {inertial:.3g} > {INERTIAL_WARN:g}: between quasi-static "
                     "and dynamic; compare with the theory with care")
    if overlap is not None and limit is not None and overlap > limit:
        notes.append(f"largest grain overlap {100 * overlap:.2g}% of the diameter exceeds "
                     f"{100 * limit:g}%: grains too soft for this load")
    if (m.get("D_bias_estimate") or 0) > 0.1:
        notes.append(f"D is biased low by up to ~{100 * m['D_bias_estimate']:.0f}% (few samples "
                     "per cell of the mean-flow fit); run more cycles or grains")
    m.update(_stress_metrics(res.stress, k, res.wall_x, m.get("h0_m")))
    m["warnings"] = notes
    return jsonable(m)


STRESS_KEYS = ("stress_frames", "stress_cell_m", "stress_width_m", "wall_force_contacts_rel_error",
               "wall_force_contacts_frames", "overburden_rel_error", "overburden_bulk_rel_error",
               "overburden_rows", "stress_asymmetry_rest", "failure_fraction_pushed",
               "failure_fraction_pulled", "alpha_stress_pushed_deg", "alpha_stress_pulled_deg")


def _stress_metrics(stress, k, wall_x=None, h0_m=None) -> dict:
    """The checks of the coarse-grained stress (keys STRESS_KEYS, None without contacts):
    the bulldozer contacts' summed fx against P (largest relative error over the rated frames),
    sigma_zz against the weight above in the settled pile at frame 0 (largest relative error of
    a row; against g int rho dz and against rho_bulk g h), the asymmetry at rest, and the part of
    the pile (cells dense enough for phi_mob) at failure at the last pushed and pulled frames,
    and the angle of the plane through the wall's foot that fits the failure region's lower
    boundary within 2 h0 of the wall (`failure_plane_angle_deg`), beside the kinematic alpha."""
    out = {key: None for key in STRESS_KEYS}
    if stress is None:
        return out
    out.update(stress_frames=len(stress.frames), stress_cell_m=stress.cell_m,
               stress_width_m=stress.width_m, stress_asymmetry_rest=stress.asymmetry_rest)
    wf = stress.wall_force
    if wf is not None and wf["rated"].any():
        out["wall_force_contacts_rel_error"] = float(wf.loc[wf["rated"], "rel_error"].max())
        out["wall_force_contacts_frames"] = int(wf["rated"].sum())
    ob = stress.overburden
    if ob is not None and len(ob):
        out["overburden_rows"] = len(ob)
        out["overburden_rel_error"] = float((np.abs(ob["sigma_zz_Pa"] - ob["weight_Pa"]) / ob["weight_Pa"]).max())
        out["overburden_bulk_rel_error"] = float(
            (np.abs(ob["sigma_zz_Pa"] - ob["bulk_weight_Pa"]) / ob["bulk_weight_Pa"]).max())
    if stress.failure is not None:
        for name, phase in (("pushed", k // 2 if k % 2 == 0 else None), ("pulled", 0)):
            rows = [i for i, f in enumerate(stress.frames) if phase is not None and f % k == phase]
            if rows:
                valid = np.isfinite(stress.phi_mob[rows[-1]])
                if valid.any():
                    out[f"failure_fraction_{name}"] = float(stress.failure[rows[-1]][valid].mean())
                if wall_x is not None and h0_m:
                    frame = stress.frames[rows[-1]]
                    out[f"alpha_stress_{name}_deg"] = failure_plane_angle_deg(
                        stress.x, stress.z, stress.failure[rows[-1]], float(wall_x[frame]), 2 * h0_m)
    return out


def _ratio(fld):
    try:
        return divergence_ratio(fld)
    except (ValueError, ZeroDivisionError, FloatingPointError):
        return None


def _theory_metrics(theory, beta_deg, unit) -> dict:
    keys = ("beta_cyclic_deg", "alpha_cyclic_deg", "P_passive_cyclic_N", "P_active_cyclic_N",
            "P_passive_beta0_N", "P_active_beta0_N", "P_passive_at_beta_N", "P_active_at_beta_N",
            "alpha_passive_beta0_deg", "alpha_active_beta0_deg")
    out = {key: None for key in keys}
    out["theory"] = theory
    if theory is None or "error" in theory:
        return out

    def newtons(p):
        return None if p is None or unit is None else float(p) * unit

    out.update({
        "beta_cyclic_deg": theory["beta_cyclic_deg"],
        "alpha_cyclic_deg": theory["alpha_cyclic_deg"],
        "P_passive_cyclic_N": newtons(theory["P_passive_cyclic"]),
        "P_active_cyclic_N": newtons(theory["P_active_cyclic"]),
        "P_passive_beta0_N": newtons(theory["P_passive"]),
        "P_active_beta0_N": newtons(theory["P_active"]),
        "alpha_passive_beta0_deg": theory["alpha_passive_deg"],
        "alpha_active_beta0_deg": theory["alpha_active_deg"],
    })
    if beta_deg is not None and np.isfinite(beta_deg):
        try:
            at = predict(theory["phi_deg"], theory["phi_w_deg"], float(beta_deg))
            out["P_passive_at_beta_N"] = newtons(at["P_passive"])
            out["P_active_at_beta_N"] = newtons(at["P_active"])
        except coulomb.InputError:
            pass  # the measured slope is outside the theory's domain (|beta| >= phi)
    return out
