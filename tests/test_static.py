"""The host-assembled stiffness (direct static solves) is the kernels' operator.

Reference: the element kernel itself — K·u must equal the kernel's internal force −f(u) for a
random field u, for each hourglass form and for a Prony material at a finite and an infinite
increment (same linear operator; float32 kernel arithmetic against float64 assembly: 1e-5 of the
largest force, ~100 float32 roundings). And the direct and CG solves agree to the CG tolerance.
"""

import math
import re

import numpy as np
import pytest
import warp as wp

from warptrack import check_warp_version
from warptrack import static as S
from warptrack import verification as V
from warptrack.builder import ModelBuilder
from warptrack.materials import Material
from warptrack.model import Control
from warptrack.solver import ExplicitSolver, SolverConfig, cg_graph_option, eval_hex8_forces

FLOAT32_OPERATOR_TOL = 1e-5
#: CG is stopped at a relative residual of 1e-8 in float32: the solutions agree to ~1e-5
CG_AGREEMENT_TOL = 1e-4


def _kernel_force(solver, u, dt):
    model = solver.model
    a, b = model.state(track_energy=False), model.state(track_energy=False)
    a.node_u.assign(u)
    f = wp.zeros(model.node_count, dtype=wp.vec3, device=model.device)
    mode = solver.hourglass_mode
    eval_hex8_forces(model, mode, solver.hourglass_coefficients(False), a.node_u, a.node_u, a.hex_prony,
                     solver._empty_vec3d, dt, 1.0, 0.0, 0.0, 0, b.hex_prony, solver._empty_vec2,
                     solver._empty_vec3d, solver._empty_vec6, f)
    return f.numpy().astype(np.float64)


@pytest.mark.parametrize("hourglass", ["stiffness", "enhanced"])
@pytest.mark.parametrize("dt", [math.inf, 0.05])
def test_assembled_stiffness_is_the_kernel_operator(device, hourglass, dt):
    b = ModelBuilder()
    b.add_material(Material(name="visco", density=1800.0, youngs_modulus=2e7, poisson=0.45,
                            prony_g=(0.2, 0.3), prony_tau=(0.01, 1.0)))
    b.add_material(Material(name="dev", density=1800.0, youngs_modulus=3e7, poisson=0.3,
                            prony_g=(0.4,), prony_tau=(0.1,), relax="deviatoric"))
    b.add_block("a", (0, 0, 0), (0.3, 0.2, 0.1), (3, 2, 1), 0)
    b.add_block("b", (0, 0, 0.1), (0.3, 0.2, 0.1), (3, 2, 1), 1)
    b.add_connector(0, -1, stiffness=1e6, axis=2)
    b.add_absorbing_plane(2, 0.0, spring_normal=1e8, spring_tangential=5e7)
    model = b.finalize(device)
    solver = ExplicitSolver(model, SolverConfig(hourglass=hourglass))
    rng = np.random.default_rng(3)
    u = rng.normal(size=(model.node_count, 3)) * 1e-5
    K = S.assemble_stiffness(model, hourglass, dt)
    f = _kernel_force(solver, u, dt)
    # the kernel call above covers elements only; add the springs' forces from the host matrix
    # of springs alone to compare the element part exactly
    Ku = K @ u.ravel()
    K_el = S.assemble_stiffness(_without_springs(model), hourglass, dt)
    np.testing.assert_allclose(K_el @ u.ravel(), -f.ravel(), rtol=0,
                               atol=FLOAT32_OPERATOR_TOL * np.abs(f).max())
    assert np.abs(Ku - K_el @ u.ravel()).max() > 0  # springs contribute


