"""Static response of the track to wheel loads: the quasi-static part of Table 8, without dynamics.

A track engineer's first check of a track model is its static deflection under a wheel or a bogie
(the "track stiffness"); a modeller's first check of a mesh is that this deflection converges as
the mesh is refined. :func:`static_wheel_response` builds the track model, puts static vertical
wheel loads on the rail-top line at given positions, solves K u = f exactly (sparse LU of the
host-assembled operator of :mod:`warptrack.static`, the kernels' own stiffness) and reads the
paper's probe quantities. ``benchmarks/static_convergence.py`` runs it over mesh variants
(:func:`warptrack.track.mesh.refine_preset`).

The CA mortar's Prony series acts with the factor of one increment ``prony_dt`` [s] (the time
scale of the load: 0.03 s is a bogie passing its own wheelbase at 300 km/h); ``inf`` is the fully
relaxed modulus.
"""

from __future__ import annotations

import math
import time

import numpy as np

#: outputs of :func:`static_wheel_response`, per load case
RESPONSE_KEYS = ("rail_displacement_mm", "rail_head_displacement_mm", "slab_displacement_mm",
                 "slab_bottom_displacement_mm", "base_displacement_mm", "ca_mortar_stress_kPa",
                 "ca_mortar_element_stress_kPa", "fastener_force_kN", "fastener_total_force_kN")


