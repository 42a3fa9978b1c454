"""Smoothed-aggregation algebraic multigrid (host, scipy) as a CG preconditioner for static solves.

The static solves of the gravity preload run on the host for CPU devices. Jacobi-preconditioned CG
needs thousands of iterations on a track model, whose stiffness spans steel rails, springs, CA
mortar and soft soil over a long, thin domain, and the direct LU's memory grows too fast beyond
~3·10⁵ DOFs. A smoothed-aggregation AMG V-cycle (Vaněk, Mandel & Brezina, Computing 56, 1996)
keeps the iteration count from growing much with the model: on the coarse track's self-weight
(assembled operator, stiffness hourglass) Jacobi took 5,579 iterations on 3 slabs and 15,011 on
21, this preconditioner 160 and 196 (degree-3 smoothing; benchmarks/NOTES.md §22).

The hierarchy is built from the assembled stiffness of :mod:`warptrack.static` restricted to the
free DOFs, with the six rigid-body modes as the near-null space:

- strength of connection between (super)nodes from the sums of |K| over their blocks:
  s_ij = |K|_ij / sqrt(|K|_ii |K|_jj) ≥ ``theta`` (springs and weak material contrasts drop out);
- greedy aggregation (a seed node and its strong neighbours, then the leftovers join a
  neighbouring aggregate);
- per aggregate, the tentative prolongator T from the SVD of the rigid-body modes restricted to
  its DOFs (orthonormal columns, modes dependent on the aggregate's DOFs dropped), so that
  T·B_coarse = B exactly;
- P = (I − ω D⁻¹A) T with ω = 4/(3 ρ(D⁻¹A)), A_coarse = Pᵀ A P, recursively;
- smoothing by a Chebyshev polynomial in D⁻¹A (symmetric, so the V-cycle is a symmetric positive
  definite preconditioner and plain CG applies); the coarsest level is factorised densely.

Everything is float64 numpy/scipy; the hierarchy depends only on the matrix, so one build serves
every solve of a preload.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

STRENGTH_THETA = 0.08
"""Strength-of-connection threshold [-]: blocks below this fraction of the geometric mean of the
two diagonal blocks are weak (0.02 gave the same iterations on the 3-slab coarse track)."""
COARSEST_DOFS = 2000
"""Levels are added until a level has at most this many DOFs, then it is factorised densely."""
DENSE_MAX_DOFS = 6000
"""The coarsest level is factorised densely (Cholesky) up to this size, by sparse LU above it
(when coarsening stalls or ``MAX_LEVELS`` is reached first)."""
MAX_LEVELS = 12
SMOOTHER_DEGREE = 8
"""Degree of the Chebyshev smoother (matrix-vector products per smoothing sweep). A track's
slender rail on springs leaves many error modes of low energy outside the rigid-body coarse
space, which only a wide smoother reaches: on the 3-slab coarse track (enhanced hourglass),
degree 3 over [ρ/10, ρ] took 232 + 447 CG iterations for the preload's two solves, degree 8 over
[ρ/100, ρ] 104 + 205 in about half the time (degree 16 over [ρ/1000, ρ]: 65 + 115, no faster)."""
SMOOTHER_RATIO = 100.0
"""The Chebyshev smoother damps the eigenvalues of D⁻¹A in [ρ/ratio, ρ]."""
POWER_ITERATIONS = 30
RHO_SAFETY = 1.1
"""Factor on the power-iteration estimate of ρ(D⁻¹A), which approaches ρ from below."""


def rigid_body_modes(coords: np.ndarray) -> np.ndarray:
    """The six rigid-body modes of nodes at ``coords`` [m] (shape [N, 3]) as a [3N, 6] array
    (DOF 3·node + axis): three translations, three rotations about the centroid scaled by the
    nodes' extent so that every column has a comparable size [-]."""
    x = np.asarray(coords, dtype=np.float64)
    c = x - x.mean(axis=0)
    scale = max(float(np.abs(c).max()), 1e-300)
    c = c / scale
    n = len(x)
    B = np.zeros((n, 3, 6))
    B[:, 0, 0] = B[:, 1, 1] = B[:, 2, 2] = 1.0
    # rotation about x: (0, -z, y); about y: (z, 0, -x); about z: (-y, x, 0)
    B[:, 1, 3], B[:, 2, 3] = -c[:, 2], c[:, 1]
    B[:, 0, 4], B[:, 2, 4] = c[:, 2], -c[:, 0]
    B[:, 0, 5], B[:, 1, 5] = -c[:, 1], c[:, 0]
    return B.reshape(3 * n, 6)


