"""Host side of the multi-point springs (kernels/springs.py): their arrays, their sparse matrix,
and the distributing couplings that turn a footprint into spring rows.

A spring row is d = G_s · u with G_s a sparse row over the 3N DOFs; the springs' stiffness is
K = Gᵀ diag(k) G and their damping Gᵀ diag(c) G, which is how the static assembly, the Jacobi
preconditioner, the stable time step and the dashpot bound read them.

A *distributing coupling* (as ABAQUS's ``*COUPLING, *DISTRIBUTING``) ties a reference point to a
set of nodes with weights w_i (Σ w_i = 1): the point's translation is ū = Σ w_i u_i and its
rotation θ the weighted least-squares rotation of the nodes about their centroid,
θ = J⁻¹ Σ w_i r_i × u_i with J = Σ w_i (|r_i|² I − r_i r_iᵀ) and r_i = x_i − x̄. A force F on the
point becomes w_i F on node i and a moment M the linear distribution w_i (J⁻¹M) × r_i: the
statically equivalent loads of a uniform and a linearly varying pressure. :func:`coupling_rows`
gives these six rows; a spring between two couplings is the difference of the two ends' rows.

A *tie* (as ABAQUS's ``*TIE``, here by penalty) holds a node on a face of a non-matching mesh:
d = u_node − Σ N_i(ξ, η) u_i along each axis, N_i the face's bilinear shape functions at the
node (:func:`bilinear_weights` on a tensor grid, :meth:`ModelBuilder.add_tie`).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


def spring_arrays(springs: list[tuple]) -> dict:
    """Flat arrays of the builder's springs [(nodes, coeffs, stiffness, damping)]: ``start``
    (S+1), ``node`` (E), ``coeff`` (E, 3), ``stiffness`` [N/m] (S), ``damping`` [N·s/m] (S)."""
    counts = np.array([len(s[0]) for s in springs], dtype=np.int64)
    return dict(
        start=np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
        node=np.concatenate([s[0] for s in springs]).astype(np.int64) if springs else np.zeros(0, dtype=np.int64),
        coeff=np.concatenate([s[1] for s in springs]).reshape(-1, 3) if springs else np.zeros((0, 3)),
        stiffness=np.array([s[2] for s in springs], dtype=np.float64),
        damping=np.array([s[3] for s in springs], dtype=np.float64),
    )


def spring_count(springs: dict) -> int:
    return int(len(springs["start"]) - 1)


def spring_matrix(springs: dict, node_count: int) -> sp.csr_matrix:
    """G (S, 3N): row s holds spring s's coefficients at DOFs 3·node + axis."""
    S = spring_count(springs)
    rows = np.repeat(np.repeat(np.arange(S), np.diff(springs["start"])), 3)
    cols = (3 * springs["node"][:, None] + np.arange(3)[None, :]).ravel()
    return sp.csr_matrix((springs["coeff"].ravel(), (rows, cols)), shape=(S, 3 * node_count))


def spring_stiffness_matrix(springs: dict, node_count: int, which: str = "stiffness") -> sp.csr_matrix:
    """Gᵀ diag(k) G [N/m] (or with ``which="damping"`` Gᵀ diag(c) G [N·s/m]), (3N, 3N)."""
    G = spring_matrix(springs, node_count)
    return (G.T @ sp.diags(springs[which]) @ G).tocsr()


