"""Block force assembly (``SolverConfig.force_assembly = "block"``, warptrack/assembly.py).

The plan is checked exactly on the host; the kernels against the gather assembly, which sums the
same element forces per node in another order, so the two agree within float32 summation-order
rounding. On the CPU a chunk is one element unless ``wp.config.enable_cpu_blocks`` is on; that
setting is global and changes every module's hash, so the multi-lane CPU check runs in a
subprocess (tests/_cpu_blocks_check.py)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import warp as wp

from warptrack.assembly import block_plan
from warptrack.builder import ModelBuilder
from warptrack.materials import Material
from warptrack.model import Control
from warptrack.solver import ExplicitSolver, SolverConfig

PRONY_7 = dict(prony_g=(0.06, 0.04, 0.06, 0.08, 0.11, 0.13, 0.12), prony_tau=(1e-2, 1e-1, 1, 10, 100, 1e3, 1e4))

ASSEMBLY_ATOL = 1e-5
"""Block against gather assembly, relative to the largest displacement [-]: each node's (at most 8)
element forces are summed in another grouping, so every step differs by float32 rounding
(~8 · 6e-8 of the force); over 200 steps of a stable linear oscillation such differences add up,
they do not grow, and 1e-5 bounds them with margin (the bound of the atomic/gather comparison in
tests/test_core.py)."""

ENERGY_RTOL = 1e-5
"""Element strain and hourglass energies, block against gather [-]: the same float32 rounding of
the displacements (ASSEMBLY_ATOL) enters the energies quadratically at most, relative to their
total; 1e-5 as above."""


def mixed_beam(device):
    """Six 3×2×2 blocks of 0.1 m cells joined along x (nodes merged), alternately 7-term Prony
    and elastic, the first block's end clamped: 72 elements in two groups whose element ids
    interleave and which share the nodes of the joints."""
    b = ModelBuilder()
    visco = b.add_material(Material(name="visco", density=1800.0, youngs_modulus=2.3e7, poisson=0.3, **PRONY_7))
    elastic = b.add_material(Material(name="elastic", density=2500.0, youngs_modulus=3.0e7, poisson=0.2))
    for i in range(6):
        b.add_block(f"b{i}", (0.3 * i, 0.0, 0.0), (0.3, 0.2, 0.2), (3, 2, 2), visco if i % 2 == 0 else elastic)
    b.fix(b.add_node_set("root", where=lambda x, y, z: x < 1e-9))
    return b.finalize(device)


def test_block_plan_sums_every_corner_once():
    """The plan is exact bookkeeping: partials of random corner forces, then each node's partials,
    give each node's sum of its corners (float64, to rounding); every corner is used once; a chunk's
    partials name distinct nodes; with 32-element chunks the partials are fewer than the corners."""
    model = mixed_beam("cpu")
    hexes = model.mesh.hexes
    groups = [ids.numpy() for _, ids in model.hex_groups]
    assert len(groups) == 2
    N, M = model.node_count, hexes.shape[0]
    rng = np.random.default_rng(1)
    corner_f = rng.normal(size=(M, 8, 3))
    expected = np.zeros((N, 3))
    np.add.at(expected, hexes.ravel(), corner_f.reshape(-1, 3))
    for block in (1, 7, 32, 128):
        plan = block_plan(hexes, groups, N, block)
        partial = np.zeros((plan.partial_count, 3))
        used = []
        for ids, chunks in zip(groups, plan.chunk_partial_start):
            assert chunks[-1] - chunks[0] == np.diff(chunks).sum()
            for c in range(len(chunks) - 1):
                nodes = plan.partial_node[chunks[c]:chunks[c + 1]]
                assert len(np.unique(nodes)) == len(nodes)
                for p in range(chunks[c], chunks[c + 1]):
                    for code in plan.partial_corner[plan.partial_corner_start[p]:plan.partial_corner_start[p + 1]]:
                        a, lane = divmod(int(code), block)
                        e = ids[c * block + lane]
                        assert hexes[e, a] == plan.partial_node[p]
                        partial[p] += corner_f[e, a]
                        used.append((e, a))
        assert len(used) == 8 * M and len(set(used)) == 8 * M
        node_sum = np.zeros((N, 3))
        for i in range(N):
            for k in range(plan.node_partial_start[i], plan.node_partial_start[i + 1]):
                assert plan.partial_node[plan.node_partial_slot[k]] == i
                node_sum[i] += partial[plan.node_partial_slot[k]]
        np.testing.assert_allclose(node_sum, expected, rtol=0, atol=1e-12)
        if block == 1:
            assert plan.partial_count == 8 * M
        if block >= 32:
            assert plan.partial_count < 4 * M


def test_block_plan_validates_block():
    with pytest.raises(ValueError, match="block = 0 is outside"):
        block_plan(np.zeros((1, 8), int), [np.zeros(1, int)], 1, 0)


def run_beam(device, assembly, block_dim=128, steps=100):
    """The mixed beam set vibrating (initial velocity −z, gravity), 2·``steps`` steps: final
    displacements [m], element energies [J] and Prony histories."""
    model = mixed_beam(device)
    solver = ExplicitSolver(model, SolverConfig(force_assembly=assembly, element_block_dim=block_dim))
    dt = solver.stable_dt()
    a, b = model.state(), model.state()
    a.node_v.fill_(wp.vec3(0.0, 0.0, -0.05))
    control = Control(gravity=(0.0, 0.0, -9.81))
    for _ in range(steps):
        solver.step(a, b, control, dt)
        solver.step(b, a, control, dt)
    return a.node_u.numpy(), a.hex_energy.numpy(), a.hex_prony.numpy(), solver


def compare_with_gather(u, energy, prony, ref):
    u_g, e_g, p_g = ref
    assert np.abs(u_g).max() > 1e-5  # the beam moved
    np.testing.assert_allclose(u, u_g, rtol=0, atol=ASSEMBLY_ATOL * np.abs(u_g).max())
    np.testing.assert_allclose(energy, e_g, rtol=0, atol=ENERGY_RTOL * np.abs(e_g).sum())
    np.testing.assert_allclose(prony, p_g, rtol=0, atol=ASSEMBLY_ATOL * np.abs(p_g).max())


def test_block_assembly_agrees_with_gather(device):
    """The block assembly integrates the same equations as the gather: the mixed Prony/elastic beam
    moves the same within float32 summation-order rounding (ASSEMBLY_ATOL), with the same element
    energies and Prony histories, for chunks that fill and chunks that do not (72 elements in
    two groups of 36: on CUDA chunks of 32 leave a tail of 4). The block run is bit-reproducible
    (fixed summation order, no atomics) on every device."""
    ref = run_beam(device, "gather")[:3]
    blocks = (32, 128) if device.startswith("cuda") else (128,)  # the CPU runs chunks of 1
    for block_dim in blocks:
        u, energy, prony, solver = run_beam(device, "block", block_dim)
        assert solver.block.block == (block_dim if device.startswith("cuda") else 1)
        assert solver.hex_force is None
        compare_with_gather(u, energy, prony, ref)
        again = run_beam(device, "block", block_dim)[0]
        np.testing.assert_array_equal(again, u)


def test_block_assembly_with_cpu_blocks():
    """With ``wp.config.enable_cpu_blocks`` the CPU runs the block kernel with 32 and 128 lanes
    per chunk (cooperative fibers): the shared-memory sums, the lanes past a group's end and the
    partial gather are exercised without a GPU, and must agree with the gather as above."""
    script = Path(__file__).with_name("_cpu_blocks_check.py")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["blocks"] == [32, 128]
    assert all(r < 4.0 for r in result["partials_per_element"])  # fewer than the 8 corners
    assert all(result["passed"]), result