@pytest.mark.parametrize("hourglass", ["stiffness", "enhanced"])
@pytest.mark.parametrize("dt", [math.inf, 0.05])
def test_assembled_stiffness_is_the_kernel_operator_on_distorted_elements(device, hourglass, dt):
    """As above on distorted hexahedra, where the hourglass moments y_α = Σ h_αI x_I are not zero
    (on a box they all vanish): the kernel forms γ_αI = h_αI − y_α·b_I from them, the host
    assembly (warptrack.static) uses the γ of warptrack.mesh.hex_geometry, so this compares the two
    forms of q_α and of the corner forces. Two layers: a Prony material with full relaxation
    (lower, history of the hourglass resultants at finite dt) and one with deviatoric relaxation.
    At finite dt the increments pass through the kernel's rate path (q̇_α from the velocity
    gradient and the same moments).
    Tolerance as above (float32 kernel against float64 assembly)."""
    rng = np.random.default_rng(8)
    model = V.distorted_layers(device, [
        Material(name="visco", density=1800.0, youngs_modulus=2e7, poisson=0.45, prony_g=(0.2, 0.3),
                 prony_tau=(0.01, 1.0)),
        Material(name="dev", density=1800.0, youngs_modulus=3e7, poisson=0.3, prony_g=(0.4,),
                 prony_tau=(0.1,), relax="deviatoric")], seed=8)
    assert np.abs(model.geometry.hourglass_x).max() > 1e-3  # distorted: the moments are not zero
    solver = ExplicitSolver(model, SolverConfig(hourglass=hourglass))
    u = rng.normal(size=(model.node_count, 3)) * 1e-5
    f = _kernel_force(solver, u, dt)
    K = S.assemble_stiffness(model, hourglass, dt)
    np.testing.assert_allclose(K @ u.ravel(), -f.ravel(), rtol=0, atol=FLOAT32_OPERATOR_TOL * np.abs(f).max())


def _without_springs(model):
    class View:
        pass

    v = View()
    v.__dict__.update(model.__dict__)
    v.host = dict(model.host, connectors=np.zeros((0, 4)), connector_axis=np.zeros(0, int),
                  face_nodes=np.zeros((0, 4), int))
    return v


@pytest.mark.filterwarnings("error::DeprecationWarning")
def test_direct_and_cg_agree(device):
    """Static cantilever: the direct solve and the matrix-free CG give the same tip deflection.
    A deprecation warning from ``warp.optim.linear.cg`` is an error here: under Warp 1.20 the
    call's old graph keyword warned (it goes in Warp 1.24), and a removed keyword would break
    every device preload."""
    model, solver, tip = V.cantilever((20, 2, 2), device)
    s0, s1 = model.state(), model.state()
    solver.solve_static(s0, s1, Control(), method="direct")
    w_direct = s1.node_u.numpy()[tip, 2].mean()
    solver.solve_static(s0, s1, Control(), method="cg", tol=1e-8)
    w_cg = s1.node_u.numpy()[tip, 2].mean()
    np.testing.assert_allclose(w_direct, w_cg, rtol=CG_AGREEMENT_TOL)


def test_cg_graph_keyword_follows_the_warp_signature():
    """``cg_graph_option`` names the graph keyword the given CG takes: ``use_graph`` (Warp 1.20
    on) where it exists, ``use_cuda_graph`` (Warp 1.19) otherwise, and for the installed Warp one
    that ``warp.optim.linear.cg`` accepts."""
    import inspect

    import warp.optim.linear as wpl

    def cg_1_19(A, b, x, tol=None, use_cuda_graph=True):
        return None

    def cg_1_20(A, b, x, tol=None, use_graph=None, *, use_cuda_graph=None):
        return None

    assert cg_graph_option(cg_1_19, True) == {"use_cuda_graph": True}
    assert cg_graph_option(cg_1_20, False) == {"use_graph": False}
    (name,) = cg_graph_option(wpl.cg, True)
    assert name in inspect.signature(wpl.cg).parameters


@pytest.mark.parametrize("version, ok", [("1.19.0", True), ("1.20.1", True), ("2.0.0.dev3", True),
                                         ("1.18.0", False), ("1.12.0", False), ("0.15.1", False),
                                         ("unknown", False)])
def test_warp_version_floor(version, ok):
    """Warp older than ``MIN_WARP_VERSION`` (1.19: under 1.12 the device CG returned a zero
    displacement on the cantilever above, benchmarks/NOTES.md §31) or an unreadable version is
    refused with the version found and the one needed; 1.19 and later pass."""
    if ok:
        check_warp_version(version)
    else:
        with pytest.raises(ImportError, match=r"warp-lang >= 1\.19, found warp '" + re.escape(version)):
            check_warp_version(version)