def rectangle_weights(nodes: np.ndarray, faces: np.ndarray, x_range, y_range, depth: int = 7):
    """Consistent nodal weights of a uniform unit pressure on the rectangle ``x_range`` ×
    ``y_range`` [m] of a surface z = const made of the quad ``faces`` (F, 4) over ``nodes`` (N, 3):
    w_i = ∫ N_i dA over the rectangle's part of each face (N_i the face's bilinear shape function),
    divided by the rectangle's area, so Σ w_i = 1 when the surface covers the rectangle.

    An axis-aligned rectangular face is integrated exactly (N_i is a product of 1-D hats). Any
    other face is integrated over a quadtree of its parent square: a cell wholly inside the
    rectangle by 2 × 2 Gauss points (exact: N_i det J is at most quadratic in each parent
    coordinate), a cell wholly outside dropped, a cut cell split, down to ``depth`` levels, where
    its midpoint decides (error of order 2^−depth of the cut faces' area).
    Returns (node ids, weights, covered area / rectangle area)."""
    (x0, x1), (y0, y1) = sorted(x_range), sorted(y_range)
    area = (x1 - x0) * (y1 - y0)
    if not area > 0:
        raise ValueError(f"rectangle {x_range} x {y_range} m has no area")
    acc: dict[int, float] = {}
    rect = (x0, x1, y0, y1)
    faces = np.asarray(faces)
    corners = nodes[faces][:, :, :2] if len(faces) else np.zeros((0, 4, 2))
    lo, hi = corners.min(axis=1), corners.max(axis=1)
    # faces whose bounding box overlaps the rectangle (the only ones with a share of it)
    touch = (hi[:, 0] > x0) & (lo[:, 0] < x1) & (hi[:, 1] > y0) & (lo[:, 1] < y1)
    for f, p in zip(faces[touch], corners[touch]):
        xs, ys = np.unique(p[:, 0]), np.unique(p[:, 1])
        if len(xs) == 2 and len(ys) == 2 and all(
                np.sum((p[:, 0] == a) & (p[:, 1] == b)) == 1 for a in xs for b in ys):
            w = [_hat_integral(p[k, 0], xs, x0, x1) * _hat_integral(p[k, 1], ys, y0, y1) for k in range(4)]
        else:
            w = _quad_cell(p, rect, -1.0, 1.0, -1.0, 1.0, depth)
        for k, n in enumerate(f):
            acc[int(n)] = acc.get(int(n), 0.0) + float(w[k])
    ids = np.array(sorted(k for k, v in acc.items() if v > 0), dtype=np.int64)
    w = np.array([acc[int(i)] for i in ids]) / area
    return ids, w, float(w.sum())


_GAUSS2 = np.array([-1.0, 1.0]) / np.sqrt(3.0)


def _shape(xi, eta):
    """Bilinear shape functions of a quad (4, n) and their parent derivatives."""
    N = 0.25 * np.stack([(1 - xi) * (1 - eta), (1 + xi) * (1 - eta), (1 + xi) * (1 + eta), (1 - xi) * (1 + eta)])
    dxi = 0.25 * np.stack([-(1 - eta), (1 - eta), (1 + eta), -(1 + eta)])
    deta = 0.25 * np.stack([-(1 - xi), -(1 + xi), (1 + xi), (1 - xi)])
    return N, dxi, deta


def _quad_cell(p, rect, a0, a1, b0, b1, depth) -> np.ndarray:
    """∫ N_k dA over the part of the parent cell [a0, a1] × [b0, b1] of quad ``p`` (4, 2) that
    lies in ``rect`` (x0, x1, y0, y1) [m²], shape (4,)."""
    x0, x1, y0, y1 = rect
    ca = np.array([a0, a1, a1, a0])
    cb = np.array([b0, b0, b1, b1])
    N, _, _ = _shape(ca, cb)
    corners = N.T @ p  # a bilinear map keeps a parent cell inside its corners' convex hull
    inside = (corners[:, 0] >= x0) & (corners[:, 0] <= x1) & (corners[:, 1] >= y0) & (corners[:, 1] <= y1)
    lo, hi = corners.min(axis=0), corners.max(axis=0)
    if hi[0] <= x0 or lo[0] >= x1 or hi[1] <= y0 or lo[1] >= y1:
        return np.zeros(4)
    ha, hb = 0.5 * (a1 - a0), 0.5 * (b1 - b0)
    if inside.all() or depth == 0:
        if inside.all():
            g_a, g_b = np.meshgrid(0.5 * (a0 + a1) + ha * _GAUSS2, 0.5 * (b0 + b1) + hb * _GAUSS2, indexing="ij")
        else:  # midpoint rule at the last level
            g_a, g_b = np.array([[0.5 * (a0 + a1)]]), np.array([[0.5 * (b0 + b1)]])
        g_a, g_b = g_a.ravel(), g_b.ravel()
        N, dxi, deta = _shape(g_a, g_b)
        jx, je = dxi.T @ p, deta.T @ p
        detj = np.abs(jx[:, 0] * je[:, 1] - jx[:, 1] * je[:, 0])
        weight = (4 * ha * hb) / len(g_a)
        if not inside.all():
            pt = N.T @ p
            detj = detj * ((pt[:, 0] >= x0) & (pt[:, 0] <= x1) & (pt[:, 1] >= y0) & (pt[:, 1] <= y1))
        return (N * detj).sum(axis=1) * weight
    am, bm = 0.5 * (a0 + a1), 0.5 * (b0 + b1)
    return sum(_quad_cell(p, rect, u0, u1, v0, v1, depth - 1)
               for u0, u1 in ((a0, am), (am, a1)) for v0, v1 in ((b0, bm), (bm, b1)))


