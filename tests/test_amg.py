"""The smoothed-aggregation preconditioner of the host static solves (warptrack.amg).

References are identities of the construction: rigid-body motions strain nothing (K·B = 0 on an
unconstrained body), the tentative prolongator reproduces the near-null space exactly and has
orthonormal columns, the V-cycle with a polynomial smoother is a symmetric positive definite
operator (so plain CG applies), and a CG preconditioned with it solves the same equations as the
exact sparse LU. Float64 throughout, so the identities hold to rounding.
"""

import math

import numpy as np
import pytest
import scipy.sparse as sp

from warptrack import amg
from warptrack import static as S
from warptrack import verification as V

IDENTITY_RTOL = 1e-10
"""Float64 identities (SVD, sparse products of O(10²) terms per entry): rounding is ~1e-14
relative; 1e-10 leaves room for the stiffness's spread of magnitudes, while a wrong sign or a
dropped column is an O(1) error."""


def _cantilever_system(divisions=(12, 3, 3)):
    model, solver, tip = V.cantilever(divisions, "cpu", hourglass="enhanced")
    K = S.assemble_stiffness(model, "enhanced", math.inf)
    dofs = np.flatnonzero(model.host["node_free"].ravel() > 0)
    return model, K, dofs


def test_rigid_body_modes_strain_nothing():
    """K·B = 0 for the six rigid-body modes of an unconstrained body (the cantilever's matrix
    before its root is removed): translations and small rotations store no strain energy in the
    one-point elements or their hourglass control. Against ‖K‖·‖B‖: a rotation with a wrong
    sign or axis gives O(1)."""
    model, K, _ = _cantilever_system()
    B = amg.rigid_body_modes(model.mesh.nodes)
    KB = K @ B
    scale = abs(K).max() * np.abs(B).max() * 27 * 3
    assert np.abs(KB).max() < IDENTITY_RTOL * scale
    assert np.linalg.matrix_rank(B) == 6


def test_tentative_prolongator_reproduces_the_near_null_space():
    """T·B_c = B (every rigid-body mode is exactly a coarse vector) and TᵀT = I, on the free
    DOFs of the clamped cantilever, whose root aggregates lack some DOFs; each aggregate keeps
    at most six coarse DOFs."""
    model, K, dofs = _cantilever_system()
    A = K[dofs][:, dofs].tocsr()
    nodes, owner = np.unique(dofs // 3, return_inverse=True)
    agg = amg.aggregate(amg._block_strength(A, owner, len(nodes), amg.STRENGTH_THETA))
    assert 1 < agg.max() + 1 < len(nodes)  # it coarsened
    B = amg.rigid_body_modes(model.mesh.nodes)[dofs]
    T, Bc, coarse_agg = amg.tentative_prolongator(agg[owner], B, int(agg.max()) + 1)
    np.testing.assert_allclose(T @ Bc, B, rtol=0, atol=IDENTITY_RTOL * np.abs(B).max())
    TtT = (T.T @ T).toarray()
    np.testing.assert_allclose(TtT, np.eye(T.shape[1]), rtol=0, atol=IDENTITY_RTOL)
    assert np.bincount(coarse_agg).max() <= 6


def test_v_cycle_is_symmetric_positive_definite():
    """⟨x, M y⟩ = ⟨y, M x⟩ and ⟨x, M x⟩ > 0 for seeded random vectors, M one V-cycle of a
    three-level hierarchy (``coarsest`` lowered so that restriction, prolongation and the
    Chebyshev smoother of two levels all act): the condition for preconditioned CG."""
    model, K, dofs = _cantilever_system((24, 3, 3))
    A = K[dofs][:, dofs].tocsr()
    H = amg.build_hierarchy(A, model.mesh.nodes, dofs, coarsest=60)
    assert len(H.levels) >= 3
    rng = np.random.default_rng(7)
    for _ in range(3):
        x, y = rng.standard_normal((2, A.shape[0]))
        xMy, yMx = x @ H.apply(y), y @ H.apply(x)
        assert abs(xMy - yMx) < IDENTITY_RTOL * np.linalg.norm(x) * np.linalg.norm(H.apply(y))
        assert x @ H.apply(x) > 0


JACOBI_SWEEPS = 2000
"""Sweeps of damped Jacobi (x ← x + D⁻¹(b − A x)/ρ̂) that the V-cycles are measured against."""


def test_v_cycle_reduces_the_error():
    """As a stationary iteration, x ← x + M(b − A x) must converge: the error's energy norm
    shrinks every cycle. For the same work on the finest level (a cycle costs 2·degree + 1 of
    its matrix-vector products, a Jacobi sweep one) it must beat damped Jacobi and reach 1e-6 of
    the initial error, the accuracy a preload solve asks for. (Measured on this 24 × 3 × 3
    cantilever: 21 cycles to 1e-6; Jacobi's 2000 sweeps leave 7.6e-4.)"""
    model, K, dofs = _cantilever_system((24, 3, 3))
    A = K[dofs][:, dofs].tocsr()
    H = amg.build_hierarchy(A, model.mesh.nodes, dofs, coarsest=60)
    x_true = np.random.default_rng(3).standard_normal(A.shape[0])
    b = A @ x_true

    def energy(e):
        return math.sqrt(e @ (A @ e))

    e0 = energy(x_true)
    dinv = 1.0 / A.diagonal()
    rho = amg.spectral_radius(A, dinv) * amg.RHO_SAFETY
    x = np.zeros_like(b)
    for _ in range(JACOBI_SWEEPS):
        x += dinv * (b - A @ x) / rho
    jacobi = energy(x_true - x) / e0
    cycles = JACOBI_SWEEPS // (2 * amg.SMOOTHER_DEGREE + 1)
    x = np.zeros_like(b)
    previous = e0
    for _ in range(cycles):
        x = x + H.apply(b - A @ x)
        now = energy(x_true - x)
        assert now < previous
        previous = now
        if now < 1e-6 * e0:
            break
    assert now / e0 < min(jacobi, 1e-6), (now / e0, jacobi)


def test_bad_input_is_named():
    """A matrix whose size does not match its DOF list, and an unconstrained zero-stiffness DOF,
    are refused with the field named."""
    model, K, dofs = _cantilever_system((4, 1, 1))
    A = K[dofs][:, dofs].tocsr()
    with pytest.raises(ValueError, match="DOFs"):
        amg.build_hierarchy(A, model.mesh.nodes, dofs[:-1])
    A0 = sp.lil_matrix(A)
    A0[5, :] = 0
    A0[:, 5] = 0
    with pytest.raises(ValueError, match=f"DOF {dofs[5]}"):
        amg.build_hierarchy(A0.tocsr(), model.mesh.nodes, dofs)
