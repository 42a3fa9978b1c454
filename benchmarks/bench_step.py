"""Time per explicit step and element-updates per second on structured meshes.

    python benchmarks/bench_step.py [--device cpu|cuda:0] [--sizes 10000 100000 1000000]
                                    [--materials elastic prony] [--cpu-threads 1 2]
                                    [--out benchmarks/results/step_<device>.json]

Compile (module load) time and model build time are reported apart from the run time. On CUDA the
step loop is captured as a graph. Bytes per step are counted for the element kernel's compulsory
traffic (element arrays read once, node displacement/velocity gathered once per node, forces
scattered once per node) and compared with the device's measured copy bandwidth. On the CPU,
``--cpu-threads`` gives one row per SolverConfig.cpu_threads (the step's force kernels and
integrator on that many host threads); the element kernel's own timing is always one launch from
one thread.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import warp as wp

sys.path.insert(0, str(Path(__file__).parent))
from harness import environment, time_steps, write_json  # noqa: E402

from warptrack.builder import ModelBuilder  # noqa: E402
from warptrack.materials import Material  # noqa: E402
from warptrack.model import Control  # noqa: E402
from warptrack.solver import ELEMENT_BLOCK_DIM, ExplicitSolver, SolverConfig, advance_time  # noqa: E402


def build(n_elements: int, material: str, device):
    n = max(1, round(n_elements ** (1 / 3)))
    nx, ny, nz = 4 * n, n, max(1, n // 4)
    while nx * ny * nz < 0.9 * n_elements:
        ny += 1
    b = ModelBuilder()
    prony = dict(prony_g=(0.06, 0.04, 0.06, 0.08, 0.11, 0.13, 0.12),
                 prony_tau=(1e-2, 1e-1, 1, 10, 100, 1e3, 1e4)) if material == "prony" else {}
    b.add_material(Material(name=material, density=1800.0, youngs_modulus=2.3e7, poisson=0.45, **prony))
    b.add_block("block", (0, 0, 0), (nx * 0.1, ny * 0.1, nz * 0.1), (nx, ny, nz), 0)
    b.fix(b.add_node_set("bottom", where=lambda x, y, z: z < 1e-9))
    return b.finalize(device)


def copy_bandwidth(device, nbytes=1 << 28) -> float:
    """Measured device-to-device copy bandwidth [B/s] (read + write counted)."""
    a = wp.zeros(nbytes // 4, dtype=float, device=device)
    b = wp.zeros_like(a)
    wp.copy(b, a)
    wp.synchronize_device(device)
    reps = 10
    t0 = time.perf_counter()
    for _ in range(reps):
        wp.copy(b, a)
    wp.synchronize_device(device)
    return 2 * nbytes * reps / (time.perf_counter() - t0)


def element_bytes(model, assembly: str = "gather") -> int:
    """Compulsory bytes of one element-force pass: per element its 8 node ids and class id (36 B),
    its id from the group's list unless the group is consecutive (4 B), its Prony offset in a
    Prony group (4 B) and, with ``assembly="gather"``, its 8 corner forces written (96 B); per node
    u, its remainder and v read once (36 B); Prony histories read and written (2 × 24 B per used
    slot, :func:`prony_slots_used`); the per-class data (a few hundred classes) stays in cache
    and is not counted. With ``"atomic"`` the forces are added to the nodal buffer in the L2
    cache; that buffer's DRAM traffic is the integrator's (it reads and clears it)."""
    N = model.node_count
    corner = 96 if assembly == "gather" else 0
    total = N * 36 + prony_slots_used(model) * 24 * 2
    for prony, ids, first in model.hex_groups:
        total += ids.shape[0] * (36 + (4 if first < 0 else 0) + (4 if prony else 0) + corner)
    return total


def prony_slots_used(model) -> int:
    """History slots the element pass touches: 3 per Prony term of each element's material (the
    slot-major array has room for the largest term count; shorter materials leave slots unused)."""
    terms = np.array([len(m.prony_g) for m in model.materials], dtype=np.int64)
    return int(3 * terms[np.asarray(model.mesh.hex_material)].sum())


def step_bytes(model, solver, assembly: str = "gather") -> int:
    """Compulsory bytes of a whole step: the element pass, then the integrator: with
    ``assembly="gather"`` the corner forces (96 B per element) and the incidence: each node's K
    padded slots (4 B each, K = Model.node_hex_slots' first dimension) or, in the CSR layout,
    one slot per corner (32 B per element) and each node's range start (4 B); per node the mass
    (4 B), the constant force if the model has any (12 B; Model.node_f_const), u, its remainder
    and v read and written (72 B), and with
    the padded layout the free-mask byte (1 B) and each force buffer the model adds to
    (``solver.force_buffers_used()``) read and cleared (24 B each), with the CSR layout the
    free mask as 12 B and both buffers (48 B)."""
    M, N = model.hex_count, model.node_count
    incidence = 4 * (model.node_hex_slots.size + model.node_hex_start.size + model.node_hex_slot.size)
    gather = M * 96 + incidence if assembly == "gather" else 0
    if model.node_hex_slots.shape[0] > 0:
        per_node = 1 + 24 * sum(solver.force_buffers_used())
    else:
        per_node = 12 + 48
    f_const = 12 if model.node_f_const.shape[0] > 0 else 0
    return element_bytes(model, assembly) + gather + N * (4 + f_const + 72 + per_node)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--device", default="cpu")
    p.add_argument("--sizes", type=int, nargs="+", default=[10_000, 100_000, 1_000_000])
    p.add_argument("--materials", nargs="+", default=["elastic", "prony"])
    p.add_argument("--hourglass", default="stiffness")
    p.add_argument("--block-dims", type=int, nargs="+", default=[ELEMENT_BLOCK_DIM],
                   help="element kernel threads per block (SolverConfig.element_block_dim), one row each")
    p.add_argument("--assembly", nargs="+", default=["gather"], choices=["gather", "atomic"],
                   help="SolverConfig.force_assembly, one row each")
    p.add_argument("--cpu-threads", type=int, nargs="+", default=[1],
                   help="SolverConfig.cpu_threads (CPU device), one row each")
    p.add_argument("--programmatic", nargs="+", default=["on"], choices=["on", "off"],
                   help="SolverConfig.programmatic_launch (CUDA graphs on sm_90+), one row each")
    p.add_argument("--steps", type=int, default=0, help="steps per size (0: automatic)")
    p.add_argument("--out", default=None)
    args = p.parse_args(argv)
    wp.config.quiet = True
    wp.init()
    device = wp.get_device(args.device)
    env = environment(device)
    bw = copy_bandwidth(device) if device.is_cuda else None
    rows = []
    for material, size, block_dim, assembly, threads, pdl in [
            (m, s, b, a, t, g) for m in args.materials for s in args.sizes for b in args.block_dims
            for a in args.assembly for t in args.cpu_threads for g in args.programmatic]:
        t0 = time.perf_counter()
        model = build(size, material, device)
        t_build = time.perf_counter() - t0
        solver = ExplicitSolver(model, SolverConfig(hourglass=args.hourglass, element_block_dim=block_dim,
                                                   force_assembly=assembly, cpu_threads=threads,
                                                   programmatic_launch=pdl == "on"))
        a, b = model.state(track_energy=False), model.state(track_energy=False)
        a.node_v.fill_(wp.vec3(0.0, 0.0, 1e-3))
        dt = solver.stable_dt()
        control = Control(gravity=(0.0, 0.0, -9.81))
        t0 = time.perf_counter()
        solver.step(a, b, control, dt)  # first launch: module load/compile
        wp.synchronize_device(device)
        t_compile = time.perf_counter() - t0

        def pair():
            solver.step(a, b, control, dt)
            solver.step(b, a, control, dt)

        steps = args.steps or (200 if device.is_cuda else max(4, int(2e7 / model.hex_count)))
        timing = time_steps(pair, device, steps, prepare=solver.prepare_graph)

        def element_pair():
            solver.eval_internal_forces(a, b, dt, solver.node_f, solver.hex_force)
            solver.eval_internal_forces(b, a, dt, solver.node_f, solver.hex_force)

        kernel = time_steps(element_pair, device, steps, prepare=solver.prepare_graph)

        def floor_pair():  # as many launches as a step has, each a single thread: the launch floor
            for _ in range(launches_per_step):
                advance_time(model, a, dt, b)
                advance_time(model, b, dt, a)

        launches_per_step = 1 + len(model.hex_groups)  # the element groups and the integrator
        floor = time_steps(floor_pair, device, steps, prepare=solver.prepare_graph)
        ups = model.hex_count / (timing["ms_per_step"] * 1e-3)
        row = {
            "material": material, "hourglass": args.hourglass, "element_block_dim": block_dim,
            "force_assembly": assembly, "cpu_threads": solver.cpu_threads_used,
            "programmatic_launch": solver.programmatic_launch_used,
            "elements": model.hex_count,
            "nodes": model.node_count, "dt_s": dt, "build_s": t_build, "compile_and_first_step_s": t_compile,
            **timing, "element_updates_per_s": ups,
            "finite": bool(np.isfinite(a.node_u.numpy()).all()),
        }
        nbytes = element_bytes(model, assembly)
        sbytes = step_bytes(model, solver, assembly)
        row["element_kernel_ms"] = kernel["ms_per_step"]
        row["launch_floor_ms"] = floor["ms_per_step"]  # a step's launch count of one-thread kernels
        row["launches_per_step"] = launches_per_step
        row["programmatic_edges"] = {"step": timing["programmatic"], "element_kernel": kernel["programmatic"],
                                     "launch_floor": floor["programmatic"]}
        row["element_kernel_updates_per_s"] = model.hex_count / (kernel["ms_per_step"] * 1e-3)
        row["element_bytes"] = nbytes
        row["step_bytes"] = sbytes
        row["element_bandwidth_B_per_s"] = nbytes / (kernel["ms_per_step"] * 1e-3)
        row["step_bandwidth_B_per_s"] = sbytes / (timing["ms_per_step"] * 1e-3)
        if bw:
            row["copy_bandwidth_B_per_s"] = bw
            row["element_bandwidth_fraction"] = row["element_bandwidth_B_per_s"] / bw
            row["step_bandwidth_fraction"] = row["step_bandwidth_B_per_s"] / bw
        rows.append(row)
        print(f"{material:8} {model.hex_count:>9} elements  block {block_dim:4d} {assembly:6} threads {threads} pdl {pdl:3}  step {1e3 * timing['ms_per_step']:.1f} us  "
              f"{ups:.3g} el-updates/s | element kernel {1e3 * kernel['ms_per_step']:.1f} us "
              f"{row['element_kernel_updates_per_s']:.3g}/s | floor {1e3 * floor['ms_per_step']:.1f} us", flush=True)
    out = args.out or f"benchmarks/results/step_{str(device).replace(':', '')}.json"
    write_json(out, {"benchmark": "bench_step", **env, "results": rows})


if __name__ == "__main__":
    main()
