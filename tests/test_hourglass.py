"""Assumed-strain ("enhanced") hourglass control of the one-point hexahedron.

Layers: host identities of the precomputed stiffness (closed form on a box, frame indifference,
Jacobi diagonal), kernel identities (patch test, rigid-body motion, energy = ½ u·K u), then the
issue-3 verification: steel cantilever static deflection and first bending frequency on coarse,
refined and distorted meshes, and a ν = 0.45 block in pure bending (volumetric locking). The
references and the case tolerances live in :mod:`warptrack.verify_hourglass` (their reasons are in
its docstring); the stiffness form's numbers for the same cases are printed, not asserted.
"""

from __future__ import annotations

import math

import numpy as np
import warp as wp
import pytest
import scipy.linalg as sl

from warptrack import hourglass as hg
from warptrack import verify_hourglass as vh
from warptrack.builder import ModelBuilder
from warptrack.materials import Material
from warptrack.mesh import hex_geometry, structured_block
from warptrack.model import Control
from warptrack.solver import ExplicitSolver, SolverConfig

HOST_RTOL = 1e-10
"""Host float64 identities (closed forms, rotations, diagonals): a few hundred flops of condition
~1e3 (aspect ratios up to 5), so ~1e-13 expected; 1e-10 leaves margin."""

KERNEL_RTOL = 2e-5
"""Device float32 kernel vs host float64: ε_float32 ≈ 6e-8 times sums of ~100 terms of mixed sign
(energies of random fields, cancellation ≈ 10×): ~1e-5 worst case."""

PATCH_ATOL = 1e-5
"""Patch/rigid-body tests: hourglass energy and interior nodal forces relative to the element's
strain energy and the largest nodal force; exact zero in exact arithmetic, float32 rounding of
q = Σ γ u (8 terms of size |u|, cancelling to 0) leaves ~1e-6."""

STEEL = vh.STEEL


def _lame(nu, E=210e9):
    return E * nu / ((1 + nu) * (1 - 2 * nu)), E / (2 * (1 + nu))


def _box(size, origin=(0.0, 0.0, 0.0)):
    nodes, hexes = structured_block(origin, size, (1, 1, 1))
    return nodes, hexes


# -- host: the precomputed stiffness ---------------------------------------------------------------

@pytest.mark.parametrize("nu", [0.0, 0.3, 0.45, 0.499])
def test_box_bending_stiffness_closed_form(nu):
    """On a box of half-lengths (a, b, c), the hourglass mode u_x = ξη (q_0x = 8) is a bending mode.

    Closed forms (Belytschko & Bindeman 1993 for the box): with the other hourglass coordinates held
    at zero the assumed strain gives plane-stress bending, E_hg = ½ (V/3) E/(1−ν²) / a²; with them free
    (the element can contract anticlastically), exactly the beam value ½ (V/3) E / a². Neither grows
    without bound as ν → ½: no volumetric locking.
    """
    E = 210e9
    lam, mu = _lame(nu, E)
    size = np.array([0.1, 0.06, 0.02])
    nodes, hexes = _box(size)
    geo = hex_geometry(nodes, hexes)
    K = hg.enhanced_hourglass_matrix(nodes, hexes, geo.volume, np.array([lam]), np.array([mu]))[0]
    a = 0.5 * size[0]
    V = geo.volume[0]
    q = 8.0
    np.testing.assert_allclose(0.5 * q * K[0, 0] * q, 0.5 * V / 3 * E / (1 - nu**2) / a**2, rtol=HOST_RTOL)
    rest = np.arange(1, 12)
    k_cond = K[0, 0] - K[0, rest] @ np.linalg.solve(K[np.ix_(rest, rest)], K[rest, 0])
    np.testing.assert_allclose(0.5 * q * k_cond * q, 0.5 * V / 3 * E / a**2, rtol=HOST_RTOL)


