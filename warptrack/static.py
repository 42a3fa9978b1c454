"""Host (scipy) assembly of the same linear stiffness the kernels apply, for direct static solves.

The explicit kernels define the operator; this module builds its sparse matrix so that a static
or quasi-static increment on a model of moderate size (up to a few 10⁵ DOFs) is solved exactly by
a sparse factorisation instead of many CG iterations (CG on a model that mixes steel rails, soft
CA mortar, soil and springs converges slowly). The matrix is the kernel's exactly: one-point
element stiffness V BᵀCB scaled by the Prony factor of the increment, the active hourglass
stiffness (FB stiffness form or the assumed-strain blocks), connector springs, multi-point springs
(Gᵀ diag(k) G) and absorbing-face springs. Tests check K·u against the kernels' forces.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from .springs import spring_count, spring_stiffness_matrix


def prony_factor(model, dt: float) -> np.ndarray:
    """Per-material factor c = 1 − Σ g_i (1 − a_i), a_i = (τ_i/Δt)(1 − e^(−Δt/τ_i)) [-]
    (1 for elastic materials; 1 − Σg for dt = inf). Deviatoric-only relaxation gets a
    per-material (volumetric, deviatoric) pair."""
    out = []
    for m in model.materials:
        if not m.prony_g:
            out.append((1.0, 1.0))
            continue
        if math.isinf(dt):
            a = np.zeros(len(m.prony_g))
        else:
            x = dt / np.asarray(m.prony_tau)
            a = np.where(x < 1e-3, 1 - x / 2 + x * x / 6, -np.expm1(-x) / np.maximum(x, 1e-300))
        c = 1.0 - float(np.sum(np.asarray(m.prony_g) * (1 - a)))
        out.append((1.0, c) if m.relax == "deviatoric" else (c, c))
    return np.array(out)


def assemble_stiffness(model, hourglass: str = "stiffness", dt: float = math.inf) -> sp.csr_matrix:
    """Sparse stiffness K [N/m] of shape (3N, 3N), DOF index 3·node + axis."""
    geo = model.geometry
    mesh = model.mesh
    mats = model.materials
    mat_of = mesh.hex_material
    M = mesh.hex_count
    lam = np.array([m.lame_lambda for m in mats])
    mu = np.array([m.shear_modulus for m in mats])
    fac = prony_factor(model, dt)
    b = geo.b  # [M, 8, 3], already / V
    V = geo.volume
    # ε:C:ε split into volumetric and deviatoric parts so that a deviatoric-only factor applies
    # K_e[aI, bJ] = V [λ b_aI b_bJ + μ (δ_IJ b_a·b_b + b_aJ b_bI)] with λ = K − 2μ/3
    kb = lam + 2 * mu / 3
    k_vol = (kb * fac[:, 0])[mat_of]
    k_mu = (mu * fac[:, 1])[mat_of]
    bb = np.einsum("mai,mbi->mab", b, b)  # [M, 8, 8]
    # λ_eff = K_eff − 2μ_eff/3
    lam_eff = k_vol - 2 * k_mu / 3
    Ke = np.zeros((M, 8, 3, 8, 3))
    Ke += (V * lam_eff)[:, None, None, None, None] * np.einsum("mai,mbj->maibj", b, b)
    Ke += (V * k_mu)[:, None, None, None, None] * (
        np.einsum("mab,ij->maibj", bb, np.eye(3)) + np.einsum("maj,mbi->maibj", b, b))
    G = geo.gamma  # [M, 4, 8]
    # the hourglass resultants of a Prony material relax like its (deviatoric) stress
    hg_fac = fac[:, 1][mat_of]
    if hourglass in ("stiffness", "viscous"):
        k_hg = model.host["hex_hourglass_stiffness"] * (hg_fac if hourglass == "stiffness" else 1.0)
        Ke += k_hg[:, None, None, None, None] * np.einsum("mka,mkb,ij->maibj", G, G, np.eye(3))
    elif hourglass == "enhanced":
        blocks = model.host.get("hex_hourglass_enhanced")
        if blocks is None:
            raise ValueError("assemble_stiffness: the model carries no enhanced hourglass blocks")
        # slots 0..6 = K00, K11, K22, K01, K02, K12, K33 (kernels/hourglass.py)
        Kq = np.zeros((M, 4, 4, 3, 3))
        for s, (p, q) in enumerate([(0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2), (3, 3)]):
            Kq[:, p, q] = blocks[:, s]
            if p != q:
                Kq[:, q, p] = np.transpose(blocks[:, s], (0, 2, 1))
        Ke += hg_fac[:, None, None, None, None] * np.einsum("mpa,mpqij,mqb->maibj", G, Kq, G)
    dofs = (3 * mesh.hexes[:, :, None] + np.arange(3)[None, None, :]).reshape(M, 24)
    rows = np.repeat(dofs, 24, axis=1).ravel()
    cols = np.tile(dofs, (1, 24)).ravel()
    n = 3 * mesh.node_count
    K = sp.coo_matrix((Ke.reshape(M, 576).ravel(), (rows, cols)), shape=(n, n)).tocsr()
    # connectors
    con = model.host["connectors"]
    axis = model.host["connector_axis"]
    if len(con):
        r, c, v = [], [], []
        for (a, bnode, k, _), ax in zip(con, axis):
            a, bnode = int(a), int(bnode)
            for d in ([ax] if ax >= 0 else [0, 1, 2]):
                r.append(3 * a + d); c.append(3 * a + d); v.append(k)
                if bnode >= 0:
                    r += [3 * bnode + d, 3 * a + d, 3 * bnode + d]
                    c += [3 * bnode + d, 3 * bnode + d, 3 * a + d]
                    v += [k, -k, -k]
        K = K + sp.coo_matrix((v, (r, c)), shape=(n, n)).tocsr()
    springs = model.host.get("springs")
    if springs is not None and spring_count(springs):
        K = K + spring_stiffness_matrix(springs, mesh.node_count)
    fn = model.host["face_nodes"]
    if len(fn):
        spr = model.host["face_spring"]
        area = model.host["face_area"]
        normal = model.host.get("face_normal")
        if normal is None:
            from .mesh import face_area_vectors

            av = face_area_vectors(mesh.nodes, fn)
            normal = av / np.linalg.norm(av, axis=1)[:, None]
        q = 0.25 * area
        blocks = (q * spr[:, 0])[:, None, None] * np.einsum("fi,fj->fij", normal, normal) + \
            (q * spr[:, 1])[:, None, None] * (np.eye(3)[None] - np.einsum("fi,fj->fij", normal, normal))
        r = (3 * fn[:, :, None, None] + np.arange(3)[None, None, :, None]).repeat(3, axis=3)
        c = (3 * fn[:, :, None, None] + np.arange(3)[None, None, None, :]).repeat(3, axis=2)
        v = np.repeat(blocks[:, None], 4, axis=1)
        K = K + sp.coo_matrix((v.ravel(), (r.ravel(), c.ravel())), shape=(n, n)).tocsr()
    return K


def solve_direct(K: sp.csr_matrix, rhs: np.ndarray, free: np.ndarray) -> np.ndarray:
    """Solve K_ff x_f = rhs_f (fixed DOFs zero) by sparse LU (SuperLU); x of shape (3N,), or
    (3N, k) for k right-hand sides ``rhs`` (3N, k) with one factorisation."""
    from scipy.sparse.linalg import splu

    f = np.flatnonzero(free)
    Kff = K[f][:, f].tocsc()
    x = np.zeros((K.shape[0],) + np.shape(rhs)[1:])
    x[f] = splu(Kff, permc_spec="COLAMD").solve(rhs[f])
    return x
