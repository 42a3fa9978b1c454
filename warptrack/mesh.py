"""Hexahedral meshes on the host (numpy): structured blocks, merging, sets, faces, geometry.

Node order of an 8-node hexahedron follows ABAQUS C3D8 (and CalculiX): with the element's
parametric coordinates (ξ, η, ζ) ∈ [-1, 1]³ the local nodes are

====  ====  ====  ====
node   ξ     η     ζ
====  ====  ====  ====
0     -1    -1    -1     (ABAQUS node 1)
1     +1    -1    -1
2     +1    +1    -1
3     -1    +1    -1
4     -1    -1    +1
5     +1    -1    +1
6     +1    +1    +1
7     -1    +1    +1     (ABAQUS node 8)
====  ====  ====  ====

so nodes 0-3 form the ζ = -1 face counter-clockwise seen from +ζ, and nodes 4-7 lie above them.
The six faces (outward normals) are listed in :data:`HEX_FACES` in ABAQUS's face numbering S1..S6.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: Parametric coordinates of the 8 local nodes, shape [8, 3].
HEX_XI = np.array(
    [[-1, -1, -1], [1, -1, -1], [1, 1, -1], [-1, 1, -1], [-1, -1, 1], [1, -1, 1], [1, 1, 1], [-1, 1, 1]],
    dtype=np.float64,
)

#: Faces of a hexahedron in ABAQUS order S1..S6, each a counter-clockwise loop seen from outside.
HEX_FACES = np.array(
    [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [1, 2, 6, 5], [2, 3, 7, 6], [3, 0, 4, 7]], dtype=np.int64
)

#: Flanagan–Belytschko hourglass base vectors h_α (ξη, ηζ, ζξ, ξηζ) over the 8 nodes, shape [4, 8].
HEX_HOURGLASS_BASE = np.stack(
    [
        HEX_XI[:, 0] * HEX_XI[:, 1],
        HEX_XI[:, 1] * HEX_XI[:, 2],
        HEX_XI[:, 2] * HEX_XI[:, 0],
        HEX_XI[:, 0] * HEX_XI[:, 1] * HEX_XI[:, 2],
    ]
)

_GAUSS = np.array([-1.0, 1.0]) / np.sqrt(3.0)


def hex_shape_functions(xi: float, eta: float, zeta: float) -> tuple[np.ndarray, np.ndarray]:
    """Trilinear shape functions N_a [8] and their derivatives ∂N_a/∂(ξ, η, ζ) [8, 3] at the
    parametric point (ξ, η, ζ) of the C3D8 element (node order :data:`HEX_XI`)."""
    dN = np.empty((8, 3))
    dN[:, 0] = HEX_XI[:, 0] * (1 + HEX_XI[:, 1] * eta) * (1 + HEX_XI[:, 2] * zeta) / 8
    dN[:, 1] = HEX_XI[:, 1] * (1 + HEX_XI[:, 0] * xi) * (1 + HEX_XI[:, 2] * zeta) / 8
    dN[:, 2] = HEX_XI[:, 2] * (1 + HEX_XI[:, 0] * xi) * (1 + HEX_XI[:, 1] * eta) / 8
    N = (1 + HEX_XI[:, 0] * xi) * (1 + HEX_XI[:, 1] * eta) * (1 + HEX_XI[:, 2] * zeta) / 8
    return N, dN


class MeshError(ValueError):
    """A mesh that cannot be simulated (inverted element, unknown set, bad block)."""


@dataclass
class Mesh:
    """An unstructured hexahedral mesh with named sets.

    Attributes:
        nodes: node coordinates [m], shape [node_count, 3].
        hexes: node indices of each hexahedron in C3D8 order, shape [hex_count, 8].
        hex_material: material index of each hexahedron, shape [hex_count].
        node_sets: named node sets, name -> sorted int array of node indices.
        hex_sets: named element sets, name -> sorted int array of hexahedron indices.
    """

    nodes: np.ndarray
    hexes: np.ndarray
    hex_material: np.ndarray
    node_sets: dict[str, np.ndarray] = field(default_factory=dict)
    hex_sets: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def node_count(self) -> int:
        return int(self.nodes.shape[0])

    @property
    def hex_count(self) -> int:
        return int(self.hexes.shape[0])

    def node_set(self, name: str) -> np.ndarray:
        """Indices of the named node set; a clear error names the unknown set."""
        try:
            return self.node_sets[name]
        except KeyError:
            raise MeshError(f"node set '{name}' does not exist (known: {sorted(self.node_sets)})") from None

    def hex_set(self, name: str) -> np.ndarray:
        """Indices of the named element set; a clear error names the unknown set."""
        try:
            return self.hex_sets[name]
        except KeyError:
            raise MeshError(f"element set '{name}' does not exist (known: {sorted(self.hex_sets)})") from None

    def nodes_where(self, predicate) -> np.ndarray:
        """Indices of nodes whose coordinates satisfy ``predicate(x, y, z) -> bool array``."""
        x, y, z = self.nodes.T
        return np.flatnonzero(predicate(x, y, z))

    def boundary_faces(self, hex_subset: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Faces that belong to exactly one hexahedron (of the subset, if given).

        Returns:
            (faces, owner): node loops [F, 4] (outward, counter-clockwise) and the owning hexahedron [F].
        """
        hex_ids = np.arange(self.hex_count) if hex_subset is None else np.asarray(hex_subset)
        loops = self.hexes[hex_ids][:, HEX_FACES].reshape(-1, 4)
        owner = np.repeat(hex_ids, 6)
        key = np.sort(loops, axis=1)
        _, inverse, counts = np.unique(key, axis=0, return_inverse=True, return_counts=True)
        single = counts[inverse.ravel()] == 1
        return loops[single], owner[single]

    def faces_on_plane(self, axis: int, value: float, tol: float = 1e-6,
                       boundary: tuple[np.ndarray, np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Boundary faces whose four nodes lie on the plane x[axis] = value [m]. ``boundary``: the
        (faces, owner) of :meth:`boundary_faces` if the caller already has them (several planes
        of one mesh), else they are found here."""
        faces, owner = self.boundary_faces() if boundary is None else boundary
        on = np.all(np.abs(self.nodes[faces][:, :, axis] - value) <= tol, axis=1)
        return faces[on], owner[on]


def structured_block(origin, size, divisions) -> tuple[np.ndarray, np.ndarray]:
    """A box of nx × ny × nz hexahedra.

    Args:
        origin: the box's minimum corner [m], (3,).
        size: edge lengths [m], (3,); or per-axis arrays of grid coordinates if ``divisions`` is None.
        divisions: number of elements along x, y, z.

    Returns:
        (nodes [N, 3] [m], hexes [M, 8] in C3D8 order).
    """
    origin = np.asarray(origin, dtype=np.float64)
    size = np.asarray(size, dtype=np.float64)
    div = np.asarray(divisions, dtype=np.int64)
    if origin.shape != (3,) or size.shape != (3,) or div.shape != (3,):
        raise MeshError("structured_block: origin, size and divisions need three entries each")
    if np.any(size <= 0):
        raise MeshError(f"structured_block: size must be positive, got {size.tolist()}")
    if np.any(div < 1):
        raise MeshError(f"structured_block: divisions must be >= 1, got {div.tolist()}")
    axes = [origin[i] + np.linspace(0.0, size[i], div[i] + 1) for i in range(3)]
    return grid_block(*axes)


def grid_block(xs, ys, zs) -> tuple[np.ndarray, np.ndarray]:
    """A box meshed on the tensor grid of strictly increasing coordinates ``xs``, ``ys``, ``zs`` [m]."""
    xs, ys, zs = (np.asarray(a, dtype=np.float64) for a in (xs, ys, zs))
    for name, a in zip("xyz", (xs, ys, zs)):
        if a.ndim != 1 or a.size < 2 or np.any(np.diff(a) <= 0):
            raise MeshError(f"grid_block: {name} coordinates must be strictly increasing, >= 2 values")
    nx, ny, nz = xs.size - 1, ys.size - 1, zs.size - 1
    X, Y, Z = np.meshgrid(xs, ys, zs, indexing="ij")
    nodes = np.stack([X.ravel(), Y.ravel(), Z.ravel()], axis=1)

    def nid(i, j, k):
        return (i * (ny + 1) + j) * (nz + 1) + k

    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    i, j, k = i.ravel(), j.ravel(), k.ravel()
    hexes = np.stack(
        [
            nid(i, j, k), nid(i + 1, j, k), nid(i + 1, j + 1, k), nid(i, j + 1, k),
            nid(i, j, k + 1), nid(i + 1, j, k + 1), nid(i + 1, j + 1, k + 1), nid(i, j + 1, k + 1),
        ],
        axis=1,
    )
    return nodes, hexes


def merge_coincident_nodes(nodes: np.ndarray, hexes: np.ndarray, tol: float = 1e-6):
    """Merge nodes closer than ``tol`` [m] so that separately meshed parts are tied where they touch.

    Returns:
        (merged nodes [N', 3], renumbered hexes [M, 8], old-to-new node map [N]).
    """
    if nodes.shape[0] == 0:
        return nodes, hexes, np.zeros(0, dtype=np.int64)
    key = np.round(nodes / tol).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    # keep the nodes in order of first appearance so numbering stays stable
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    new_index = rank[inverse]
    merged = nodes[first[order]]
    return merged, new_index[hexes], new_index


@dataclass
class HexGeometry:
    """Per-element geometry of one-point hexahedra (computed once; small strain keeps it fixed).

    Attributes:
        volume: element volumes [m³], shape [M].
        b: uniform-gradient vectors b_I = ∂V/∂x_I divided by V (so that ε = sym Σ u_I ⊗ b_I) [1/m],
            shape [M, 8, 3]. This is Flanagan–Belytschko's mean shape-function gradient; it makes the
            one-point element pass the patch test on any hexahedron.
        gamma: Flanagan–Belytschko hourglass vectors γ_α = h_α − (h_α·x_J) b_J (dimensionless),
            shape [M, 4, 8]; orthogonal to every linear field.
        hourglass_x: the hourglass moments y_α = h_α·x = Σ_J h_αJ x_J [m], shape [M, 4, 3]
            (γ_αI = h_αI − y_α·b_I: the element kernel forms γ from them and b, kernels/hex8.py).
        length: characteristic length V / A_max [m] (ABAQUS's choice for the stable step), shape [M].
        shares: ∫N_I dV [m³], shape [M, 8]: the row sums of the consistent mass matrix over ρ.
    """

    volume: np.ndarray
    b: np.ndarray
    gamma: np.ndarray
    hourglass_x: np.ndarray
    length: np.ndarray
    shares: np.ndarray


def hex_geometry(nodes: np.ndarray, hexes: np.ndarray) -> HexGeometry:
    """Volumes, mean gradients, hourglass vectors and characteristic lengths of all hexahedra.

    The mean gradient ∫∂N_I/∂x dV is integrated exactly with 2×2×2 Gauss points (its integrand,
    a cofactor of the Jacobian, is at most quadratic in each parametric coordinate).

    Raises:
        MeshError: if any element is inverted or degenerate (non-positive Jacobian at a Gauss point).
    """
    X = nodes[hexes]  # [M, 8, 3]
    M = X.shape[0]
    vol = np.zeros(M)
    bint = np.zeros((M, 8, 3))
    shares = np.zeros((M, 8))
    min_det = np.full(M, np.inf)
    for g1 in _GAUSS:
        for g2 in _GAUSS:
            for g3 in _GAUSS:
                N, dN = hex_shape_functions(g1, g2, g3)
                J = np.einsum("aj,mai->mij", dN, X)  # J[m, i, j] = ∂x_i/∂ξ_j
                det = np.linalg.det(J)
                min_det = np.minimum(min_det, det)
                Jinv = np.linalg.inv(np.where(det[:, None, None] > 0, J, np.eye(3)))
                dNdx = np.einsum("aj,mji->mai", dN, Jinv)  # ∂N_a/∂x_i
                vol += det
                shares += N[None, :] * det[:, None]
                bint += dNdx * det[:, None, None]
    bad = np.flatnonzero(min_det <= 0)
    if bad.size:
        first = hexes[bad[0]]
        if len(set(first.tolist())) < 8:  # collapsed: nodes merged, not a node-order mistake
            why = ("a node appears twice in it: an edge shorter than the builder's merge tolerance "
                   "(a layer or cell that thin?)")
        else:
            why = "check the C3D8 node order"
        raise MeshError(
            f"{bad.size} inverted or degenerate hexahedra (first: element {bad[0]}, nodes "
            f"{first.tolist()}); {why}"
        )
    b = bint / vol[:, None, None]
    # γ_α = h_α − (h_α · x_i) b_i  (Flanagan & Belytschko 1981, eq. for the stabilisation vectors)
    hx = np.einsum("ak,mki->mai", HEX_HOURGLASS_BASE, X)  # [M, 4, 3]
    gamma = HEX_HOURGLASS_BASE[None] - np.einsum("mai,mki->mak", hx, b)
    faces = X[:, HEX_FACES]  # [M, 6, 4, 3]
    d1 = faces[:, :, 2] - faces[:, :, 0]
    d2 = faces[:, :, 3] - faces[:, :, 1]
    area = 0.5 * np.linalg.norm(np.cross(d1, d2), axis=-1)
    length = vol / area.max(axis=1)
    return HexGeometry(volume=vol, b=b, gamma=gamma, hourglass_x=hx, length=length, shares=shares)


def face_area_vectors(nodes: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area vectors (outward normal × area) [m²] of quadrilateral faces [F, 4], shape [F, 3]."""
    P = nodes[faces]
    return 0.5 * np.cross(P[:, 2] - P[:, 0], P[:, 3] - P[:, 1])