def test_stiffness_is_spd_and_frame_indifferent():
    """K is symmetric positive definite (all 12 hourglass modes resisted), and the nodal hourglass
    stiffness of a rotated, distorted element is the rotated one: Γᵀ K Γ(R x) = T (Γᵀ K Γ)(x) Tᵀ."""
    rng = np.random.default_rng(7)
    lam, mu = _lame(0.3)
    nodes, hexes = _box((0.08, 0.05, 0.03))
    nodes = nodes + rng.uniform(-0.004, 0.004, nodes.shape)
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    R *= np.sign(np.linalg.det(R))
    mats = []
    for x in (nodes, nodes @ R.T + np.array([1.0, -2.0, 0.5])):
        geo = hex_geometry(x, hexes)
        K = hg.enhanced_hourglass_matrix(x, hexes, geo.volume, np.array([lam]), np.array([mu]))
        np.testing.assert_allclose(K, np.transpose(K, (0, 2, 1)), rtol=0, atol=HOST_RTOL * np.abs(K).max())
        assert np.linalg.eigvalsh(K[0]).min() > 1e-3 * np.linalg.eigvalsh(K[0]).max()
        mats.append(hg.hourglass_node_matrix(geo.gamma, K)[0])
    T = np.kron(np.eye(8), R)
    np.testing.assert_allclose(mats[1], T @ mats[0] @ T.T, rtol=0, atol=HOST_RTOL * np.abs(mats[0]).max())


def test_jacobi_diagonal_and_compact_blocks():
    """The stored blocks rebuild K exactly, and the Jacobi diagonal is diag(Γᵀ K Γ)."""
    rng = np.random.default_rng(3)
    lam, mu = _lame(0.3)
    nodes, hexes = structured_block((0, 0, 0), (0.3, 0.1, 0.1), (3, 2, 2))
    nodes = nodes + rng.uniform(-0.005, 0.005, nodes.shape)
    geo = hex_geometry(nodes, hexes)
    M = len(hexes)
    blocks, diag = hg.enhanced_hourglass(nodes, hexes, geo.volume, geo.gamma, np.full(M, lam), np.full(M, mu))
    K = hg.enhanced_hourglass_matrix(nodes, hexes, geo.volume, np.full(M, lam), np.full(M, mu))
    np.testing.assert_allclose(hg.expand_blocks(blocks), K, rtol=0, atol=HOST_RTOL * np.abs(K).max())
    full = hg.hourglass_node_matrix(geo.gamma, K)
    np.testing.assert_allclose(diag.reshape(M, 24), np.diagonal(full, axis1=1, axis2=2), rtol=HOST_RTOL)


# -- kernel: patch test, rigid-body motion, energy ---------------------------------------------------

def _distorted_block(device, nu=0.3, seed=11):
    rng = np.random.default_rng(seed)
    nodes, hexes = structured_block((0, 0, 0), (0.3, 0.2, 0.1), (3, 2, 2))
    inner = np.all((nodes > 1e-9) & (nodes < np.array([0.3, 0.2, 0.1]) - 1e-9), axis=1)
    nodes[inner] += rng.uniform(-0.02, 0.02, (int(inner.sum()), 3))
    b = ModelBuilder()
    m = b.add_material(Material(name="m", density=7850.0, youngs_modulus=210e9, poisson=nu))
    b.add_hexes("block", nodes, hexes, m)
    return b.finalize(device), inner


def _kernel_forces(model, u):
    """Internal forces [N] (N, 3), per-element energies (strain, hourglass) [J] from one step."""
    solver = ExplicitSolver(model, SolverConfig(hourglass="enhanced", bulk_linear=0.0, bulk_quadratic=0.0))
    s0, s1 = model.state(), model.state()
    s0.node_u.assign(u.astype(np.float32))
    f = wp.zeros(model.node_count, dtype=wp.vec3, device=model.device)
    solver.eval_internal_forces(s0, s1, 1e-9, f)
    return f.numpy().astype(np.float64), s1.hex_energy.numpy().astype(np.float64)


