"""Probe points of the track model: index arrays on the host (no Warp).

* :func:`paper_probe`: the paper's point, the 4th fastener of the 11th slab (1-based, as the
  paper counts): rail, slab, CA mortar (top and bottom, and its element) and base nodes under the
  fastener on the rail centre line, and the fastener's connectors or springs.
* :func:`ca_mortar_profile`: CA mortar nodes and elements from the slab centre to the slab end
  (Figure 18): the slab centre, every fastener on the way and the slab end.
* :func:`probe_point`: any point: the nearest node (of a part, optionally) and the element that
  contains it.
* :func:`point_stress_weights`: an element field (a stress component) at a fixed point of a
  part, as weights over that part's elements: nodal values recovered from the one-point values
  around each node (a linear least-squares patch fit), interpolated with the containing
  element's trilinear shape functions.

Why a point value besides the element value: a one-point element reports its stress at its
centroid, and the centroid of the element "at" a probe moves as the mesh is refined (the CA mortar
element under the fastener has its centroid 0.315, 0.157 and 0.079 m from the fastener in the
coarse, paper and fine presets). The element value then samples different points of the layer on
different meshes, and a refinement study of it mixes mesh error with the sampling position. The
recovered value at a fixed point is one quantity on every mesh.

The CA mortar element "at" a node is one of the (up to four) elements around the vertical line
through it: the one whose centroid is nearest the probe point, ties broken towards the slab centre
and then towards the track centre line, so that the choice is deterministic. All of them are
returned too (``ca_elements``) for averaging.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..mesh import HEX_FACES, Mesh, face_area_vectors, hex_shape_functions

#: A point is inside a hexahedron if it is at most this far outside each face plane [m].
INSIDE_TOL = 1e-9
#: Point-value weights at or below this are rounding of a zero shape value [-].
WEIGHT_FLOOR = 1e-12


@dataclass
class Probe:
    """A user probe: point [m], nearest node and its distance [m], containing element (−1: none)."""

    point: np.ndarray
    node: int
    node_distance: float
    element: int


@dataclass
class PaperProbe:
    """The paper's probe point (ids into the model's node / element / connector arrays).

    Attributes:
        slab, fastener: 1-based slab and fastener numbers; x, y: position [m].
        rail_top_node, rail_foot_node: rail-top centreline node and rail-foot bottom node.
        slab_top_node, ca_top_node, ca_bottom_node, base_top_node: nodes on the vertical line under
            the fastener (ca_top_node is the slab's bottom node, ca_bottom_node the base's top node:
            the layers are tied).
        ca_element, ca_elements: the chosen CA mortar element and all around the line.
        ca_point [m]: the CA mortar's mid-depth point on the line; ca_point_elements,
            ca_point_weights: :func:`point_stress_weights` there (the stress at that fixed point).
        fastener_index: row in TrackInfo.fastener_*; fastener_connectors [P, 3]; vertical_connectors [P]
            (point fastener; empty for the distributed one); fastener_springs [6] and
            vertical_springs [1] (distributed fastener; empty for the point one).
    """

    slab: int
    fastener: int
    x: float
    y: float
    rail_top_node: int
    rail_foot_node: int
    slab_top_node: int
    ca_top_node: int
    ca_bottom_node: int
    base_top_node: int
    ca_element: int
    ca_elements: np.ndarray
    ca_point: np.ndarray
    ca_point_elements: np.ndarray
    ca_point_weights: np.ndarray
    fastener_index: int
    fastener_connectors: np.ndarray
    vertical_connectors: np.ndarray
    fastener_springs: np.ndarray
    vertical_springs: np.ndarray


@dataclass
class CAProfile:
    """CA mortar probes from the slab centre to the slab end (Figure 18).

    Attributes:
        x [m], distance_from_centre [m], top_nodes, bottom_nodes, elements: shape [n] each;
        point_elements, point_weights: per position, :func:`point_stress_weights` at the CA
            mortar's mid-depth there (lists of n arrays);
        labels: "centre", "fastener k" (1-based), "end".
    """

    slab: int
    y: float
    x: np.ndarray
    distance_from_centre: np.ndarray
    top_nodes: np.ndarray
    bottom_nodes: np.ndarray
    elements: np.ndarray
    point_elements: list
    point_weights: list
    labels: list


def _mesh(model_or_mesh) -> Mesh:
    return model_or_mesh if isinstance(model_or_mesh, Mesh) else model_or_mesh.mesh


def nearest_node(mesh: Mesh, point, nodes: np.ndarray | None = None) -> tuple[int, float]:
    """Nearest node to ``point`` [m] (among ``nodes`` if given) and its distance [m]."""
    ids = np.arange(mesh.node_count) if nodes is None else np.asarray(nodes)
    d = np.linalg.norm(mesh.nodes[ids] - np.asarray(point, dtype=np.float64), axis=1)
    k = int(np.argmin(d))
    return int(ids[k]), float(d[k])


def containing_element(mesh: Mesh, point, hexes: np.ndarray | None = None) -> int:
    """The hexahedron containing ``point`` [m] (among ``hexes`` if given), −1 if none.

    Exact for hexahedra with planar faces (all of the track mesh: extrusions of plane quads and
    boxes): the point is inside if it lies behind all six face planes. On a shared face or node
    the lowest element index wins.
    """
    p = np.asarray(point, dtype=np.float64)
    ids = np.arange(mesh.hex_count) if hexes is None else np.asarray(hexes)
    X = mesh.nodes[mesh.hexes[ids]]
    box = np.all((X.min(axis=1) - 1e-9 <= p) & (p <= X.max(axis=1) + 1e-9), axis=1)
    for e in ids[box]:
        faces = mesh.hexes[e][HEX_FACES]
        n = face_area_vectors(mesh.nodes, faces)
        c = mesh.nodes[faces].mean(axis=1)
        if np.all(np.einsum("fi,fi->f", n, p - c) <= INSIDE_TOL * np.linalg.norm(n, axis=1)):
            return int(e)
    return -1


#: Newton step [-] below which natural_coordinates has converged (see there)
XI_STEP_TOL = 1e-10


def natural_coordinates(corners: np.ndarray, point, iterations: int = 30) -> np.ndarray:
    """Parametric coordinates (ξ, η, ζ) of ``point`` [m] in the hexahedron with ``corners`` [8, 3]
    [m] (C3D8 order): Newton's method on the trilinear map (exact in one step for a box).

    Converged when a step is below ``XI_STEP_TOL``: Newton converges quadratically, so the error
    after such a step is far smaller still, while a tighter bound would fall under the float64
    rounding of ξ itself for a small element far from the origin (x ≈ 52 m over a 20 mm cell
    resolves ξ to only ~1e-13).
    """
    p = np.asarray(point, dtype=np.float64)
    xi = np.zeros(3)
    for _ in range(iterations):
        N, dN = hex_shape_functions(*xi)
        r = N @ corners - p
        step = np.linalg.solve(corners.T @ dN, r)
        xi -= step
        if np.max(np.abs(step)) < XI_STEP_TOL:
            return xi
    raise ValueError(f"natural_coordinates: Newton did not converge for point {p.tolist()} m "
                     f"(last step {np.max(np.abs(step)):.3g}); is the element inverted?")


def nodal_fit_weights(centroids: np.ndarray, node) -> np.ndarray:
    """Weights w_e over the elements around a node (their centroids [m], shape [n, 3]) such that
    Σ w_e σ_e is the value at ``node`` [m] of the least-squares linear fit σ ≈ a + b·(x − node)
    through the centroid values (the linear patch fit of superconvergent patch recovery).

    Directions along which the centroids do not spread (one layer of elements at a material
    interface, a row at the model's edge) are left out of the fit: the value is constant along
    them, so nothing is extrapolated. Linear fields are reproduced along the other directions on
    any cell sizes; the weights sum to 1.
    """
    d = np.asarray(centroids, dtype=np.float64) - np.asarray(node, dtype=np.float64)
    spread = np.ptp(d, axis=0)
    active = spread > 1e-9 * max(float(spread.max()), 1e-30)
    A = np.column_stack([np.ones(len(d)), d[:, active]])
    return np.linalg.pinv(A)[0]


def point_stress_weights(model_or_mesh, point, part: str = "ca_mortar") -> tuple[np.ndarray, np.ndarray]:
    """Weights w_e over elements e of ``part`` such that Σ w_e σ_e is the recovered value at
    ``point`` [m] of a one-point element field σ (e.g. a stress component).

    The recovery: each node a of the element containing the point gets the value at a of the
    linear least-squares fit through the one-point values of the ``part`` elements around it
    (:func:`nodal_fit_weights`; only elements of ``part``: at a material interface the other
    material's stress is not fitted in); the point value is Σ_a N_a(ξ) σ̄_a with the trilinear
    shape functions N_a at the point's parametric coordinates. A linear field is reproduced on
    any cell sizes (along the directions the patches span); the weights sum to 1. A plain or
    volume-weighted mean of the elements around a node would not be: between a short and a long
    cell it leans to the long cell's centroid, the farther one.

    Returns:
        (elements, weights): sorted element indices [n] and their weights [n] [-].

    Raises:
        ValueError: if no element of ``part`` contains the point.
    """
    mesh = _mesh(model_or_mesh)
    hexes = mesh.hex_set(part)
    e0 = containing_element(mesh, point, hexes)
    if e0 < 0:
        raise ValueError(f"point {np.asarray(point).tolist()} m lies in no {part} element")
    N, _ = hex_shape_functions(*natural_coordinates(mesh.nodes[mesh.hexes[e0]], point))
    weights: dict[int, float] = {}
    for a, n_a in zip(mesh.hexes[e0], N):
        around = _elements_at_node(mesh, hexes, a)
        fit = nodal_fit_weights(mesh.nodes[mesh.hexes[around]].mean(axis=1), mesh.nodes[a])
        for e, w in zip(around, fit):
            weights[int(e)] = weights.get(int(e), 0.0) + n_a * w
    # a point on a face or a node line has shape values of 0 at the far nodes (rounding: ~1e-15),
    # and a symmetric patch fits some elements with weight 0: those elements do not contribute
    ids = np.array([e for e in sorted(weights) if abs(weights[e]) > WEIGHT_FLOOR], dtype=np.int64)
    w = np.array([weights[int(e)] for e in ids])
    return ids, w / w.sum()


def probe_point(model_or_mesh, point, part: str | None = None) -> Probe:
    """The nearest node and the containing element of ``point`` [m], within ``part`` if given."""
    mesh = _mesh(model_or_mesh)
    nodes = mesh.node_set(part) if part else None
    hexes = mesh.hex_set(part) if part else None
    n, d = nearest_node(mesh, point, nodes)
    return Probe(point=np.asarray(point, dtype=np.float64), node=n, node_distance=d,
                 element=containing_element(mesh, point, hexes))


def _node_on(mesh: Mesh, part: str, x: float, y: float, z: float, tol: float = 1e-5) -> int:
    n, d = nearest_node(mesh, (x, y, z), mesh.node_set(part))
    if d > tol:
        raise ValueError(f"no {part} node at ({x:.4f}, {y:.4f}, {z:.4f}) m (nearest {d:.3g} m away)")
    return n


def _elements_at_node(mesh: Mesh, hexes: np.ndarray, node: int) -> np.ndarray:
    """The elements among ``hexes`` that have ``node`` as a corner."""
    return hexes[np.any(mesh.hexes[hexes] == node, axis=1)]


def _ca_elements_at(mesh: Mesh, top_node: int, x_centre: float, point) -> tuple[int, np.ndarray]:
    around = _elements_at_node(mesh, mesh.hex_set("ca_mortar"), top_node)
    if around.size == 0:
        raise ValueError(f"node {top_node} touches no CA mortar element")
    c = mesh.nodes[mesh.hexes[around]].mean(axis=1)
    d = np.round(np.linalg.norm(c - np.asarray(point), axis=1), 9)
    key = np.lexsort((np.abs(c[:, 1]), np.abs(c[:, 0] - x_centre), d))
    return int(around[key[0]]), np.sort(around)


def paper_probe(model_or_mesh, info, slab: int = 11, fastener: int = 4, rail: int = -1) -> PaperProbe:
    """The paper's probe: ``fastener``-th fastener (1-based) of the ``slab``-th slab (1-based) on
    ``rail`` (index into info.rails; default the rail at y > 0)."""
    g = info.geometry
    if not (1 <= slab <= g.slab_count):
        raise ValueError(f"slab = {slab} is outside [1, {g.slab_count}]")
    if not (1 <= fastener <= g.fasteners_per_slab):
        raise ValueError(f"fastener = {fastener} is outside [1, {g.fasteners_per_slab}]")
    mesh = _mesh(model_or_mesh)
    ri = range(len(info.rails))[rail]
    rl = info.rails[ri]
    row = np.flatnonzero((info.fastener_rail == ri) & (info.fastener_slab == slab - 1)
                         & (info.fastener_position == fastener - 1))
    k = int(row[0])
    x, y = float(info.fastener_x[k]), rl.y
    x_centre = 0.5 * (g.slab_x0[slab - 1] + g.slab_x1[slab - 1])
    ca_top = _node_on(mesh, "ca_mortar", x, y, g.z_ca_top)
    mid = np.array([x, y, 0.5 * (g.z_base_top + g.z_ca_top)])
    el, around = _ca_elements_at(mesh, ca_top, x_centre, mid)
    point_el, point_w = point_stress_weights(mesh, mid, "ca_mortar")
    return PaperProbe(
        slab=slab, fastener=fastener, x=x, y=y,
        rail_top_node=_node_on(mesh, "rail", x, y, g.z_rail_top),
        rail_foot_node=_node_on(mesh, "rail", x, y, g.z_rail_bottom),
        slab_top_node=_node_on(mesh, "slab", x, y, g.z_slab_top),
        ca_top_node=ca_top, ca_bottom_node=_node_on(mesh, "ca_mortar", x, y, g.z_base_top),
        base_top_node=_node_on(mesh, "base", x, y, g.z_base_top),
        ca_element=el, ca_elements=around, ca_point=mid, ca_point_elements=point_el,
        ca_point_weights=point_w, fastener_index=k,
        fastener_connectors=info.fastener_connectors[k], vertical_connectors=info.fastener_connectors[k, :, 2],
        fastener_springs=info.fastener_springs[k], vertical_springs=info.fastener_springs[k, 2:3],
    )


def ca_mortar_profile(model_or_mesh, info, slab: int = 11, y: float | None = None, towards: str = "end") -> CAProfile:
    """CA mortar probes on slab ``slab`` (1-based) at lateral position ``y`` [m] (default the rail
    centre at y > 0) from the slab centre to its far (``"end"``, larger x) or near (``"start"``) end:
    the slab centre (when the mesh has a node line there), each fastener and the slab end."""
    g = info.geometry
    if not (1 <= slab <= g.slab_count):
        raise ValueError(f"slab = {slab} is outside [1, {g.slab_count}]")
    if towards not in ("end", "start"):
        raise ValueError(f"towards = {towards!r} is not 'end' or 'start'")
    mesh = _mesh(model_or_mesh)
    y = info.rails[-1].y if y is None else float(y)
    x0, x1 = g.slab_x0[slab - 1], g.slab_x1[slab - 1]
    xc = 0.5 * (x0 + x1)
    fx = g.fastener_x[slab - 1]
    if towards == "end":
        sel = np.flatnonzero(fx > xc)
        xs, labels, x_end = fx[sel], [f"fastener {i + 1}" for i in sel], x1
    else:
        sel = np.flatnonzero(fx < xc)[::-1]
        xs, labels, x_end = fx[sel], [f"fastener {i + 1}" for i in sel], x0
    ca_nodes = mesh.node_set("ca_mortar")
    top = mesh.nodes[ca_nodes]
    top_ids = ca_nodes[(np.abs(top[:, 2] - g.z_ca_top) < 1e-5) & (np.abs(top[:, 1] - y) < 1e-5)]
    if top_ids.size == 0:
        raise ValueError(f"no CA mortar node line at y = {y} m")
    line_x = mesh.nodes[top_ids, 0]
    has_centre = bool(np.min(np.abs(line_x - xc)) < 1e-6)  # no node line there when the preset has
    px = np.concatenate([[xc] if has_centre else [], xs, [x_end]])  # an odd number of cells per fastener
    labels = (["centre"] if has_centre else []) + labels + ["end"]
    tops, bottoms, elems, point_el, point_w = [], [], [], [], []
    zmid = 0.5 * (g.z_base_top + g.z_ca_top)
    for x in px:
        t = _node_on(mesh, "ca_mortar", x, y, g.z_ca_top)
        tops.append(t)
        bottoms.append(_node_on(mesh, "ca_mortar", x, y, g.z_base_top))
        elems.append(_ca_elements_at(mesh, t, xc, (x, y, zmid))[0])
        # the slab end's point lies on the CA mortar's end face: the element behind it holds it
        pe, pw = point_stress_weights(mesh, (x, y, zmid), "ca_mortar")
        point_el.append(pe)
        point_w.append(pw)
    return CAProfile(slab=slab, y=y, x=px, distance_from_centre=np.abs(px - xc), top_nodes=np.array(tops),
                     bottom_nodes=np.array(bottoms), elements=np.array(elems), point_elements=point_el,
                     point_weights=point_w, labels=labels)