def _block_strength(A: sp.csr_matrix, owner: np.ndarray, count: int, theta: float) -> sp.csr_matrix:
    """Strong-connection graph between the ``count`` supernodes (``owner[dof]`` = supernode): the
    off-diagonal block pairs whose |A| sum is at least ``theta`` × the geometric mean of the two
    diagonal blocks' sums."""
    n = A.shape[0]
    S = sp.csr_matrix((np.ones(n), (np.arange(n), owner)), shape=(n, count))
    Bs = (S.T @ abs(A) @ S).tocoo()
    d = np.zeros(count)
    on = Bs.row == Bs.col
    d[Bs.row[on]] = Bs.data[on]
    keep = (~on) & (Bs.data >= theta * np.sqrt(d[Bs.row] * d[Bs.col]))
    return sp.csr_matrix((np.ones(int(keep.sum())), (Bs.row[keep], Bs.col[keep])), shape=(count, count))


def aggregate(strong: sp.csr_matrix) -> np.ndarray:
    """Greedy aggregation of a strong-connection graph: aggregate id per node, [count].

    Pass 1 makes an aggregate of each node whose strong neighbours are all still free, with
    them; pass 2 lets each node left over join the aggregate of a strong neighbour (the first
    in pass 1's order); pass 3 gives the nodes that have no aggregated neighbour (isolated
    nodes) aggregates of their own."""
    n = strong.shape[0]
    ptr = strong.indptr.tolist()
    idx = strong.indices.tolist()
    agg = [-1] * n
    count = 0
    for i in range(n):
        if agg[i] >= 0:
            continue
        nb = idx[ptr[i]:ptr[i + 1]]
        if all(agg[j] < 0 for j in nb):
            agg[i] = count
            for j in nb:
                agg[j] = count
            count += 1
    first = list(agg)
    for i in range(n):
        if agg[i] >= 0:
            continue
        for j in idx[ptr[i]:ptr[i + 1]]:
            if first[j] >= 0:
                agg[i] = first[j]
                break
    for i in range(n):
        if agg[i] < 0:
            agg[i] = count
            for j in idx[ptr[i]:ptr[i + 1]]:
                if agg[j] < 0:
                    agg[j] = count
            count += 1
    return np.asarray(agg, dtype=np.int64)


def tentative_prolongator(agg_of_dof: np.ndarray, B: np.ndarray, agg_count: int,
                          rtol: float = 1e-10):
    """T (sparse [n, n_coarse], orthonormal columns per aggregate), the coarse near-null space
    B_c ([n_coarse, k]) with T·B_c = B, and the aggregate of each coarse DOF.

    Each aggregate's rows of B are split by SVD, B_a = U S Vᵀ; columns of U whose singular value
    is below ``rtol`` × the largest are dropped (an aggregate of one node cannot carry
    rotations), and the rows S Vᵀ of the kept ones become the aggregate's coarse DOFs."""
    order = np.argsort(agg_of_dof, kind="stable")
    bounds = np.searchsorted(agg_of_dof[order], np.arange(agg_count + 1))
    rows, cols, vals, bc, owner = [], [], [], [], []
    nc = 0
    for a in range(agg_count):
        dofs = order[bounds[a]:bounds[a + 1]]
        if len(dofs) == 0:
            continue
        U, s, Vt = np.linalg.svd(B[dofs], full_matrices=False)
        keep = s > rtol * s[0]
        k = int(keep.sum())
        U, sv = U[:, keep], s[keep, None] * Vt[keep]
        rows.append(np.repeat(dofs, k))
        cols.append(np.tile(np.arange(nc, nc + k), len(dofs)))
        vals.append(U.ravel())
        bc.append(sv)
        owner.append(np.full(k, a))
        nc += k
    T = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(len(agg_of_dof), nc))
    return T, np.vstack(bc), np.concatenate(owner)


def spectral_radius(A: sp.csr_matrix, dinv: np.ndarray, iterations: int = POWER_ITERATIONS) -> float:
    """Power-iteration estimate of ρ(D⁻¹A) (seeded start, so builds are repeatable) [-]."""
    x = np.random.default_rng(0).standard_normal(A.shape[0])
    rho = 0.0
    for _ in range(iterations):
        y = dinv * (A @ x)
        rho = float(np.linalg.norm(y) / np.linalg.norm(x))
        x = y / np.linalg.norm(y)
    return rho


def chebyshev(A, dinv, b, x, lo: float, hi: float, degree: int):
    """``degree`` steps of Chebyshev iteration for A x = b preconditioned by D⁻¹ = ``dinv``,
    damping the eigenvalues of D⁻¹A in [lo, hi]; ``x`` None starts from zero (Saad, Iterative
    Methods for Sparse Linear Systems, 2nd ed., Alg. 12.1)."""
    theta, delta = 0.5 * (hi + lo), 0.5 * (hi - lo)
    sigma = theta / delta
    rho = 1.0 / sigma
    r = dinv * (b if x is None else b - A @ x)
    d = r / theta
    x = d if x is None else x + d
    for _ in range(degree - 1):
        r = r - dinv * (A @ d)
        rho_new = 1.0 / (2.0 * sigma - rho)
        d = (rho_new * rho) * d + (2.0 * rho_new / delta) * r
        rho = rho_new
        x = x + d
    return x