def test_kernel_hourglass_signs_are_the_host_base_vectors():
    """The element kernel's compile-time ±1 table (kernels/hex8.py, row I = corner I) is the
    host's Flanagan–Belytschko base h_α (warptrack.mesh.HEX_HOURGLASS_BASE, [4, 8]) transposed,
    its pair form (HOURGLASS_PAIRS) rebuilds it, and the kernel's γ = h − y·b from the moments
    y_α = Σ_I h_αI x_I is orthogonal to every linear field on a distorted element (Σ_I γ_αI = 0
    and Σ_I γ_αI x_I = 0: Flanagan & Belytschko 1981), the property the patch test needs;
    exact in float64 up to rounding (HOST_RTOL of the element size)."""
    from warptrack.kernels.hex8 import HEX_HOURGLASS_SIGNS, HOURGLASS_PAIRS
    from warptrack.mesh import HEX_HOURGLASS_BASE

    h = np.array(HEX_HOURGLASS_SIGNS)
    np.testing.assert_array_equal(h, HEX_HOURGLASS_BASE.T)
    pairs = np.array(HOURGLASS_PAIRS, dtype=np.float64).reshape(8, 4)
    rebuilt = np.stack([pairs[:, 0], np.where(pairs[:, 1] > 0, pairs[:, 0], -pairs[:, 0]),
                        pairs[:, 2], np.where(pairs[:, 3] > 0, pairs[:, 2], -pairs[:, 2])], axis=1)
    np.testing.assert_array_equal(rebuilt, h)
    rng = np.random.default_rng(2)
    nodes, hexes = _box((0.3, 0.2, 0.1))
    x = nodes + rng.uniform(-0.02, 0.02, nodes.shape)
    geo = hex_geometry(x, hexes)
    assert np.abs(geo.hourglass_x).max() > 1e-3  # distorted: the moments are not zero
    gamma = HEX_HOURGLASS_BASE[None] - np.einsum("mai,mki->mak", geo.hourglass_x, geo.b)  # [M, 4, 8]
    np.testing.assert_allclose(gamma.sum(axis=2), 0.0, atol=HOST_RTOL)
    np.testing.assert_allclose(np.einsum("mak,mki->mai", gamma, x[hexes]), 0.0, atol=HOST_RTOL * 0.3)


def test_patch_test_and_rigid_body(device):
    """A linear displacement field (constant strain) on distorted elements: zero hourglass energy and
    zero force on every interior node; a small rigid rotation plus translation: zero everything."""
    model, inner = _distorted_block(device)
    x = model.mesh.nodes
    G = np.array([[1.0, 0.3, -0.2], [0.1, -0.5, 0.4], [0.2, 0.6, 0.8]]) * 1e-4
    f, energy = _kernel_forces(model, x @ G.T + np.array([1e-4, -2e-4, 3e-4]))
    assert energy[:, 1].max() <= PATCH_ATOL * energy[:, 0].max()
    assert np.abs(f[inner]).max() <= PATCH_ATOL * np.abs(f).max()
    w = np.array([2e-4, -1e-4, 3e-4])
    f, energy = _kernel_forces(model, np.cross(w, x) + np.array([1e-4, 2e-4, -1e-4]))
    scale = 0.5 * (2 * 210e9) * (np.abs(w).max()) ** 2 * model.geometry.volume.max()  # energy of a strain |w|
    assert np.abs(energy).max() <= PATCH_ATOL * scale


def test_energy_matches_forces_and_host(device):
    """For a random field u: the kernel's stored hourglass energy equals ½ qᵀ K q on the host, and the
    internal forces are the gradient of the stored energy: −u·f = 2 (E_strain + E_hg)."""
    model, _ = _distorted_block(device, nu=0.45)
    rng = np.random.default_rng(5)
    u = rng.normal(size=(model.node_count, 3)) * 1e-5
    f, energy = _kernel_forces(model, u)
    geo = model.geometry
    hexes = model.mesh.hexes
    mat = model.materials[0]
    M = len(hexes)
    K = hg.enhanced_hourglass_matrix(model.mesh.nodes, hexes, geo.volume, np.full(M, mat.lame_lambda),
                                     np.full(M, mat.shear_modulus))
    q = np.einsum("mak,mki->mai", geo.gamma, u[hexes]).reshape(M, 12)  # index 3α + i
    np.testing.assert_allclose(energy[:, 1], 0.5 * np.einsum("mp,mpq,mq->m", q, K, q), rtol=KERNEL_RTOL)
    np.testing.assert_allclose(-np.sum(u * f), 2 * energy.sum(), rtol=KERNEL_RTOL)


def test_stable_step_unchanged():
    """The physical hourglass stiffness does not lower the critical step: on the 20×2×2 cantilever
    the largest frequency of M⁻¹K (host, lumped mass) keeps 2/ω_max above the solver's stable Δt,
    and within 1 % of the element without any hourglass stiffness."""
    mat = Material(**STEEL)
    nodes, hexes = vh.cantilever_mesh((20, 2, 2))
    geo = hex_geometry(nodes, hexes)
    mass = np.zeros(len(nodes))
    np.add.at(mass, hexes, geo.shares * mat.density)
    s = 1.0 / np.sqrt(np.repeat(mass, 3))
    K = vh.assemble_stiffness(nodes, hexes, mat.lame_lambda, mat.shear_modulus, "enhanced").toarray()
    dt_crit = 2.0 / math.sqrt(sl.eigvalsh(s[:, None] * K * s[None, :]).max())
    K0 = vh.assemble_stiffness(nodes, hexes, mat.lame_lambda, mat.shear_modulus, "onepoint").toarray()
    dt_crit0 = 2.0 / math.sqrt(sl.eigvalsh(s[:, None] * K0 * s[None, :]).max())
    b = ModelBuilder()
    b.add_hexes("beam", nodes, hexes, b.add_material(mat))
    dt = ExplicitSolver(b.finalize("cpu"), SolverConfig(hourglass="enhanced")).stable_dt()
    assert dt < dt_crit
    assert dt_crit > 0.99 * dt_crit0


