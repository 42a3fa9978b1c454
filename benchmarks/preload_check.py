"""How well does the gravity preload put the track at rest? (issue 9: GPU results equal CPU results)

For one case, the preload (track self-weight, then the standing vehicle's static wheel loads) is
solved twice on the chosen device:

- ``cg``: ``ExplicitSolver.solve_static``'s Jacobi-preconditioned CG (``warp.optim.linear``,
  float32 vectors on the device; what a CUDA run uses);
- ``direct``: the same operator assembled on the host, sparse LU (exact; memory-hungry);
- ``host``: :func:`warptrack.coupling.host_static_solve`, the same CG with float64 vector algebra
  on the host and the operator on the device's kernels (what a CPU run uses for small models
  without Prony materials);
- ``amg``: the host CG preconditioned by one smoothed-aggregation V-cycle (``warptrack.amg``; what
  a CPU run uses from ``coupling.AMG_MIN_DOFS`` DOFs when the direct LU is not taken).

Each method's wall time is reported (``preload_s``; for ``amg`` the hierarchy's build apart,
``amg_setup_s``, as the solver builds it once and every solve of the preload reuses it) with the
iterations of every static solve.

Each preloaded state is released for ``--steps`` explicit steps with the vehicle standing
(speed 0). A state in equilibrium stays at rest, so the largest CA mortar node speed and the
kinetic energy after release measure the preload's leftover imbalance. JSON out.

    python benchmarks/preload_check.py --device cuda:0 --preset coarse --width full
    python benchmarks/preload_check.py --device cpu --preset fine --width half --slabs 5 \
        --methods host amg --steps 0
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from harness import environment, write_json  # noqa: E402

from warptrack.case import Case  # noqa: E402
from warptrack.scenario import build_scenario  # noqa: E402


def release(sc, state, steps: int) -> dict:
    """``steps`` explicit steps from ``state`` with the vehicle at rest: the CA mortar nodes'
    largest speed [m/s] and the track's kinetic energy against its strain energy [-]."""
    model, solver = sc.model, sc.solver
    a, b = model.state(), model.state()
    a.assign(state)
    ca_nodes = np.unique(model.mesh.hexes[model.mesh.hex_set("ca_mortar")])
    v_max = 0.0
    for i in range(steps):
        solver.step(a, b, sc.control, sc.dt)
        a, b = b, a
        if (i + 1) % max(1, steps // 20) == 0:
            v = a.node_v.numpy()[ca_nodes]
            v_max = max(v_max, float(np.abs(v[:, 2]).max()))
    e = solver.energies(a)
    return {"ca_mortar_max_speed_m_s": v_max, "kinetic_J": e["kinetic"], "strain_J": e["strain"],
            "kinetic_to_strain": e["kinetic"] / max(e["strain"], 1e-300)}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cpu")
    p.add_argument("--preset", default="coarse", choices=["coarse", "paper", "fine"])
    p.add_argument("--width", default="full", choices=["half", "full"])
    p.add_argument("--slabs", type=int, default=21)
    p.add_argument("--steps", type=int, default=2000, help="explicit steps after release (0: none)")
    p.add_argument("--methods", nargs="+", default=["cg", "host"], choices=["cg", "host", "amg", "direct"])
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    case = Case(preset=args.preset, model_width=args.width, device=args.device, slabs=args.slabs)
    sc = build_scenario(case)
    rows = {}
    states = {}
    for method in args.methods:
        st = sc.model.state()
        setup = {}
        if method == "amg":
            t0 = time.perf_counter()
            hierarchy, _ = sc.solver.amg_hierarchy()
            setup = {"amg_setup_s": time.perf_counter() - t0, "amg_level_dofs": hierarchy.sizes,
                     "amg_operator_complexity": hierarchy.operator_complexity}
        t0 = time.perf_counter()
        info = sc.vehicle.preload(sc.solver, st, sc.control, static_method=method)
        wall = time.perf_counter() - t0
        states[method] = st.displacement()
        rows[method] = {
            "preload_s": wall, **setup,
            "solves": [{k: (float(v) if isinstance(v, (int, float)) else v) for k, v in s.items()}
                       for s in info["solves"]],
            "iterations_total": int(sum(s.get("iterations", 0) for s in info["solves"])),
            "wheel_loads_kN": [float(x) / 1e3 for x in np.atleast_1d(info["loads"])],
            **(release(sc, st, args.steps) if args.steps > 0 else {}),
        }
        print(method, rows[method], flush=True)
    ref = states[args.methods[-1]]
    rows["max_displacement_m"] = float(np.abs(ref).max())
    for m, u in states.items():  # against the last method
        rows[f"max_displacement_difference_{m}_m"] = float(np.abs(u - ref).max())
    env = environment(wp.get_device(args.device))
    out = args.out or f"benchmarks/results/preload_{args.preset}_{args.width}_{args.device.replace(':', '')}.json"
    write_json(out, {"benchmark": "preload_check", **env, "preset": args.preset, "width": args.width,
                     "slabs": args.slabs, "elements": sc.model.mesh.hex_count,
                     "dofs": 3 * sc.model.node_count, "steps": args.steps, "dt_s": sc.dt, "results": rows})


if __name__ == "__main__":
    main()
