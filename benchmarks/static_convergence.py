"""Static mesh convergence of the track's response to wheel loads, direction by direction.

    python benchmarks/static_convergence.py [--slabs 5] [--variants coarse paper fine ...]
                                            [--out docs/static_convergence_cpu.json]

Why: the dynamic runs' rail and slab displacements do not converge monotonically from coarse to
paper to fine (docs/mesh_convergence_11slabs_cpu.json), while the CA mortar stress and the
fastener force do. A dynamic run mixes mesh error with the moving load's dynamics, so this script
takes the dynamics out: the same track (half model, same boundaries) under static wheel loads, on
each preset, and on the paper preset refined along one group of directions at a time, so that
the change paper -> fine can be split into the parts that cause it.

Load cases (each solved exactly, sparse LU of the host-assembled operator, ``warptrack.static``):
``wheel``, one static wheel load over the paper's probe (4th fastener of the middle slab);
``bogie``, a bogie's two wheel loads (2·half_wheelbase apart), one over the probe. The wheel load is the
paper vehicle's static load on one rail [N]. The CA mortar's Prony series acts with the factor of
one increment ``--prony-dt`` [s] (default 0.03 s, the time a bogie at 300 km/h takes to pass its
own wheelbase): the modulus the moving load sees.

Reported per variant and load case: the vertical displacement at the probe of the rail top, the
slab top, the base top [mm]; the CA mortar's vertical stress in the probe element [kPa]
(compression positive); the probe fastener's vertical force [kN].

Variants: ``coarse``, ``paper``, ``fine`` (the presets) and ``paper+X`` where X is one of
``rail`` (rail cells along x and over the web doubled), ``slabz`` (slab, CA, base cells through
the thickness doubled), ``track_y`` (lateral cells of slab/base/joint patch/boss halved),
``x`` (track cells per fastener doubled: slab, base and subgrade along x), ``subgrade``
(subgrade cells through each layer doubled and its lateral size halved). Each changes the paper
preset exactly as the fine preset does for that group; all groups together are the fine preset.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from harness import git_commit  # noqa: E402

#: the fields of each group of directions: counts are multiplied, sizes divided by the factor
GROUPS = {
    "rail": ("rail_cells_per_fastener", "rail_web_cells"),
    "slabz": ("slab_cells_z", "ca_cells_z", "base_cells_z"),
    "track_y": ("slab_dy", "base_dy", "patch_y_cells", "boss_radial_cells", "notch_radial_cells"),
    "x": ("track_cells_per_fastener",),
    "subgrade": ("subgrade_dy", "surface_cells_z", "bottom_cells_z", "body_cells_z"),
}


def preset_for(variant: str):
    """The :class:`MeshPreset` of a variant name: a preset, or ``BASE+GROUP[k][+GROUP[k]...]``,
    the preset BASE with GROUP's counts multiplied and sizes divided by k (default 2)."""
    import re

    from warptrack.track.mesh import PRESETS

    base, *groups = variant.split("+")
    if base not in PRESETS:
        raise SystemExit(f"variant {variant!r}: unknown preset {base!r}; presets are {sorted(PRESETS)}")
    p = PRESETS[base]
    changes = {}
    for g in groups:
        m = re.fullmatch(r"([a-z_]+?)(\d*)", g)
        name, k = m.group(1), int(m.group(2) or 2)
        if name not in GROUPS:
            raise SystemExit(f"variant {variant!r}: unknown group {name!r}; groups are {sorted(GROUPS)}")
        for f in GROUPS[name]:
            v = getattr(p, f)
            changes[f] = v * k if isinstance(v, int) else v / k
    return dataclasses.replace(p, name=variant, **changes) if changes else p