ENERGY_RTOL = 1e-3
"""Energy balance of an undamped (bar bulk viscosity, which is accounted) central-difference run:
the scheme conserves a shadow energy within O((ωΔt)²) of the true one, ≪ 1e-3 for the excited
bending modes (measured 2e-5); an unreported hourglass energy (≈ 25 % here) would be 250× larger."""


def test_energy_balance_free_vibration(device):
    """Released from the static shape, the stored energy ½ P δ moves between kinetic, strain and
    hourglass energy; the balance holds to ENERGY_RTOL and the hourglass share is substantial."""
    d, u, _ = vh.cantilever_deflection(device, (20, 2, 2))
    model, _ = vh._cantilever_model(device, (20, 2, 2), 0.0, 0, STEEL, load=False)
    solver = ExplicitSolver(model, SolverConfig(hourglass="enhanced"))
    dt = solver.stable_dt()
    a, b = model.state(), model.state()
    a.node_u.assign(u.astype(np.float32))
    shares = []
    for n in range(600):
        solver.step(a, b, Control(), dt)
        a, b = b, a
        if n % 150 == 0:
            e = solver.energies(a)
            np.testing.assert_allclose(e["balance"], 0.5 * vh.TIP_LOAD * d, rtol=ENERGY_RTOL)
            shares.append(e["hourglass"] / (e["strain"] + e["hourglass"]))
    assert shares[0] > 0.1


# -- issue-3 verification cases ------------------------------------------------------------------

def _check(result):
    assert result["passed"], result


def test_cantilever_static_coarse(device):
    """20×2×2: within 3 % of the converged 3-D tip deflection (TOL_COARSE)."""
    _check(vh.cantilever_static(device, (20, 2, 2)))


def test_cantilever_static_convergence(device):
    """10×1×1, 20×2×2, 40×4×4 all within 3 %, and the finest mesh closest to the 3-D value.

    (The 10×1×1 mesh happens to be slightly closer than 20×2×2: with one element through the depth
    it cannot resolve the stiffening of the clamped root face, which offsets its bending error.)"""
    r = [vh.cantilever_static(device, d) for d in [(10, 1, 1), (20, 2, 2), (40, 4, 4)]]
    for x in r:
        _check(x)
    assert abs(r[2]["error"]) < min(abs(r[0]["error"]), abs(r[1]["error"]))


def test_cantilever_frequency(device):
    """20×2×2 free vibration: first bending frequency within 3 % of 82.9 Hz (TOL_COARSE)."""
    _check(vh.cantilever_frequency(device, (20, 2, 2)))


def test_cantilever_distorted(device):
    """Distorted 20×2×2 (interior nodes moved by up to ±25 % of h, seeded): deflection and frequency
    within 5 % (TOL_DISTORTED)."""
    _check(vh.cantilever_static(device, (20, 2, 2), distortion=0.25))
    _check(vh.cantilever_frequency(device, (20, 2, 2), distortion=0.25))


def test_pure_bending_no_volumetric_locking(device):
    """ν = 0.45 CA-mortar-like beam under a tip couple: the exact 3-D deflection κL²/2 (TOL_PURE_BENDING)."""
    _check(vh.pure_bending(device, (20, 2, 2)))


def test_report_stiffness_form(device):
    """Report only: the Flanagan–Belytschko stiffness form (κ = 0.1) on the same cases."""
    if device != "cpu":
        pytest.skip("report once")
    rows = [
        vh.cantilever_static(device, (10, 1, 1), "stiffness"),
        vh.cantilever_static(device, (20, 2, 2), "stiffness"),
        vh.cantilever_static(device, (20, 2, 2), "stiffness", distortion=0.25),
        vh.cantilever_frequency(device, (20, 2, 2), "stiffness"),
        vh.pure_bending(device, (20, 2, 2), "stiffness"),
    ]
    for r in rows:
        print(f"{r['case']:48s} computed {r['computed']:.5g} reference {r['reference']:.5g} error {r['error']:+.2%}")
        assert math.isfinite(r["computed"])
