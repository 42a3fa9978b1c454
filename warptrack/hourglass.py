"""Assumed-strain ("enhanced", physical) hourglass stiffness of the one-point hexahedron, on the host.

The one-point element (``kernels/hex8.py``) splits each displacement component into its linear part,
integrated exactly by the mean gradients b_I, and the hourglass part

    u_hg(ξ) = Σ_α (q_α / 8) H_α(ξ),     q_α = Σ_I γ_αI u_I  [m],   α = 0..3,

with H = (ξη, ηζ, ζξ, ξηζ) and γ the Flanagan–Belytschko vectors (``mesh.hex_geometry``; our γ carries
no 1/8, hence the 8 above). The stiffness form penalises q with an arbitrary coefficient; the
*physical* (assumed-strain) family instead takes the strain energy of the hourglass field from the
element's own material, with a strain field chosen so that bending is not over-stiff and
near-incompressibility does not lock (Belytschko & Bindeman, CMAME 105 (1993) 225–260; Puso, IJNME
49 (2000) 1029–1064; Belytschko, Liu & Moran, *Nonlinear Finite Elements*, §8.5).

Formulation used here (an enhanced-assumed-strain element about the centroid, after Puso 2000):

1. The Jacobian is frozen at the centroid, J0 = ∂x/∂ξ(0) (so the element is treated as the
   parallelepiped J0 for its hourglass part only; the constant-strain part keeps the exact mean
   gradients, so the patch test holds on any hexahedron). dV ≈ (V/8) dξ.
2. With J0 frozen, ∂H_α/∂ξ of modes 0..2 is linear in one parametric coordinate ξ_m and that of the
   ξηζ mode is bilinear, and these polynomials are mutually orthogonal on [-1, 1]³ and orthogonal
   to the constant strain. The energy therefore splits into four independent blocks:

   * block m = 0, 1, 2 (coordinate ξ_m): the parametric displacement gradient is ξ_m g with columns
     g[:, k] = q_α(m,k) / 8 for the two modes H_α = ξ_m ξ_k (k ≠ m), and column g[:, m] free: the
     three Wilson incompatible modes (1 − ξ_m²) of Wilson et al. (1973) / the 9-parameter EAS field
     of Simo & Rifai (1990). Strain ε = sym(g J0⁻¹), weight ∫ξ_m² dV = V/3; the free column is
     condensed (minimised) out. For a box this yields plane-stress moduli E/(1 − ν²), νE/(1 − ν²)
     and μ in the two fixed directions: exact in pure bending, no shear locking, and finite as
     ν → 1/2 (no volumetric locking).
   * the ξηζ mode: ε = sym((q_3/8) ⊗ J0⁻ᵀe_k) per k, weight ∫(ξ_iξ_j)² dV = V/9; a pressure-like
     enhanced strain β_k (ξ_iξ_j) I per k is condensed out too, which leaves only the deviatoric
     energy 2μ dev ε : dev ε (so this mode cannot lock volumetrically either; it is not activated by
     bending).

   The result is a symmetric positive-definite 12 × 12 matrix K in the generalized hourglass
   coordinates q_iα [N/m]: E_hg = ½ qᵀ K q, Q = K q, f_I = Σ_α γ_αI Q_α. Modes 0..2 couple with each
   other (Poisson and shear terms); the ξηζ mode is decoupled.
3. No user coefficient: K depends only on J0, V, λ and μ. For an element whose J0 is a scaled
   rotation this is the Belytschko–Bindeman/Puso closed form; for distorted elements it is the
   same construction with the actual J0 (the centroid-Jacobian approximation of Puso 2000).

Storage, per element (``hex_hourglass_enhanced``, [M, 7] of mat33, float32 on the device: 63 floats
= 252 bytes): K_00, K_11, K_22, K_01, K_02, K_12 (the 3 × 3 blocks of modes 0..2; K_βα = K_αβᵀ) and
K_33 (the ξηζ block). Kernel cost per element and step: 10 three-by-three matrix–vector products
(90 multiply–adds) in place of the stiffness form's 12 multiplies; still one integration point.

Small strain and fixed geometry: K is computed once in ``ModelBuilder.finalize``. With Prony
viscoelasticity K uses the instantaneous moduli (like the stiffness form's k_hg).

Correspondence with ABAQUS (C3D8R). ABAQUS/Explicit's default hourglass control for C3D8R is "relax
stiffness": a Flanagan–Belytschko-type stiffness form scaled from the shear modulus with a fixed
coefficient, the stiffness built up over time (an integral viscoelastic form). Its counterpart here
is ``SolverConfig(hourglass="stiffness")`` (elastic, coefficient ``HourglassSettings``), not this
mode. ABAQUS's ``*SECTION CONTROLS, HOURGLASS=ENHANCED`` is its assumed-strain (enhanced assumed
strain) physical stabilisation: that is what ``hourglass="enhanced"`` implements. Checked in the
ABAQUS Analysis User's Manual, "Section controls" (v6.5–2016 text): Abaqus/Standard's default is
"total stiffness" and the enhanced formulation "provides improved coarse mesh accuracy with
slightly higher computational cost"; the "relax stiffness" default of Abaqus/Explicit is from the
same manual's hourglass-control section, which the search tool's corpus did not return verbatim,
so that statement rests on the manual's description as known to us, not on a retrieved page.
(Altair OptiStruct likewise defaults its CHEXA to a "Puso enhanced assumed strain stiffness form".)
"""