def static_wheel_response(preset="paper", *, slabs: int = 5, load_cases: dict | None = None,
                          wheel_load: float | None = None, prony_dt: float = 0.03,
                          temperature_C: float | None = None, hourglass: str = "enhanced", geometry=None,
                          options=None, materials=None, profile: bool = False) -> dict:
    """Static response at the paper's probe (4th fastener of the middle slab) of the half model.

    Args:
        preset: mesh preset (name or :class:`MeshPreset`).
        slabs: slab count [-] (odd, >= 3: the probe slab is the middle one) when ``geometry`` is None.
        load_cases: name -> wheel positions relative to the probe [m] (each a static vertical wheel
            load). Default ``wheel`` (one wheel over the probe) and ``bogie`` (a bogie's two wheels,
            one over the probe, the other one wheelbase further).
        wheel_load: load per wheel [N]; default the paper vehicle's static wheel load on one rail.
        prony_dt: Prony increment [s] (> 0; ``math.inf`` fully relaxed).
        temperature_C: CA mortar temperature [°C] of the default materials (None: 20 °C); giving it
            together with ``materials`` is an error (the materials carry their own).
        hourglass: the solver's hourglass control (``enhanced``, the runs' default, or ``stiffness``).
        geometry, options: :class:`TrackGeometry`, :class:`TrackOptions` (default half model).
        materials: :class:`TrackMaterials` (default :func:`track_materials` at ``temperature_C``);
            not together with ``temperature_C``.
        profile: also return, per load case, ``ca_mortar_profile``: the one-point σ_zz [kPa]
            (compression positive) of every CA mortar element in the slice across the track
            through the probe element (centroid x inside the probe element's x range), with the
            centroids' ``y_m`` and ``z_m`` [m], sorted by z then y: the lateral stress profile
            under the probe fastener.

    Returns:
        {"elements", "nodes", "dofs", "build_s", "solve_s", "cases": {name: {key: value}}} with the
        keys of :data:`RESPONSE_KEYS` (downward displacement and compressive stress positive):
        rail foot, rail-top node, slab top (at the fastener's centre), slab bottom and
        base top displacement [mm] on the probe's vertical line, the CA mortar's vertical stress at
        the probe's mid-depth point (recovered, :func:`~warptrack.track.probes.point_stress_weights`)
        and in the probe element (its centroid value) [kPa], the probe fastener's vertical force and the sum over all fasteners [kN] (equal to the applied load: the rail's ends are
        held along x only, so the fasteners carry all of it).
    """
    from ..coupling import RailTopLine, scatter_line_load
    from ..springs import spring_matrix
    from ..static import assemble_stiffness, prony_factor, solve_direct
    from ..vehicle import PAPER_VEHICLE, static_wheel_loads
    from .geometry import TrackGeometry
    from .materials import track_materials
    from .model import TrackOptions, build_track_model
    from .probes import paper_probe

    if geometry is None:
        if not (isinstance(slabs, int) and slabs >= 3 and slabs % 2 == 1):
            raise ValueError(f"static_wheel_response: slabs = {slabs!r} must be an odd integer >= 3")
        geometry = TrackGeometry(slab_count=slabs)
    if not (prony_dt > 0):
        raise ValueError(f"static_wheel_response: prony_dt = {prony_dt!r} is outside (0, inf] s")
    if load_cases is None:
        load_cases = {"wheel": [0.0], "bogie": [0.0, 2.0 * PAPER_VEHICLE.half_wheelbase]}
    if wheel_load is None:
        wheel_load = float(np.max(static_wheel_loads(PAPER_VEHICLE)))
    if not (math.isfinite(wheel_load) and wheel_load > 0):
        raise ValueError(f"static_wheel_response: wheel_load = {wheel_load!r} is outside (0, inf) N")
    if materials is not None and temperature_C is not None:
        raise ValueError("static_wheel_response: give temperature_C or materials, not both (the materials "
                         "carry their CA mortar's temperature)")
    t0 = time.perf_counter()
    options = options or TrackOptions(half_model=True)
    if materials is None:
        materials = track_materials(20.0 if temperature_C is None else temperature_C)
    model, info = build_track_model(geometry, materials, preset, "cpu", options)
    probe = paper_probe(model, info, slab=(geometry.slab_count + 1) // 2, fastener=4)
    rail = RailTopLine(x=np.asarray(info.rails[-1].x, float), node=np.asarray(info.rails[-1].nodes))
    N = model.node_count
    rhs = np.zeros((3 * N, len(load_cases)))
    for j, offsets in enumerate(load_cases.values()):
        loads = np.zeros((N, 3))
        for dx in offsets:
            scatter_line_load(loads, rail, probe.x + float(dx), (0.0, 0.0, -wheel_load))
        rhs[:, j] = loads.ravel()
    t1 = time.perf_counter()
    K = assemble_stiffness(model, hourglass, prony_dt)
    free = model.host["node_free"].ravel() > 0
    U = solve_direct(K, rhs, free).reshape(N, 3, len(load_cases))
    t2 = time.perf_counter()

    mesh = model.mesh
    e = probe.ca_element
    mat = int(mesh.hex_material[e])
    m = model.materials[mat]
    fac = prony_factor(model, prony_dt)[mat]
    bulk = (m.lame_lambda + 2.0 * m.shear_modulus / 3.0) * fac[0]
    mu = m.shear_modulus * fac[1]
    if np.any(mesh.hex_material[probe.ca_point_elements] != mat):
        raise ValueError("static_wheel_response: the CA mortar probe's elements are not all of one material")

    def szz(u, elements) -> np.ndarray:
        """One-point σ_zz of CA mortar ``elements`` [Pa] (all of one material, the CA mortar's)."""
        grad = np.einsum("eai,eaj->eij", u[mesh.hexes[elements]], model.geometry.b[elements])  # du_i/dx_j
        eps = 0.5 * (grad + np.swapaxes(grad, 1, 2))
        tr = np.trace(eps, axis1=1, axis2=2)
        return bulk * tr + 2.0 * mu * (eps[:, 2, 2] - tr / 3.0)

    con = model.host["connectors"]
    springs = model.host["springs"]
    G = spring_matrix(springs, N)
    vertical = np.asarray(info.fastener_connectors)[..., 2].ravel()
    vertical_springs = np.asarray(info.fastener_springs)[:, 2:3].ravel()

    def spring_force(u, ids, spring_ids=()) -> float:
        """Σ k (u_a − u_b)_z over the connectors ``ids`` (b = −1: ground) plus Σ k_s (G u)_s over
        the multi-point springs ``spring_ids`` [N]."""
        ids = np.atleast_1d(ids).astype(np.int64)
        a, b = con[ids, 0].astype(np.int64), con[ids, 1].astype(np.int64)
        f = float(np.sum(con[ids, 2] * (u[a, 2] - np.where(b >= 0, u[np.maximum(b, 0), 2], 0.0))))
        s = np.atleast_1d(spring_ids).astype(np.int64)
        return f + float(np.sum(springs["stiffness"][s] * (G[s] @ u.ravel())))

    out = {"elements": int(model.hex_count), "nodes": int(N), "dofs": int(free.sum()),
           "build_s": t1 - t0, "solve_s": t2 - t1, "wheel_load_N": wheel_load, "cases": {}}
    for j, name in enumerate(load_cases):
        u = U[:, :, j]
        point_szz = float(probe.ca_point_weights @ szz(u, probe.ca_point_elements))
        out["cases"][name] = {
            "rail_displacement_mm": float(-1e3 * u[probe.rail_foot_node, 2]),
            "rail_head_displacement_mm": float(-1e3 * u[probe.rail_top_node, 2]),
            "slab_displacement_mm": float(-1e3 * u[probe.slab_top_node, 2]),
            "slab_bottom_displacement_mm": float(-1e3 * u[probe.ca_top_node, 2]),
            "base_displacement_mm": float(-1e3 * u[probe.base_top_node, 2]),
            "ca_mortar_stress_kPa": -1e-3 * point_szz,
            "ca_mortar_element_stress_kPa": -1e-3 * float(szz(u, [e])[0]),
            "fastener_force_kN": 1e-3 * abs(spring_force(u, probe.vertical_connectors, probe.vertical_springs)),
            "fastener_total_force_kN": 1e-3 * abs(spring_force(u, vertical, vertical_springs)),
        }
        if profile:
            out["cases"][name]["ca_mortar_profile"] = _ca_profile(mesh, e, lambda els: -1e-3 * szz(u, els))
    return out


def _ca_profile(mesh, probe_element: int, stress_kPa) -> dict:
    """The CA mortar elements whose centroid x lies in ``probe_element``'s x range, sorted by
    (z, y) of the centroid: ``y_m``, ``z_m`` [m] and ``stress_kPa(elements)`` [kPa]."""
    ca = np.asarray(mesh.hex_set("ca_mortar"), dtype=np.int64)
    c = mesh.nodes[mesh.hexes[ca]].mean(axis=1)  # centroids
    px = mesh.nodes[mesh.hexes[probe_element]][:, 0]
    inside = (c[:, 0] >= px.min()) & (c[:, 0] <= px.max())
    sel, cs = ca[inside], c[inside]
    order = np.lexsort((cs[:, 1], cs[:, 2]))
    sel, cs = sel[order], cs[order]
    return {"y_m": cs[:, 1].tolist(), "z_m": cs[:, 2].tolist(), "stress_kPa": np.asarray(stress_kPa(sel)).tolist()}


#: a cell of a CA mortar profile overshoots when it exceeds both lateral neighbours by this
#: fraction of the probe-point stress [-]: the smooth profiles (CA mortar ν = 0.30) have no cell
#: above both neighbours (largest excess −2.7 % on coarse+track_z), the overshooting ones +10 to +24 %
OVERSHOOT_FRACTION = 0.02


def profile_excess(profile: dict) -> list[dict]:
    """Each interior cell of a ``ca_mortar_profile`` (``y_m``, ``z_m``, ``stress_kPa``; sorted by
    z then y) against its two lateral neighbours in its own layer: ``z_m``, ``y_m``,
    ``stress_kPa``, ``neighbours_y_m`` and ``excess_kPa`` = its stress minus the larger
    neighbour's [kPa] (positive: above both)."""
    out = []
    z = [round(v, 9) for v in profile["z_m"]]
    for layer in sorted(set(z)):
        idx = [i for i, v in enumerate(z) if v == layer]
        s = [profile["stress_kPa"][i] for i in idx]
        y = [profile["y_m"][i] for i in idx]
        for j in range(1, len(idx) - 1):
            out.append({"z_m": layer, "y_m": y[j], "stress_kPa": s[j], "neighbours_y_m": [y[j - 1], y[j + 1]],
                        "excess_kPa": s[j] - max(s[j - 1], s[j + 1])})
    return out
