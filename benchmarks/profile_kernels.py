"""A few eager steps of the bench_step block, for a kernel profiler (Nsight Compute) to attach to.

    ncu --clock-control none -k regex:"eval_hex8|integrate" -s 4 -c 2 --set full \
        python benchmarks/profile_kernels.py --device cuda:0 --size 1000000 --material elastic

No timing here (the profiler replays each kernel); bench_step.py gives the times. The steps are
launched one by one, not from a graph, so that every kernel is a separate launch to profile.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import warp as wp

sys.path.insert(0, str(Path(__file__).parent))
from bench_step import build  # noqa: E402

from warptrack.model import Control  # noqa: E402
from warptrack.solver import ExplicitSolver, SolverConfig  # noqa: E402


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--device", default="cuda:0")
    p.add_argument("--size", type=int, default=1_000_000)
    p.add_argument("--material", default="elastic", choices=["elastic", "prony"])
    p.add_argument("--hourglass", default="stiffness")
    p.add_argument("--steps", type=int, default=6)
    args = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    model = build(args.size, args.material, args.device)
    solver = ExplicitSolver(model, SolverConfig(hourglass=args.hourglass))
    a, b = model.state(track_energy=False), model.state(track_energy=False)
    a.node_v.fill_(wp.vec3(0.0, 0.0, 1e-3))
    dt = solver.stable_dt()
    control = Control(gravity=(0.0, 0.0, -9.81))
    for _ in range(args.steps // 2):
        solver.step(a, b, control, dt)
        solver.step(b, a, control, dt)
    wp.synchronize_device(args.device)
    print(f"{args.material} {model.hex_count} elements, {args.steps} steps done", flush=True)


if __name__ == "__main__":
    main()