from __future__ import annotations

import numpy as np

from .mesh import HEX_XI

#: order of the 3 × 3 blocks stored per element: (α, β) of K_αβ
ENHANCED_BLOCKS = ((0, 0), (1, 1), (2, 2), (0, 1), (0, 2), (1, 2), (3, 3))

#: mode α whose H_α = ξ_m ξ_k, for the unordered coordinate pair {m, k}
_MODE_OF_PAIR = {frozenset((0, 1)): 0, frozenset((1, 2)): 1, frozenset((0, 2)): 2}


def centroid_jacobian(nodes: np.ndarray, hexes: np.ndarray) -> np.ndarray:
    """J0[m, i, k] = ∂x_i/∂ξ_k at the element centre [m], shape [M, 3, 3]."""
    X = nodes[hexes]  # [M, 8, 3]
    return np.einsum("ak,mai->mik", HEX_XI, X) / 8.0


def _gradient_forms(Jinv: np.ndarray, lam: np.ndarray, mu: np.ndarray, deviatoric: bool) -> np.ndarray:
    """Quadratic form A [M, 9, 9] with ε:C:ε = gᵀ A g for ε = sym(g J⁻¹), g indexed (i, k) -> 3i + k.

    ``deviatoric``: only the deviatoric energy 2μ dev ε : dev ε (the bulk part condensed away).
    """
    M = Jinv.shape[0]
    eye = np.eye(3)
    JJt = np.einsum("mkj,mnj->mkn", Jinv, Jinv)
    A1 = np.einsum("il,mkn->mikln", eye, JJt)  # H:H
    A2 = np.einsum("mkl,mni->mikln", Jinv, Jinv)  # H:Hᵀ
    A3 = np.einsum("mki,mnl->mikln", Jinv, Jinv)  # tr(H)²
    mu_ = mu[:, None, None, None, None]
    if deviatoric:
        A = mu_ * (A1 + A2) - (2.0 / 3.0) * mu_ * A3
    else:
        A = lam[:, None, None, None, None] * A3 + mu_ * (A1 + A2)
    return A.reshape(M, 9, 9)


