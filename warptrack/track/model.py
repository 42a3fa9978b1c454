"""Build the CRTS I track model: parts, ties, fasteners, supports and boundaries -> Model + TrackInfo.

Supports and boundaries:

* **Rail**: a separate hexahedral part ``fastener_height`` above the slab, carried only by the
  fastener connectors (no continuum contact with the slab). Its two ends have the longitudinal
  DOF fixed.
* **Fasteners** (``fastener_model``): one spring–dashpot set per rail seat.
  ``"distributed"`` (default): the rail pad as a uniform elastic layer between two distributing
  couplings (warptrack/springs.py): on the rail, the foot bottom over the pad length
  (``rail_pad_length`` × foot width); on the slab, the base plate's footprint
  (``baseplate_length`` × ``baseplate_width``), each with the consistent weights of a uniform
  pressure. Six multi-point springs join the two ends' translations (x, y, z: the fastener's
  longitudinal, lateral and vertical stiffness and damping) and rotations (roll, pitch, yaw: the
  same pad's k b²/12 and k L²/12 over its width b and length L). The load reaches rail and slab as
  a pressure over the fastener's real footprint, so the displacement under it converges with the
  mesh; a point load indents a solid without bound (benchmarks/NOTES.md §12).
  ``"point"``: node pairs between rail-foot bottom nodes and the slab-top nodes right below them
  (same x, y), spread over three pairs across the foot (rail centre and ± ``fastener_spread``)
  with weights 1/4, 1/2, 1/4, which also gives the rail a roll support; ``fastener_spread=0``
  uses a single pair. Each pair has three connectors (x, y, z) with the fastener's longitudinal,
  lateral and vertical stiffness and damping times the pair's weight.
* **Layers** (slab, CA mortar, base, subgrade layers, lug boss on the base) are tied by shared
  nodes. Where the subgrade has its own, coarser plan grid (``MeshPreset.subgrade_lateral_step``
  > 1, the presets), the base's bottom nodes that are not subgrade nodes are tied to the
  subgrade's top faces by penalty springs (three per node, x, y and z: d = u_node − Σ N_i u_i
  with the face's bilinear shape functions N_i at the node), of stiffness ``tie_penalty`` ×
  E A / h of the base cell above the node (its plan tributary area A and height h): the tie is
  1/``tie_penalty`` as compliant as that concrete cell, far stiffer than the soil it bears on.
  The lug boss is not connected to the slab (the resin ring is a void) unless ``ring="soft"``.
* **Ends** x = 0 and x = L of the base, the subgrade and the lug bosses: x displacement fixed
  (symmetric constraint).
* **Bottom**: absorbing (Lysmer–Kuhlemeyer dashpots) with, by default, the springs of the
  viscous-spring artificial boundary, K = α G / d (α_N = 1.33, α_T = 0.67, d the distance from
  the rail top to the boundary; typical values of that boundary), which hold the gravity preload
  that dashpots alone would let drift (NOTES.md).
* **Lateral sides** of the subgrade: ``"absorbing"`` (as the bottom), ``"roller"`` (y fixed),
  ``"fixed"`` or ``"free"``.
* **Half model**: y >= 0 with the symmetry plane y = 0 (y displacement fixed), one rail.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..builder import HourglassSettings, ModelBuilder
from ..springs import bilinear_weights, coupling_rows, rectangle_weights
from .geometry import TrackGeometry
from .materials import TrackMaterials, track_materials
from .mesh import MeshCheck, MeshPreset, TrackMesh, build_track_mesh, check_element_size, get_preset
from .mesh import TAG_SUBGRADE
from .mesh import quad_areas as _quad_areas

LATERAL_MODES = ("absorbing", "roller", "fixed", "free")
FASTENER_MODELS = ("distributed", "point")

#: Part names of the track model (element and node sets of these names exist in the mesh).
PART_NAMES = ("rail", "slab", "ca_mortar", "lug_boss", "base", "subgrade_surface", "subgrade_bottom",
              "subgrade_body")


@dataclass(frozen=True, kw_only=True)
class TrackOptions:
    """Modelling options of the track model.

    Attributes:
        half_model: True: y >= 0 with a symmetry plane at y = 0 and one rail; False: full width.
        ring: resin ring around the lug boss: ``"gap"`` (void) or ``"soft"`` (resin layer).
        fastener_vertical_stiffness: per fastener (one rail seat) [N/m] (5e7 = 50 kN/mm, Table 6).
        fastener_vertical_damping: per fastener [N·s/m] (7.5e4, Zhai; NOTES.md).
        fastener_lateral_stiffness, fastener_longitudinal_stiffness: per fastener [N/m]
            (3e7 and 2e7, typical; not in the paper).
        fastener_lateral_damping, fastener_longitudinal_damping: per fastener [N·s/m] (7.5e4, typical).
        fastener_model: ``"distributed"`` (default: pad and base-plate footprints) or
            ``"point"`` (node pairs under the rail centre line); see the module docstring.
        fastener_spread: lateral offset of the outer node pairs from the rail centre [m] (point
            fastener; it also places the mesh's y lines at the foot edges);
            None: half the foot width; 0: a single node pair per fastener.
        lateral_boundary: subgrade sides: "absorbing", "roller", "fixed" or "free".
        absorbing_springs: add the viscous-spring boundary's springs to the absorbing faces.
        spring_alpha_normal, spring_alpha_tangential: α_N, α_T of K = α G / d [-].
        spring_distance: d [m]; None: from the rail top to the bottom of the model.
        mesh_check: the element-size check (warns when too coarse).
        hourglass: hourglass settings passed to ``finalize``.
        merge_tolerance: nodes closer than this are merged (tied) [m].
        tie_penalty: stiffness of the base–subgrade tie springs as a multiple of the axial
            stiffness E A / h of the base cell above each tied node [-] (only with
            ``MeshPreset.subgrade_lateral_step`` > 1; module docstring). 100 (default): the tie
            adds 1 % of one concrete cell's compliance, and the track's static response moved
            by < 0.003 % from 100 to 1000 (paper preset on an earlier subgrade grid, 5 slabs,
            README "Mesh convergence"); its own frequency, about √(2·100) c/h for the cell
            height h and wave speed c, stays below the rail cells': the presets' time step is
            unchanged (the solver's stable_dt counts it).
    """

    half_model: bool = True
    ring: str = "gap"
    fastener_vertical_stiffness: float = 5.0e7
    fastener_vertical_damping: float = 7.5e4
    fastener_lateral_stiffness: float = 3.0e7
    fastener_lateral_damping: float = 7.5e4
    fastener_longitudinal_stiffness: float = 2.0e7
    fastener_longitudinal_damping: float = 7.5e4
    fastener_model: str = "distributed"
    fastener_spread: float | None = None
    lateral_boundary: str = "absorbing"
    absorbing_springs: bool = True
    spring_alpha_normal: float = 1.33
    spring_alpha_tangential: float = 0.67
    spring_distance: float | None = None
    mesh_check: MeshCheck = field(default_factory=MeshCheck)
    hourglass: HourglassSettings | None = None
    merge_tolerance: float = 1e-6
    tie_penalty: float = 100.0

    def __post_init__(self):
        if self.fastener_vertical_stiffness <= 0 or not math.isfinite(self.fastener_vertical_stiffness):
            raise ValueError(f"TrackOptions.fastener_vertical_stiffness = {self.fastener_vertical_stiffness} "
                             "is outside (0, inf) N/m")
        for n in ("fastener_vertical_damping", "fastener_lateral_stiffness", "fastener_lateral_damping",
                  "fastener_longitudinal_stiffness", "fastener_longitudinal_damping",
                  "spring_alpha_normal", "spring_alpha_tangential"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"TrackOptions.{n} = {v} is outside [0, inf)")
        if self.fastener_model not in FASTENER_MODELS:
            raise ValueError(f"TrackOptions.fastener_model = {self.fastener_model!r} is not one of {FASTENER_MODELS}")
        if self.lateral_boundary not in LATERAL_MODES:
            raise ValueError(f"TrackOptions.lateral_boundary = {self.lateral_boundary!r} is not one of {LATERAL_MODES}")
        if self.ring not in ("gap", "soft"):
            raise ValueError(f"TrackOptions.ring = {self.ring!r} is not one of ('gap', 'soft')")
        if self.spring_distance is not None and not self.spring_distance > 0:
            raise ValueError(f"TrackOptions.spring_distance = {self.spring_distance} is outside (0, inf) m")
        if not (math.isfinite(self.tie_penalty) and 0.1 <= self.tie_penalty <= 1e4):
            raise ValueError(f"TrackOptions.tie_penalty = {self.tie_penalty} is outside [0.1, 1e4]")
        if not (0 < self.merge_tolerance < 1e-3):
            raise ValueError(f"TrackOptions.merge_tolerance = {self.merge_tolerance} is outside (0, 1e-3) m")


@dataclass
class RailLine:
    """The rail-top centreline of one rail (the wheel's contact line).

    Attributes:
        y: rail centre [m]; z: rail top [m]; x: sorted node x [m], shape [n]; nodes: their ids [n].
    """

    y: float
    z: float
    x: np.ndarray
    nodes: np.ndarray


@dataclass
class TrackInfo:
    """What the solver, the vehicle coupling and the probes need to know about the track model.

    Attributes:
        geometry, preset, options: as built.
        node_sets, hex_sets: part name -> node / element ids (the parts of :data:`PART_NAMES`, plus
            ``resin_ring`` with ``ring="soft"``).
        rails: one :class:`RailLine` per rail (half model: the rail at y > 0; full: y < 0, y > 0).
        fastener_x [m], fastener_rail (index into ``rails``), fastener_slab (0-based),
        fastener_position (0-based on its slab): shape [F], F = rails × slabs × fasteners per slab,
            sorted by rail, then x.
        fastener_rail_nodes, fastener_slab_nodes: node pairs of the point fastener, shape [F, P]
            (P = 0 for the distributed one).
        fastener_weights: share of each pair, shape [P], sums to 1.
        fastener_connectors: connector ids of the point fastener, shape [F, P, 3] (x, y, z).
        fastener_springs: spring ids of the distributed fastener, shape [F, 6] (x, y, z, roll,
            pitch, yaw; −1 where that stiffness and damping are 0), or shape [F, 0].
        fastener_rail_footprint, fastener_slab_footprint: the distributed fastener's coupling
            nodes and weights (Σ = 1) on the rail foot and the slab top, [(ids, weights)] per
            fastener (empty for the point fastener).
        boss_area_deficit: relative area deficit of the lug-boss polygon against π r² [-].
        end_nodes, rail_end_nodes, symmetry_nodes: nodes with fixed DOFs.
        absorbing_face_count: faces on the absorbing boundary.
        tie_nodes: the base's bottom nodes tied to the subgrade's top faces, shape [T];
            tie_springs: their spring ids, shape [T, 3] (x, y, z; −1 where every node of that
            axis is fixed: the symmetry plane, the ends). Empty when the subgrade shares the plan.
        mesh_findings: the element-size check's findings (also warned).
    """

    geometry: TrackGeometry
    preset: MeshPreset
    options: TrackOptions
    node_sets: dict
    hex_sets: dict
    rails: list
    fastener_x: np.ndarray
    fastener_rail: np.ndarray
    fastener_slab: np.ndarray
    fastener_position: np.ndarray
    fastener_rail_nodes: np.ndarray
    fastener_slab_nodes: np.ndarray
    fastener_weights: np.ndarray
    fastener_connectors: np.ndarray
    fastener_springs: np.ndarray
    fastener_rail_footprint: list
    fastener_slab_footprint: list
    boss_area_deficit: float
    end_nodes: np.ndarray
    rail_end_nodes: np.ndarray
    symmetry_nodes: np.ndarray
    absorbing_face_count: int
    mesh_findings: list
    track_mesh: TrackMesh | None = None
    tie_nodes: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    tie_springs: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), dtype=np.int64))

    @property
    def fastener_count(self) -> int:
        return int(self.fastener_x.shape[0])


class NodeLocator:
    """Nodes at given points (exact to a tolerance) on a fixed node array [m] (N, 3)."""

    def __init__(self, nodes: np.ndarray):
        from scipy.spatial import cKDTree

        self.nodes = nodes
        self.tree = cKDTree(nodes)

    def at(self, points, tol: float = 1e-5) -> np.ndarray:
        """Ids of the nodes at ``points`` [m] (n, 3); a clear error for a point with no node."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        d, i = self.tree.query(pts)
        if np.any(d > tol):
            k = int(np.argmax(d))
            raise ValueError(f"no node at {pts[k].tolist()} (nearest {d[k]:.3g} m away)")
        return i.astype(np.int64)


def _resolve(geometry, materials, preset, options):
    geometry = geometry or TrackGeometry()
    options = options or TrackOptions()
    preset = get_preset(preset)
    if materials is None:
        materials = track_materials()
    if not isinstance(materials, TrackMaterials):
        raise TypeError("materials must be a warptrack.track.materials.TrackMaterials")
    return geometry, materials, preset, options


def track_hex_count(geometry: TrackGeometry | None = None, preset="paper", options: TrackOptions | None = None) -> int:
    """Number of hexahedra of a track model, from the host mesh only (no merge, no upload)."""
    geometry = geometry or TrackGeometry()
    options = options or TrackOptions()
    tm = build_track_mesh(geometry, preset, half=options.half_model, fastener_spread=options.fastener_spread,
                          ring=options.ring)
    return tm.hex_count


def build_track_builder(geometry: TrackGeometry | None = None, materials: TrackMaterials | None = None,
                        preset="coarse", options: TrackOptions | None = None):
    """The :class:`~warptrack.builder.ModelBuilder` of the track model, ready to ``finalize``
    (more connectors, loads or point masses may still be added). Returns (builder, TrackInfo)."""
    geometry, materials, preset, options = _resolve(geometry, materials, preset, options)
    g = geometry
    tm = build_track_mesh(g, preset, half=options.half_model, fastener_spread=options.fastener_spread,
                          ring=options.ring)
    b = ModelBuilder(merge_tolerance=options.merge_tolerance)
    mats = materials.by_part()
    mid = {}

    def material(name):
        key = "resin" if name == "resin_ring" else name
        if key not in mid:
            mid[key] = b.add_material(mats[key])
        return mid[key]

    for name, nodes, hexes in tm.parts:
        b.add_hexes(name, nodes, hexes, material(name))
    for _, boxes in tm.rail_blocks:
        for xs, ys, zs in boxes:
            b.add_grid_block("rail", xs, ys, zs, material("rail"))
    mesh = b.mesh
    loc = NodeLocator(mesh.nodes)
    tol = 10 * options.merge_tolerance
    boundary = mesh.boundary_faces()  # found once: the footprint surfaces and absorbing planes use it

    # rails: contact lines
    rails = []
    rail_nodes = mesh.node_set("rail")
    for y, _ in tm.rail_blocks:
        p = mesh.nodes[rail_nodes]
        on = rail_nodes[(np.abs(p[:, 1] - y) < tol) & (np.abs(p[:, 2] - g.z_rail_top) < tol)]
        order = np.argsort(mesh.nodes[on, 0])
        rails.append(RailLine(y=float(y), z=g.z_rail_top, x=mesh.nodes[on[order], 0].copy(), nodes=on[order]))

    # fasteners
    s = g.rail_foot_width / 2 if options.fastener_spread is None else float(options.fastener_spread)
    point = options.fastener_model == "point"
    if not point:  # no node pairs
        offsets, weights = np.zeros(0), np.zeros(0)
    elif s > 0:
        offsets, weights = np.array([-s, 0.0, s]), np.array([0.25, 0.5, 0.25])
    else:
        offsets, weights = np.zeros(1), np.ones(1)
    k_axes = (options.fastener_longitudinal_stiffness, options.fastener_lateral_stiffness,
              options.fastener_vertical_stiffness)
    c_axes = (options.fastener_longitudinal_damping, options.fastener_lateral_damping,
              options.fastener_vertical_damping)
    fx = g.fastener_x
    nf = fx.size
    f_x, f_rail, f_slab, f_pos, f_rn, f_sn, f_con, f_spr = [], [], [], [], [], [], [], []
    rail_fp, slab_fp = [], []
    if not point:
        rail_faces = _faces_of(mesh, "rail", 2, g.z_rail_bottom, tol, boundary)
        slab_faces = _faces_of(mesh, "slab", 2, g.z_slab_top, tol, boundary)
    for ri, rl in enumerate(rails):
        xx = fx.ravel()
        P = len(offsets)
        pts_y = rl.y + offsets
        rail_pts = np.stack([np.repeat(xx, P), np.tile(pts_y, nf), np.full(nf * P, g.z_rail_bottom)], axis=1)
        slab_pts = rail_pts.copy()
        slab_pts[:, 2] = g.z_slab_top
        rn = loc.at(rail_pts).reshape(nf, P)
        sn = loc.at(slab_pts).reshape(nf, P)
        con = np.zeros((nf, P, 3), dtype=np.int64)
        for f in range(nf):
            for p in range(P):
                for ax in range(3):
                    con[f, p, ax] = b.add_connector(int(rn[f, p]), int(sn[f, p]), stiffness=k_axes[ax] * weights[p],
                                                    damping=c_axes[ax] * weights[p], axis=ax)
        spr = np.zeros((nf, 0 if point else 6), dtype=np.int64)
        for f in range(0 if point else nf):
            rail_end = _footprint(mesh.nodes, rail_faces, xx[f], rl.y, g.rail_pad_length, g.rail_foot_width,
                                  "rail pad")
            slab_end = _footprint(mesh.nodes, slab_faces, xx[f], rl.y, g.baseplate_length, g.baseplate_width,
                                  "base plate")
            rail_fp.append(rail_end)
            slab_fp.append(slab_end)
            spr[f] = _add_distributed_fastener(b, mesh.nodes, rail_end, slab_end, k_axes, c_axes, g)
        f_x.append(xx)
        f_rail.append(np.full(nf, ri))
        f_slab.append(np.repeat(np.arange(g.slab_count), g.fasteners_per_slab))
        f_pos.append(np.tile(np.arange(g.fasteners_per_slab), g.slab_count))
        f_rn.append(rn)
        f_sn.append(sn)
        f_con.append(con)
        f_spr.append(spr)

    tie_nodes, tie_springs = _tie_base_to_subgrade(b, mesh, tm, loc, options, mats["base"].youngs_modulus, tol)

    # supports
    x, y, z = mesh.nodes.T
    at_end = (np.abs(x) < tol) | (np.abs(x - g.length) < tol)
    bed = np.zeros(mesh.node_count, dtype=bool)
    for name in ("base", "subgrade_surface", "subgrade_bottom", "subgrade_body", "lug_boss"):
        bed[mesh.node_set(name)] = True
    end_nodes = np.flatnonzero(at_end & bed)
    b.fix(end_nodes, dofs=(0,))
    is_rail = np.zeros(mesh.node_count, dtype=bool)
    is_rail[rail_nodes] = True
    rail_end_nodes = np.flatnonzero(at_end & is_rail)
    b.fix(rail_end_nodes, dofs=(0,))
    symmetry_nodes = b.add_symmetry_plane(1, 0.0) if options.half_model else np.zeros(0, dtype=np.int64)

    # absorbing boundaries
    d = options.spring_distance or (g.z_rail_top - g.z_bottom)
    faces = 0

    def absorbing(axis, value):
        fl, owner = mesh.faces_on_plane(axis, value, tol, boundary)
        n = 0
        for m in np.unique(mesh.hex_material[owner]):
            sel = mesh.hex_material[owner] == m
            G = b.materials[m].shear_modulus if options.absorbing_springs else 0.0
            n += b.add_absorbing_faces(fl[sel], owner[sel], options.spring_alpha_normal * G / d,
                                       options.spring_alpha_tangential * G / d)
        return n

    faces += absorbing(2, g.z_bottom)
    sides = [g.subgrade_width / 2] if options.half_model else [-g.subgrade_width / 2, g.subgrade_width / 2]
    for ys in sides:
        if options.lateral_boundary == "absorbing":
            faces += absorbing(1, ys)
        elif options.lateral_boundary == "roller":
            b.fix(np.flatnonzero(np.abs(y - ys) < tol), dofs=(1,))
        elif options.lateral_boundary == "fixed":
            b.fix(np.flatnonzero(np.abs(y - ys) < tol), dofs=(0, 1, 2))

    parts = [n for n, _, _ in tm.parts] + ["rail"]
    findings = check_element_size(mesh, {n: mats["resin" if n == "resin_ring" else n] for n in parts},
                                  options.mesh_check)
    info = TrackInfo(
        geometry=g, preset=preset, options=options,
        node_sets={n: mesh.node_set(n) for n in parts}, hex_sets={n: mesh.hex_set(n) for n in parts},
        rails=rails,
        fastener_x=np.concatenate(f_x), fastener_rail=np.concatenate(f_rail),
        fastener_slab=np.concatenate(f_slab), fastener_position=np.concatenate(f_pos),
        fastener_rail_nodes=np.concatenate(f_rn), fastener_slab_nodes=np.concatenate(f_sn),
        fastener_weights=weights, fastener_connectors=np.concatenate(f_con),
        fastener_springs=np.concatenate(f_spr), fastener_rail_footprint=rail_fp,
        fastener_slab_footprint=slab_fp,
        boss_area_deficit=tm.boss_area_deficit, end_nodes=end_nodes, rail_end_nodes=rail_end_nodes,
        symmetry_nodes=symmetry_nodes, absorbing_face_count=faces, mesh_findings=findings, track_mesh=tm,
        tie_nodes=tie_nodes, tie_springs=tie_springs,
    )
    return b, info


def _tie_base_to_subgrade(b, mesh, tm: TrackMesh, loc: NodeLocator, options: TrackOptions, youngs_modulus: float,
                          tol: float):
    """Penalty springs from the base's bottom nodes that are not subgrade nodes to the subgrade's
    top faces (module docstring); nothing when the subgrade shares the track bed's plan.
    ``youngs_modulus``: the base's E [Pa]. Returns (tied nodes [T], spring ids [T, 3])."""
    none = np.zeros(0, dtype=np.int64), np.zeros((0, 3), dtype=np.int64)
    xs, ys = tm.subgrade_x_lines, tm.subgrade_y_lines
    if xs is None:
        return none
    g = tm.geometry
    # the base's plan cells give each bottom node its tributary area (a quarter of each cell)
    plan_nodes = tm.plan_nodes
    quads = tm.plan_quads[tm.plan_tags != TAG_SUBGRADE]  # the base's cells
    area = np.zeros(len(plan_nodes))
    a4 = np.abs(_quad_areas(plan_nodes, quads)) / 4.0
    np.add.at(area, quads.ravel(), np.repeat(a4, 4))
    used = np.unique(quads)
    on_base = loc.at(np.column_stack([plan_nodes[used], np.zeros(len(used))]))
    subgrade = np.zeros(mesh.node_count, dtype=bool)
    subgrade[mesh.node_set("subgrade_surface")] = True
    hang = ~subgrade[on_base]
    nodes, pts, trib = on_base[hang], plan_nodes[used][hang], area[used][hang]
    if len(nodes) == 0:
        return none
    h = g.base_thickness / tm.preset.base_cells_z
    k = options.tie_penalty * youngs_modulus * trib / h
    ci, cj, weight = bilinear_weights(xs, ys, pts)
    master = loc.at(np.column_stack([xs[ci].ravel(), ys[cj].ravel(), np.zeros(ci.size)])).reshape(ci.shape)
    fixed = np.stack([(np.abs(pts[:, 0]) < tol) | (np.abs(pts[:, 0] - g.length) < tol),
                      (np.abs(pts[:, 1]) < tol) & options.half_model, np.zeros(len(nodes), dtype=bool)], axis=1)
    springs = np.full((len(nodes), 3), -1, dtype=np.int64)
    for t in range(len(nodes)):
        # an axis fixed at the node (the ends, the symmetry plane) is fixed at its face's nodes too
        axes = np.flatnonzero(~fixed[t])
        springs[t, axes] = b.add_tie(nodes[t], master[t], weight[t], float(k[t]), axes=axes)
    return nodes, springs


def _faces_of(mesh, part: str, axis: int, value: float, tol: float, boundary=None) -> np.ndarray:
    """Boundary faces (F, 4) of ``part``'s elements on the plane x[axis] = value [m]
    (``boundary``: the mesh's boundary faces and owners, if already found)."""
    faces, owner = mesh.faces_on_plane(axis, value, tol, boundary)
    return faces[np.isin(owner, mesh.hex_set(part))]


def _footprint(nodes, faces, x: float, y: float, length: float, width: float, what: str):
    """Coupling nodes and weights (normalised to Σ = 1) of the rectangle ``length`` × ``width``
    [m] centred at (x, y) on ``faces``; an error names the footprint if the surface does not
    cover it."""
    ids, w, covered = rectangle_weights(nodes, faces, (x - length / 2, x + length / 2),
                                        (y - width / 2, y + width / 2))
    if abs(covered - 1.0) > FOOTPRINT_COVER_TOL:
        raise ValueError(f"the {what} footprint {length} x {width} m at x = {x:.4f}, y = {y:.4f} m is "
                         f"only {100 * covered:.2f} % on its surface")
    return ids, w / w.sum()


#: A footprint must lie on its surface: covered area / footprint area within 1 ± this (the
#: quadtree of a non-rectangular face decides its last cells, 2^−7 of the face, by their
#: midpoint: 2e-4 of the coarse preset's base plate near a slab end).
FOOTPRINT_COVER_TOL = 1e-3


def _add_distributed_fastener(b, nodes, rail_end, slab_end, k_axes, c_axes, g) -> np.ndarray:
    """Six multi-point springs (x, y, z, roll, pitch, yaw) from the rail coupling to the slab
    coupling: d = (slab end) − (rail end) for each of the six coupling rows. Stiffness and damping:
    the fastener's longitudinal, lateral and vertical values ``k_axes`` [N/m], ``c_axes``
    [N·s/m]; roll k_z b²/12, pitch k_z L²/12 and
    yaw (k_y L² + k_x b²)/12 of a uniform pad of width b (the foot) and length L (the pad).
    Returns the spring ids (−1 where stiffness and damping are both 0)."""
    (rn, rw), (sn, sw) = rail_end, slab_end
    rows_r = coupling_rows(nodes[rn], rw)
    rows_s = coupling_rows(nodes[sn], sw)
    kx, ky, kz = k_axes
    cx, cy, cz = c_axes
    wb, L = g.rail_foot_width, g.rail_pad_length
    k = [kx, ky, kz, kz * wb ** 2 / 12, kz * L ** 2 / 12, (ky * L ** 2 + kx * wb ** 2) / 12]
    c = [cx, cy, cz, cz * wb ** 2 / 12, cz * L ** 2 / 12, (cy * L ** 2 + cx * wb ** 2) / 12]
    ids = np.full(6, -1, dtype=np.int64)
    both = np.concatenate([rn, sn])
    for a in range(6):
        if k[a] == 0 and c[a] == 0:
            continue
        coeff = np.concatenate([-rows_r[a], rows_s[a]])
        ids[a] = b.add_spring(both, coeff, stiffness=k[a], damping=c[a])
    return ids


def build_track_model(geometry: TrackGeometry | None = None, materials: TrackMaterials | None = None,
                      preset="coarse", device="cpu", options: TrackOptions | None = None):
    """Build and upload the CRTS I track model.

    Args:
        geometry: dimensions (default :class:`TrackGeometry`()).
        materials: Table 7 + CA mortar (default :func:`track_materials` at 20 °C).
        preset: ``"coarse"``, ``"paper"``, ``"fine"`` or a :class:`MeshPreset`.
        device: Warp device.
        options: :class:`TrackOptions`.

    Returns:
        (Model, TrackInfo).
    """
    b, info = build_track_builder(geometry, materials, preset, options)
    model = b.finalize(device, hourglass=info.options.hourglass)
    return model, info