def solve_variant(variant: str, slabs: int, prony_dt: float, temperature_C: float) -> dict:
    import warp as wp

    from warptrack.coupling import RailTopLine, _scatter_line_load
    from warptrack.static import assemble_stiffness, prony_factor, solve_direct
    from warptrack.track.geometry import TrackGeometry
    from warptrack.track.materials import track_materials
    from warptrack.track.model import TrackOptions, build_track_model
    from warptrack.track.probes import paper_probe
    from warptrack.vehicle import PAPER_VEHICLE, static_wheel_loads

    wp.config.quiet = True
    t0 = time.perf_counter()
    geom = TrackGeometry(slab_count=slabs)
    opts = TrackOptions(half_model=True)
    model, info = build_track_model(geom, track_materials(temperature_C), preset_for(variant), "cpu", opts)
    probe = paper_probe(model, info, slab=(slabs + 1) // 2, fastener=4)
    rail = RailTopLine(x=np.asarray(info.rails[0].x, float), node=np.asarray(info.rails[0].nodes))
    N = model.node_count
    wheel = float(np.max(static_wheel_loads(PAPER_VEHICLE)))
    b = PAPER_VEHICLE.half_wheelbase
    cases = {"wheel": [probe.x], "bogie": [probe.x, probe.x + 2 * b]}
    rhs = np.zeros((3 * N, len(cases)))
    for j, xs in enumerate(cases.values()):
        loads = np.zeros((N, 3))
        for x in xs:
            _scatter_line_load(loads, rail, x, (0.0, 0.0, -wheel))
        rhs[:, j] = loads.ravel()
    t1 = time.perf_counter()
    K = assemble_stiffness(model, "enhanced", prony_dt)
    free = model.host["node_free"].ravel() > 0
    U = solve_direct(K, rhs, free).reshape(N, 3, len(cases))
    t2 = time.perf_counter()

    # CA mortar vertical stress of the probe element: one-point B·u with the increment's moduli
    mesh = model.mesh
    e = probe.ca_element
    m = model.materials[mesh.hex_material[e]]
    fac = prony_factor(model, prony_dt)[mesh.hex_material[e]]
    kb = (m.lame_lambda + 2 * m.shear_modulus / 3) * fac[0]
    mu = m.shear_modulus * fac[1]
    bgrad = model.geometry.b[e]  # [8, 3] mean gradients [1/m]
    con = model.host["connectors"]
    rail_nodes = info.node_sets["rail"]
    x0 = mesh.nodes[rail_nodes]
    section = rail_nodes[(np.abs(x0[:, 0] - probe.x) < 1e-6) & (x0[:, 1] > 0)]
    out = {"elements": int(model.hex_count), "nodes": int(N), "dofs": int(free.sum()),
           "build_s": t1 - t0, "solve_s": t2 - t1, "cases": {}}
    for j, name in enumerate(cases):
        u = U[:, :, j]
        grad = u[mesh.hexes[e]].T @ bgrad  # du_i/dx_j [3, 3]
        eps = 0.5 * (grad + grad.T)
        tr = np.trace(eps)
        szz = kb * tr + 2 * mu * (eps[2, 2] - tr / 3)
        f_fast = 0.0
        for c in np.atleast_1d(probe.vertical_connectors):
            a, bn, k, _ = con[int(c)]
            f_fast += k * (u[int(a), 2] - (u[int(bn), 2] if bn >= 0 else 0.0))
        out["cases"][name] = {
            "rail_displacement_mm": -1e3 * u[probe.rail_top_node, 2],
            "rail_foot_displacement_mm": -1e3 * u[probe.rail_foot_node, 2],
            "rail_section_displacement_mm": -1e3 * float(np.mean(u[section, 2])),
            "slab_displacement_mm": -1e3 * u[probe.slab_top_node, 2],
            "base_displacement_mm": -1e3 * u[probe.base_top_node, 2],
            "ca_mortar_stress_kPa": -1e-3 * szz,
            "fastener_force_kN": 1e-3 * abs(f_fast),
        }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--slabs", type=int, default=5)
    ap.add_argument("--variants", nargs="+", default=["coarse", "paper", "fine"] +
                    [f"paper+{g}" for g in GROUPS])
    ap.add_argument("--prony-dt", type=float, default=0.03, help="Prony increment [s]")
    ap.add_argument("--temperature-c", type=float, default=20.0)
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    for v in a.variants:
        preset_for(v)  # fail early on a bad name
    rec = {"benchmark": "static_convergence", "git_commit": git_commit(), "slabs": a.slabs,
           "prony_dt_s": a.prony_dt, "temperature_C": a.temperature_c, "device": "cpu", "variants": {}}
    for v in a.variants:
        r = solve_variant(v, a.slabs, a.prony_dt, a.temperature_c)
        rec["variants"][v] = r
        c = r["cases"]
        print(f"{v:22s} {r['elements']:7d} hex  solve {r['solve_s']:6.1f} s  " + "  ".join(
            f"{k}: " + " ".join(f"{q.split('_')[0]} {val:.6g}" for q, val in c[k].items()) for k in c), flush=True)
        if a.out:
            a.out.parent.mkdir(parents=True, exist_ok=True)
            a.out.write_text(json.dumps(rec, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
