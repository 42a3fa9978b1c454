"""Verification of the solver core (issue 2): each case compares with a closed-form reference.

The cases live in :mod:`warptrack.verification` (shared with ``warptrack verify``); their
docstrings name the reference and the module constants justify each tolerance. A test fails when
any checked result of its group fails; reported-only rows (tolerance NaN) are not counted.
"""

import math

import numpy as np
import pytest
import warp as wp

from warptrack import verification as V
from warptrack.builder import ModelBuilder
from warptrack.materials import Material
from warptrack.mesh import MeshError
from warptrack.model import Control
from warptrack.solver import ExplicitSolver, SolverConfig


def _check(results):
    checked = [r for r in results if not math.isnan(r.tolerance)]
    assert checked, "no checked results"
    bad = [f"{r.case}: {r.computed:.5g} vs {r.reference:.5g} (err {r.error:.3g} > tol {r.tolerance:.3g}) {r.note}"
           for r in checked if not r.passed]
    assert not bad, "\n".join(bad)


@pytest.mark.parametrize("group", ["patch", "bad_input", "oscillator", "prony", "bar_wave", "absorbing"])
def test_verification_group(group, device):
    _check(V.ALL_CASES[group](device))


def test_cantilever_static(device):
    _check(V.case_cantilever_static(device))


def test_cantilever_dynamic(device):
    _check(V.case_cantilever_dynamic(device))


def test_merge_ties_parts(device):
    """Two blocks meshed separately share their interface nodes after merging (tied), and a
    compressed two-block column then behaves as one: the top displacement of a uniaxial-strain
    column under σ equals σ L/(λ+2μ) (closed form; float32 CG to 1e-7 relative)."""
    b = ModelBuilder()
    m = b.add_material(Material(name="a", density=2000.0, youngs_modulus=1e8, poisson=0.3))
    b.add_block("lower", (0, 0, 0), (1, 1, 1), (1, 1, 2), m)
    b.add_block("upper", (0, 0, 1), (1, 1, 1), (1, 1, 2), m)
    mesh = b.mesh
    assert mesh.node_count == 2 * 2 * 5  # 20 nodes: the 4 interface nodes are shared
    b.fix("all", dofs=(0, 1))
    b.fix(b.add_node_set("bottom", where=lambda x, y, z: z < 1e-9))
    b.add_load(b.add_node_set("top", where=lambda x, y, z: z > 2 - 1e-9), (0, 0, -1e4))
    model = b.finalize(device)
    solver = ExplicitSolver(model)
    s0, s1 = model.state(), model.state()
    solver.solve_static(s0, s1, Control(), tol=1e-8)
    mat = model.materials[0]
    # one element across: equal nodal loads on the 4 top nodes are the consistent load
    top = model.mesh.node_set("top")
    w = -s1.node_u.numpy()[top, 2].mean()
    expected = 1e4 / 1.0 * 2.0 / (mat.lame_lambda + 2 * mat.shear_modulus)
    np.testing.assert_allclose(w, expected, rtol=1e-4)


def test_symmetry_plane_and_unknown_set():
    b = ModelBuilder()
    b.add_material(Material(density=1.0, youngs_modulus=1.0, poisson=0.2))
    b.add_block("a", (0, 0, 0), (1, 1, 1), (2, 2, 2), 0)
    ids = b.add_symmetry_plane(1, 0.0)
    assert len(ids) == 9
    with pytest.raises(MeshError, match="no nodes on the symmetry plane"):
        b.add_symmetry_plane(1, -5.0)
    with pytest.raises(MeshError, match="does not exist"):
        b.fix("missing")


def test_step_is_graph_capturable(device):
    """On CUDA, a loop of steps captured into a graph gives the same state as direct launches
    (same kernels in the same order: identical up to the float32 atomics' summation order, which
    varies run to run on a GPU; 1e-5 of the largest displacement bounds that rounding)."""
    if not device.startswith("cuda"):
        pytest.skip("CUDA graph capture needs a CUDA device")
    model, _, tip = V.cantilever((20, 2, 2), device)
    solver = ExplicitSolver(model)
    dt = solver.stable_dt()
    a, b = model.state(), model.state()
    a.node_v.fill_(wp.vec3(0.0, 0.0, 0.1))
    c, d = model.state(), model.state()
    c.assign(a)
    with wp.ScopedCapture(device=device) as cap:
        for _ in range(10):
            solver.step(a, b, Control(), dt)
            solver.step(b, a, Control(), dt)
    for _ in range(5):
        wp.capture_launch(cap.graph)
    for _ in range(50):
        solver.step(c, d, Control(), dt)
        solver.step(d, c, Control(), dt)
    ua, uc = a.node_u.numpy(), c.node_u.numpy()
    np.testing.assert_allclose(ua, uc, rtol=0, atol=1e-5 * np.abs(uc).max())


def test_cpu_and_cuda_agree():
    """CPU and CUDA give the same static cantilever within float32 rounding (CG to 1e-7: 1e-5)."""
    if not wp.is_cuda_available():
        pytest.skip("no CUDA device")
    out = []
    for dev in ("cpu", "cuda:0"):
        model, solver, tip = V.cantilever((20, 2, 2), dev)
        out.append(V.static_tip_deflection(model, solver, tip)[0])
    np.testing.assert_allclose(out[1], out[0], rtol=1e-5)