AMG_REFINEMENT_GAIN = 3.0
"""Least reduction of the true residual that the refinement of the AMG host CG must bring [-].
On this cantilever it measured 6.1× (0.448 → 0.074 N, against the device CG's refined 0.057 N):
less than the device CG's 41× because the host CG's float64 vector algebra leaves only the
float32 displacement write's rounding to correct. 3 leaves a factor 2."""


def test_auto_on_a_large_cpu_model_is_the_amg_host_cg(monkeypatch):
    """``solve_static(method="auto")`` on a CPU model above ``DIRECT_MAX_DOFS`` (the threshold
    lowered so that the cantilever is above it) takes the AMG-preconditioned host CG at dt = inf,
    not Warp's CG (slow on CPUs), into a fresh state: the direct solve's tip deflection to the CG
    tolerance (CG_AGREEMENT_TOL: the host CG stops at a relative residual of 1e-8, float32
    operator). Like the device CG it is refined: its reported residual is the true one, and
    without the refinement (``CG_REFINEMENTS = 0``) it ends ≥ AMG_REFINEMENT_GAIN times higher.
    A finite increment still takes the device CG, and "amg" there is refused."""
    from warptrack import solver as solver_mod

    model, solver, tip = V.cantilever((20, 2, 2), "cpu")
    s0 = model.state()
    direct_out = model.state()
    solver.solve_static(s0, direct_out, Control(), method="direct")
    w_direct = direct_out.node_u.numpy()[tip, 2].mean()
    monkeypatch.setattr(solver_mod, "DIRECT_MAX_DOFS", 3 * model.node_count - 1)
    amg_out = model.state()
    refined = solver.solve_static(s0, amg_out, Control(), tol=1e-8)
    assert refined["method"] == "amg" and refined["refinements"] >= 1
    assert refined["cg_residual"] <= refined["tolerance"]
    np.testing.assert_allclose(amg_out.node_u.numpy()[tip, 2].mean(), w_direct, rtol=CG_AGREEMENT_TOL)
    monkeypatch.setattr(solver_mod, "CG_REFINEMENTS", 0)
    plain = solver.solve_static(s0, model.state(), Control(), tol=1e-8)
    assert plain["refinements"] == 0
    assert refined["residual"] * AMG_REFINEMENT_GAIN <= plain["residual"]
    finite = solver.solve_static(s0, model.state(), Control(), dt=0.05, tol=1e-8)
    assert finite["method"] == "cg"
    with pytest.raises(ValueError, match="dt = inf"):
        solver.solve_static(s0, model.state(), Control(), dt=0.05, method="amg")


REFINEMENT_GAIN = 10.0
"""Least reduction of the true residual that the mixed-precision refinement must bring [-]. On
this cantilever it measured 41× (2.49 → 0.061 N); the floor is the float32 force evaluation's
rounding, which an unrefined float32 CG solution sits far above. 10 leaves a factor 4."""


def test_cg_refinement_reduces_the_true_residual(device, monkeypatch):
    """``solve_static(method="cg")`` at dt = inf refines the float32 CG solution in mixed
    precision (``ExplicitSolver._refine_cg``). Its reported residual is the true one of the
    float64 solution; with the refinement switched off (``CG_REFINEMENTS = 0``) the same solve
    must end ≥ REFINEMENT_GAIN times higher, while the CG's own residual met the tolerance in
    both."""
    import warptrack.solver as solver_mod

    model, solver, tip = V.cantilever((20, 2, 2), device)
    s0, s1 = model.state(), model.state()
    refined = solver.solve_static(s0, s1, Control(), method="cg", tol=1e-7)
    monkeypatch.setattr(solver_mod, "CG_REFINEMENTS", 0)
    plain = solver.solve_static(s0, s1, Control(), method="cg", tol=1e-7)
    assert refined["refinements"] >= 1 and plain["refinements"] == 0
    assert refined["cg_residual"] <= refined["tolerance"] and plain["cg_residual"] <= plain["tolerance"]
    assert refined["residual"] * REFINEMENT_GAIN <= plain["residual"]