@dataclass
class Level:
    """One level: its matrix ``A``, inverse diagonal ``dinv``, the smoother's eigenvalue
    interval [``lo``, ``hi``] of D⁻¹A [-], and the prolongator ``P`` to it from the next
    coarser level with ``R`` = Pᵀ (None on the coarsest)."""
    A: sp.csr_matrix
    dinv: np.ndarray
    lo: float
    hi: float
    P: sp.csr_matrix | None = None
    R: sp.csr_matrix | None = None


@dataclass
class Hierarchy:
    """A smoothed-aggregation hierarchy; :meth:`apply` is one V-cycle (an SPD approximation of
    A⁻¹). ``levels[0].A`` is the matrix it was built from."""
    levels: list[Level]
    coarse_factor: object = field(repr=False, default=None)  # cho_factor's pair, or a SuperLU
    coarse_dense: bool = True

    @property
    def sizes(self) -> list[int]:
        """DOFs per level, finest first."""
        return [lv.A.shape[0] for lv in self.levels]

    @property
    def operator_complexity(self) -> float:
        """Σ nnz(A_l) / nnz(A_0) [-] (memory and work of a cycle relative to one matrix)."""
        return sum(lv.A.nnz for lv in self.levels) / self.levels[0].A.nnz

    def apply(self, b: np.ndarray) -> np.ndarray:
        """One V(ν, ν) cycle from a zero guess: an approximation of A⁻¹ b."""
        return self._cycle(0, np.asarray(b, dtype=np.float64))

    def _cycle(self, k: int, b: np.ndarray) -> np.ndarray:
        lv = self.levels[k]
        if k == len(self.levels) - 1:
            if self.coarse_dense:
                return sla.cho_solve(self.coarse_factor, b)
            return self.coarse_factor.solve(b)
        x = chebyshev(lv.A, lv.dinv, b, None, lv.lo, lv.hi, SMOOTHER_DEGREE)
        x = x + lv.P @ self._cycle(k + 1, lv.R @ (b - lv.A @ x))
        return chebyshev(lv.A, lv.dinv, b, x, lv.lo, lv.hi, SMOOTHER_DEGREE)


def build_hierarchy(A: sp.spmatrix, coords: np.ndarray, dofs: np.ndarray, *,
                    theta: float = STRENGTH_THETA, coarsest: int = COARSEST_DOFS,
                    max_levels: int = MAX_LEVELS) -> Hierarchy:
    """Smoothed-aggregation hierarchy of the SPD matrix ``A`` (a stiffness [N/m] on the DOFs
    ``dofs``, numbered 3·node + axis, e.g. a model's free DOFs); ``coords`` [m] the nodes'
    coordinates ([N, 3]) for the rigid-body modes."""
    A = sp.csr_matrix(A, dtype=np.float64)
    dofs = np.asarray(dofs, dtype=np.int64)
    if A.shape != (len(dofs), len(dofs)):
        raise ValueError(f"build_hierarchy: a matrix of shape {A.shape} for {len(dofs)} DOFs")
    d = A.diagonal()
    if np.any(d <= 0):
        raise ValueError("build_hierarchy: the matrix has a DOF with no positive stiffness "
                         f"(DOF {int(dofs[np.flatnonzero(d <= 0)[0]])}); is it constrained?")
    nodes, owner = np.unique(dofs // 3, return_inverse=True)
    B = rigid_body_modes(coords)[dofs]
    count = len(nodes)
    levels = []
    while True:
        dinv = 1.0 / A.diagonal()
        rho = spectral_radius(A, dinv)
        hi = rho * RHO_SAFETY
        lv = Level(A=A, dinv=dinv, lo=hi / SMOOTHER_RATIO, hi=hi)
        levels.append(lv)
        if A.shape[0] <= coarsest or len(levels) == max_levels:
            break
        agg = aggregate(_block_strength(A, owner, count, theta))
        n_agg = int(agg.max()) + 1
        T, B, owner = tentative_prolongator(agg[owner], B, n_agg)
        if T.shape[1] >= 0.8 * A.shape[0]:  # no coarsening left (a graph of isolated nodes)
            break
        P = T - (4.0 / (3.0 * rho)) * sp.diags(dinv) @ (A @ T)
        P = sp.csr_matrix(P)
        lv.P, lv.R = P, sp.csr_matrix(P.T)
        A = lv.R @ (A @ P)
        A = sp.csr_matrix(0.5 * (A + A.T))  # without the triple product's rounding asymmetry
        count = n_agg
    last = levels[-1]
    last.P = last.R = None
    if last.A.shape[0] <= DENSE_MAX_DOFS:
        try:
            return Hierarchy(levels, sla.cho_factor(last.A.toarray(), lower=True), True)
        except np.linalg.LinAlgError:
            pass  # not numerically positive definite: the sparse LU below pivots
    from scipy.sparse.linalg import splu

    return Hierarchy(levels, splu(last.A.tocsc(), permc_spec="COLAMD"), False)