def _hat_integral(a: float, ends, lo: float, hi: float) -> float:
    """∫ over [lo, hi] ∩ [e0, e1] of the linear hat that is 1 at ``a`` (one of ``ends``) and 0
    at the other end [m]."""
    e0, e1 = float(ends[0]), float(ends[1])
    s, t = max(lo, e0), min(hi, e1)
    if t <= s:
        return 0.0
    L = e1 - e0
    other = e1 if a == e0 else e0
    # hat(x) = |x − other| / L, linear on [s, t]
    return (abs(s - other) + abs(t - other)) / (2 * L) * (t - s)


def coupling_rows(positions: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """The six rows (3 translations, 3 rotations about x, y, z) of a distributing coupling over
    nodes at ``positions`` [m] (n, 3) with ``weights`` (n) [-], shape (6, n, 3): row a maps the
    nodes' displacements to the reference point's translation (a < 3) [m] or rotation (a ≥ 3)
    [rad] (module docstring). A rotation the nodes cannot resolve (all on one line through it,
    for example) is an error."""
    w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    r = positions - (w[:, None] * positions).sum(axis=0)
    J = np.einsum("i,ij->", w, r * r) * np.eye(3) - np.einsum("i,ij,ik->jk", w, r, r)
    rows = np.zeros((6, len(w), 3))
    for a in range(3):
        rows[a, :, a] = w
    ev = np.linalg.eigvalsh(J)
    if ev.min() <= 1e-12 * max(ev.max(), 1e-300):
        raise ValueError("coupling_rows: the nodes do not resolve all three rotations (a line or a point)")
    Jinv = np.linalg.inv(J)
    for a in range(3):
        axis = Jinv[:, a]
        rows[3 + a] = w[:, None] * np.cross(axis[None, :], r)
    return rows


def bilinear_weights(xs: np.ndarray, ys: np.ndarray, points: np.ndarray):
    """The cell of the tensor grid ``xs`` × ``ys`` [m] (increasing) holding each point of
    ``points`` [m] (n, 2), and the bilinear shape functions there: returns (ci, cj, w), each
    (n, 4): the grid indices of the cell's corners (i, j), (i+1, j), (i+1, j+1), (i, j+1) and
    their weights, Σ w = 1. A point outside the grid is an error."""
    xs, ys = np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64)
    pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
    span = 1e-9 * max(xs[-1] - xs[0], ys[-1] - ys[0])
    out = ((pts[:, 0] < xs[0] - span) | (pts[:, 0] > xs[-1] + span)
           | (pts[:, 1] < ys[0] - span) | (pts[:, 1] > ys[-1] + span))
    if np.any(out):
        k = int(np.argmax(out))
        raise ValueError(f"bilinear_weights: point {pts[k].tolist()} is outside the grid "
                         f"[{xs[0]}, {xs[-1]}] x [{ys[0]}, {ys[-1]}] m")
    i = np.clip(np.searchsorted(xs, pts[:, 0], side="right") - 1, 0, len(xs) - 2)
    j = np.clip(np.searchsorted(ys, pts[:, 1], side="right") - 1, 0, len(ys) - 2)
    xi = np.clip((pts[:, 0] - xs[i]) / (xs[i + 1] - xs[i]), 0.0, 1.0)
    eta = np.clip((pts[:, 1] - ys[j]) / (ys[j + 1] - ys[j]), 0.0, 1.0)
    w = np.stack([(1 - xi) * (1 - eta), xi * (1 - eta), xi * eta, (1 - xi) * eta], axis=1)
    ci = np.stack([i, i + 1, i + 1, i], axis=1)
    cj = np.stack([j, j, j + 1, j + 1], axis=1)
    return ci, cj, w