def enhanced_hourglass_matrix(nodes: np.ndarray, hexes: np.ndarray, volume: np.ndarray,
                              lam: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Full assumed-strain hourglass stiffness in the coordinates q_iα (index 3α + i) [N/m].

    Args:
        nodes: node coordinates [m], [N, 3]; hexes: [M, 8] in C3D8 order.
        volume: element volumes [m³], [M]. lam, mu: Lamé parameters of each element [Pa], [M].

    Returns:
        K, shape [M, 12, 12], symmetric positive definite.
    """
    M = hexes.shape[0]
    J0 = centroid_jacobian(nodes, hexes)
    Jinv = np.linalg.inv(J0)
    lam = np.asarray(lam, dtype=np.float64)
    mu = np.asarray(mu, dtype=np.float64)
    K = np.zeros((M, 12, 12))
    A = _gradient_forms(Jinv, lam, mu, deviatoric=False) * (volume / 3.0)[:, None, None]
    for m in range(3):
        free = [3 * i + m for i in range(3)]
        cols = [k for k in range(3) if k != m]
        fixed = [3 * i + k for k in cols for i in range(3)]  # column-major over the two fixed columns
        Aff = A[:, free][:, :, free]
        Afx = A[:, free][:, :, fixed]
        Axx = A[:, fixed][:, :, fixed]
        S = Axx - np.einsum("mfx,mfy->mxy", Afx, np.linalg.solve(Aff, Afx))  # Schur complement
        S /= 64.0  # g[:, k] = q_α / 8
        idx = np.array([3 * _MODE_OF_PAIR[frozenset((m, k))] + i for k in cols for i in range(3)])
        K[:, idx[:, None], idx[None, :]] += S
    # ξηζ mode: per k, g = (q_3 / 8) ⊗ e_k, weight V/9, deviatoric energy only
    Ad = _gradient_forms(Jinv, lam, mu, deviatoric=True) * (volume / 9.0)[:, None, None]
    for k in range(3):
        col = [3 * i + k for i in range(3)]
        K[:, 9:12, 9:12] += Ad[:, col][:, :, col] / 64.0
    return 0.5 * (K + np.transpose(K, (0, 2, 1)))


def compact_blocks(K: np.ndarray) -> np.ndarray:
    """The 7 stored 3 × 3 blocks (:data:`ENHANCED_BLOCKS`) of K [M, 12, 12], shape [M, 7, 3, 3]."""
    return np.stack([K[:, 3 * a:3 * a + 3, 3 * b:3 * b + 3] for a, b in ENHANCED_BLOCKS], axis=1)


def expand_blocks(blocks: np.ndarray) -> np.ndarray:
    """Inverse of :func:`compact_blocks` (modes 0..2 uncoupled from the ξηζ mode), [M, 12, 12]."""
    M = blocks.shape[0]
    K = np.zeros((M, 12, 12))
    for n, (a, b) in enumerate(ENHANCED_BLOCKS):
        K[:, 3 * a:3 * a + 3, 3 * b:3 * b + 3] = blocks[:, n]
        if a != b:
            K[:, 3 * b:3 * b + 3, 3 * a:3 * a + 3] = np.transpose(blocks[:, n], (0, 2, 1))
    return K


def hourglass_node_matrix(gamma: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Nodal hourglass stiffness Γᵀ K Γ [N/m], [M, 24, 24] (DOF index 3I + i), for checks and
    host assembly. ``gamma``: [M, 4, 8]."""
    M = gamma.shape[0]
    G = np.zeros((M, 12, 24))  # q_{3α+i} = Σ_I γ_αI u_{3I+i}
    for i in range(3):
        G[:, i::3, i::3] = gamma
    return np.einsum("mqa,mqr,mrb->mab", G, K, G)


def enhanced_jacobi_diagonal(gamma: np.ndarray, blocks: np.ndarray) -> np.ndarray:
    """Diagonal of Γᵀ K Γ per element node and component [N/m], shape [M, 8, 3].

    diag(I, i) = Σ_αβ γ_αI γ_βI K_αβ[i, i]; used by the static solve's Jacobi preconditioner.
    """
    K = expand_blocks(blocks)
    Kd = np.stack([K[:, i::3, i::3] for i in range(3)], axis=-1)  # [M, 4, 4, 3]: K_αβ[i, i]
    return np.einsum("mai,mabc,mbi->mic", gamma, Kd, gamma)


def enhanced_hourglass(nodes: np.ndarray, hexes: np.ndarray, volume: np.ndarray, gamma: np.ndarray,
                       lam: np.ndarray, mu: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """What ``ModelBuilder.finalize`` uploads: (blocks [M, 7, 3, 3] [N/m], node diagonal [M, 8, 3] [N/m]).

    Host cost: about 10 small dense 3 × 3 solves per element (vectorised numpy), ~3 kB of
    temporaries per element (call in chunks for meshes of millions of elements).
    """
    M = hexes.shape[0]
    blocks = np.zeros((M, 7, 3, 3))
    diag = np.zeros((M, 8, 3))
    chunk = 65536
    for s in range(0, M, chunk):
        e = slice(s, min(M, s + chunk))
        K = enhanced_hourglass_matrix(nodes, hexes[e], volume[e], lam[e], mu[e])
        blocks[e] = compact_blocks(K)
        diag[e] = enhanced_jacobi_diagonal(gamma[e], blocks[e])
    return blocks, diag
