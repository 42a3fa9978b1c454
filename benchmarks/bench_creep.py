"""FE creep test (Figure 6 of Chen et al. 2025) on a chosen mesh: accuracy, CG iterations, wall time.

    python benchmarks/bench_creep.py [--device cpu|cuda:0] [--mesh paper|coarse]
        [--temperatures -20 0 20 40] [--bottoms clamped frictionless] [--steps-per-decade 20]
        [--out benchmarks/results/creep_<mesh>_<device>.json]

For every temperature and bottom support: hexahedra, nodes, increments, the static solver
(``direct`` sparse LU on CPU, ``cg`` on CUDA: ``ExplicitSolver.solve_static(method="auto")``) and its
iterations (total and per increment; 1 per direct solve), wall time of the history (model build included; the kernel compile/load is a
separate warm-up, timed apart), max |J_FE/J_FM − 1| and |J_FE/J_Prony − 1| over 1-3000 s, and the
range of J_FE/J_Prony. Also the elastic clamping factor c = u_clamped/u_frictionless
(:func:`warptrack.creep.clamping_factor`), which by the correspondence principle is the part of the
gap that the clamped bottom causes at every time.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import warp as wp

sys.path.insert(0, str(Path(__file__).parent))
from harness import environment, write_json  # noqa: E402

from warptrack import creep  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--device", default="cuda:0" if wp.is_cuda_available() else "cpu")
    p.add_argument("--mesh", default="paper", choices=sorted(creep.MESH_PRESETS))
    p.add_argument("--temperatures", type=float, nargs="+", default=[-20.0, 0.0, 20.0, 40.0])
    p.add_argument("--bottoms", nargs="+", default=list(creep.BOTTOM_MODES), choices=creep.BOTTOM_MODES)
    p.add_argument("--steps-per-decade", type=int, default=creep.CREEP_STEPS_PER_DECADE)
    p.add_argument("--out", type=Path, default=None)
    args = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    dev = args.device

    t0 = time.perf_counter()  # warm-up: kernel compile/load and one tiny solve
    creep.run_creep(20.0, "coarse", "clamped", dev, times=[1.0])
    wp.synchronize_device(dev)
    warmup = time.perf_counter() - t0

    t0 = time.perf_counter()
    clamp = creep.clamping_factor(args.mesh, dev)
    clamp["wall_s"] = time.perf_counter() - t0
    runs = []
    for T in args.temperatures:
        for bottom in args.bottoms:
            r = creep.run_creep(T, args.mesh, bottom, dev, per_decade=args.steps_per_decade)
            wp.synchronize_device(dev)
            s = r.summary()
            s["cg_iterations_per_increment"] = r.cg_iterations.tolist()
            runs.append(s)
            print(f"T = {T:5.1f} C  {bottom:12s}  max|J_FE/J_FM - 1| = {100 * s['max_error_vs_fm']:.3f} %  "
                  f"max|J_FE/J_Prony - 1| = {100 * s['max_error_vs_prony']:.3f} %  "
                  f"{s['static_solver']} iterations {s['cg_iterations_total']}  {s['wall_time_s']:.1f} s", flush=True)
    payload = {
        "benchmark": "creep",
        **environment(dev),
        "mesh": args.mesh,
        "hex_count": creep.MESH_PRESETS[args.mesh].hex_count,
        "steps_per_decade": args.steps_per_decade,
        "warmup_s": warmup,
        "clamping_factor": clamp,
        "explanation": creep.CLAMPING_EXPLANATION,
        "runs": runs,
    }
    out = args.out or Path(__file__).parent / "results" / f"creep_{args.mesh}_{str(dev).replace(':', '')}.json"
    write_json(out, payload)
    return 0


if __name__ == "__main__":
    sys.exit(main())
