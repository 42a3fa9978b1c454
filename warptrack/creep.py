"""FE creep test of the CA mortar (Chen et al., Lubricants 2025, 13(2), 58, Figure 6).

A φ110 × 110 mm cylinder of CA mortar carries 0.1 MPa on its top face; the axial strain history
divided by the stress is the specimen's creep compliance J_FE(t), compared with the fractional
Maxwell (FM) creep compliance J_FM(t) of Table 2 and with the exact creep compliance J_Prony(t) of
the Prony series the FE model runs (:func:`warptrack.viscoelastic.ca_mortar_prony`).

Mesh (:func:`cylinder_mesh`): an O-grid ("butterfly") section — a square core of ``core`` × ``core``
cells whose edges bulge slightly outwards, and four curved blocks of ``core`` × ``ring`` cells
between the core and the circle, whose rim nodes sit at equal angles on the circle — extruded in
``layers`` axial layers. Presets (:data:`MESH_PRESETS`): ``paper`` 14/5/28 = 13,328 hexahedra (the
paper's count) and ``coarse`` 4/2/8 = 384 for CI. The rim is a regular polygon of 4·core sides, so
the mesh's section area is A = 2 core r² sin(π/(2 core)), a little under π r².

Load: a uniform traction σ on the top face, applied as the consistent nodal forces
f_I = σ ∫_top N_I dA (bilinear shape functions of each top quad, 2 × 2 Gauss, exact for plane
quads); they sum to σ·A_mesh. The axial strain is the mean top displacement ∫u_z dA / A = Σ w_I u_I
(the same weights) divided by the height.

Time: the load is applied at t = 0 and held; :meth:`ExplicitSolver.solve_static` is called over
log-spaced increments (:func:`creep_times`, 20 per decade from 1e-3 s to 3000 s by default); its
Prony recursion is exact for a strain linear over each increment, so the sequence is an implicit,
unconditionally stable quasi-static viscoelastic history.

Bottom: ``clamped`` (all DOFs of the bottom face fixed, as in the paper) or ``frictionless``
(axial DOF of the bottom face fixed; the centre node pinned in x, y and the rim node on +x in y:
rigid-body motion only, no reaction, because the problem is symmetric).

Why the clamped bottom is stiffer. Under a free (frictionless) bottom the stress is uniaxial and
uniform, the displacement field linear, and the one-point hexahedron reproduces it exactly (patch
test, no hourglass mode): J_FE = J_Prony up to the time discretisation. A clamped bottom prevents
the Poisson expansion of the lower part of the specimen; near it the material is in a triaxial
state closer to uniaxial strain (modulus (1−ν)E/((1+ν)(1−2ν)) = 3.8 E at ν = 0.45), so the
specimen shortens less: J_clamped = c · J_frictionless with a stiffening c < 1 that depends only
on ν and the geometry (H/D = 1 here). The CA mortar relaxes all stress components with the same
function (``relax="all"``, constant ν), so by the correspondence principle c is the same at every
time — the clamped curve is the frictionless one scaled by c; the clamping moves the whole curve,
it does not change its shape. The small drift of c with time that the FE shows comes from the
Flanagan–Belytschko hourglass stiffness, which uses the instantaneous moduli and does not relax
(solver core). :func:`clamping_factor` computes c from two elastic solves.

Measured (CPU, float32 kernels, CG tol 1e-7): c = 0.9213 on ``coarse`` (384 hexahedra), 0.9303 on
2,560 and 0.9336 on ``paper`` (13,328): the clamping stiffens the specimen by 7.9 %, 7.0 % and
6.6 %; a Richardson fit of the three gives order ~1.2 and ~6.3 % on a converged mesh (the
bonded edge is a stress singularity). So a clamped φ110 × 110 mm cylinder with ν = 0.45 cannot
reproduce J_FM within the paper's 1.97 % when the strain is the mean top displacement over the
height; with the frictionless bottom it does (the Prony conversion's 0.2-0.4 % and the time step
are all that is left). The hourglass drift is 0.4-1.4 % on ``coarse`` (hourglass share of the
clamped strain energy 1.3 %) and ~5x smaller on ``paper`` (share 0.24 %).
"""

from __future__ import annotations

import math
import time as _time
from dataclasses import dataclass, field

import numpy as np

from . import viscoelastic as ve
from .builder import ModelBuilder
from .mesh import hex_geometry
from .model import Control
from .solver import ExplicitSolver

CREEP_STRESS = 1.0e5
"""[Pa] Creep stress on the top face: 0.1 MPa (the paper's test)."""
CYLINDER_RADIUS = 0.055
"""[m] Specimen radius (φ110 mm)."""
CYLINDER_HEIGHT = 0.110
"""[m] Specimen height (110 mm)."""
CREEP_WINDOW_S = (1.0, 3000.0)
"""[s] Window of the reported errors (the paper's Figure 6 and the conversion's design range)."""
CREEP_T_FIRST = 1.0e-3
"""[s] End of the first increment: the load is ramped over [0, 1e-3 s] (a strain linear in time
over the increment); ten times below the shortest relaxation time (1e-2 s), and its memory has
faded long before 1 s."""
CREEP_STEPS_PER_DECADE = 20
"""Increments per decade of time. The Prony recursion with a piecewise-linear strain history is
second-order accurate in Δ ln t; at 20 per decade the step's error on J is ~1e-4 (measured by
halving the step, see tests/test_creep.py), well below the 2 % target."""
CG_TOL = 1.0e-6
"""Relative residual of each increment's CG solve (float32 kernels reach ~1e-7); an increment's
relative error of 1e-6 is far below the step error, and errors do not accumulate beyond
sum(|du|) ~ |u|."""
CORE_BULGE = 0.25
"""[-] Outward bulge of the core's edges: fraction of the way from the square edge (0) to the
circle through the core corners (1). Opens the 135° angles at the core corners of a plain O-grid."""


@dataclass(frozen=True, kw_only=True)
class CylinderMeshSpec:
    """O-grid cylinder mesh parameters."""

    core: int
    """Cells along each side of the square core (even, so that a node sits on the axis) [-]."""
    ring: int
    """Radial cells between the core and the rim [-]."""
    layers: int
    """Axial layers [-]."""
    radius: float = CYLINDER_RADIUS
    """[m]"""
    height: float = CYLINDER_HEIGHT
    """[m]"""

    def __post_init__(self):
        if self.core < 2 or self.core % 2:
            raise ValueError(f"cylinder mesh: core divisions must be even and >= 2, got {self.core}")
        if self.ring < 1 or self.layers < 1:
            raise ValueError(f"cylinder mesh: ring and layers must be >= 1, got {self.ring}, {self.layers}")
        if not (self.radius > 0 and self.height > 0):
            raise ValueError("cylinder mesh: radius and height must be > 0 [m]")

    @property
    def hex_count(self) -> int:
        return (self.core**2 + 4 * self.core * self.ring) * self.layers


MESH_PRESETS = {
    "paper": CylinderMeshSpec(core=14, ring=5, layers=28),
    "coarse": CylinderMeshSpec(core=4, ring=2, layers=8),
}
"""``paper``: (14² + 4·14·5)·28 = 13,328 hexahedra, the paper's count; cells ~4 mm (core and
height), 6.2 mm along the rim. ``coarse``: (4² + 4·4·2)·8 = 384 hexahedra of ~14 mm, for CI."""

BOTTOM_MODES = ("clamped", "frictionless")


@dataclass
class CylinderMesh:
    """A hexahedral cylinder on the z axis, bottom z = 0, top z = height."""

    spec: CylinderMeshSpec
    nodes: np.ndarray
    """Node coordinates [m], shape [node_count, 3]."""
    hexes: np.ndarray
    """C3D8 connectivity, shape [hex_count, 8]."""
    top_faces: np.ndarray
    """Top-face quads (node loops, counter-clockwise seen from +z), shape [F, 4]."""
    bottom_nodes: np.ndarray
    """Nodes on z = 0, shape [n]."""
    centre_node: int
    """Bottom node on the axis."""
    rim_node: int
    """Bottom node at (radius, 0, 0)."""

    @property
    def section_area(self) -> float:
        """Area of the meshed section (a regular 4·core-gon) [m²]."""
        n = 4 * self.spec.core
        return 0.5 * n * self.spec.radius**2 * math.sin(2.0 * math.pi / n)


def _section(spec: CylinderMeshSpec) -> tuple[np.ndarray, np.ndarray]:
    """2-D O-grid of the disc: nodes [n, 2] [m], quads [q, 4] counter-clockwise."""
    n, m, r = spec.core, spec.ring, spec.radius
    a = r * n / (n + 2 * m)  # core half-width: equal cell sizes along the axes
    s = np.linspace(-1.0, 1.0, n + 1)

    def bulge(p):  # square-boundary points [k, 2] -> bulged core boundary
        rho = np.linalg.norm(p, axis=-1, keepdims=True)
        return p * (rho + CORE_BULGE * (a * math.sqrt(2.0) - rho)) / rho

    # core boundary curves (parameter s in [-1, 1]): bottom y=-a, top y=+a, left x=-a, right x=+a
    bot = bulge(np.stack([a * s, -a * np.ones_like(s)], 1))
    top = bulge(np.stack([a * s, a * np.ones_like(s)], 1))
    left = bulge(np.stack([-a * np.ones_like(s), a * s], 1))
    right = bulge(np.stack([a * np.ones_like(s), a * s], 1))
    # transfinite (Coons) interpolation of the core
    u = ((s + 1) / 2)[:, None, None]  # along x, index i
    v = ((s + 1) / 2)[None, :, None]  # along y, index j
    core = ((1 - v) * bot[:, None] + v * top[:, None] + (1 - u) * left[None, :] + u * right[None, :]
            - ((1 - u) * (1 - v) * bot[0] + u * (1 - v) * bot[-1] + (1 - u) * v * top[0] + u * v * top[-1]))
    pts = [core.reshape(-1, 2)]
    quads = []
    idx = np.arange((n + 1) ** 2).reshape(n + 1, n + 1)  # idx[i, j]
    quads.append(np.stack([idx[:-1, :-1], idx[1:, :-1], idx[1:, 1:], idx[:-1, 1:]], -1).reshape(-1, 4))
    off = (n + 1) ** 2
    # four ring blocks: +x, +y, -x, -y; inner curve = a core edge, outer = rim arc at equal angles
    frac = np.linspace(0.0, 1.0, m + 1)[None, :, None]
    for k, inner in enumerate((right, top[::-1], left[::-1], bot)):
        theta = k * math.pi / 2 + (math.pi / 4) * s
        outer = r * np.stack([np.cos(theta), np.sin(theta)], 1)
        block = (1 - frac) * inner[:, None] + frac * outer[:, None]  # [n+1, m+1, 2]
        pts.append(block.reshape(-1, 2))
        bi = off + np.arange((n + 1) * (m + 1)).reshape(n + 1, m + 1)  # bi[t, k]
        quads.append(np.stack([bi[:-1, :-1], bi[:-1, 1:], bi[1:, 1:], bi[1:, :-1]], -1).reshape(-1, 4))
        off += (n + 1) * (m + 1)
    pts = np.concatenate(pts)
    quads = np.concatenate(quads)
    # merge shared nodes (core edge / ring inner edge, ring block seams)
    key = np.round(pts / (1e-9 * r)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    pts = pts[first[order]]
    quads = rank[inverse.ravel()][quads]
    # orient counter-clockwise (positive signed area)
    p = pts[quads]
    d1, d2 = p[:, 2] - p[:, 0], p[:, 3] - p[:, 1]
    area2 = d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]
    quads = np.where((area2 < 0)[:, None], quads[:, ::-1], quads)
    return pts, quads


def cylinder_mesh(spec: CylinderMeshSpec | str = "coarse") -> CylinderMesh:
    """The O-grid hexahedral cylinder of ``spec`` (a :class:`CylinderMeshSpec` or a preset name).

    Raises :class:`warptrack.mesh.MeshError` if any element is inverted (checked through
    :func:`warptrack.mesh.hex_geometry`, which tests the Jacobian at the 8 Gauss points).
    """
    if isinstance(spec, str):
        if spec not in MESH_PRESETS:
            raise ValueError(f"cylinder mesh preset {spec!r} is not one of {sorted(MESH_PRESETS)}")
        spec = MESH_PRESETS[spec]
    pts, quads = _section(spec)
    q = len(pts)
    zs = np.linspace(0.0, spec.height, spec.layers + 1)
    nodes = np.concatenate([np.column_stack([pts, np.full(q, z)]) for z in zs])
    lay = np.arange(spec.layers)[:, None, None] * q
    hexes = np.concatenate([quads[None] + lay, quads[None] + lay + q], axis=2).reshape(-1, 8)
    hex_geometry(nodes, hexes)  # raises MeshError on an inverted element
    centre = int(np.argmin(np.linalg.norm(pts, axis=1)))
    rim = int(np.argmin(np.linalg.norm(pts - [spec.radius, 0.0], axis=1)))
    return CylinderMesh(spec=spec, nodes=nodes, hexes=hexes, top_faces=quads + spec.layers * q,
                        bottom_nodes=np.arange(q), centre_node=centre, rim_node=rim)


def face_weights(nodes: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """∫ N_I dA over the bilinear quads ``faces`` [F, 4] for every node [m²], shape [node_count].

    2 × 2 Gauss quadrature; exact for plane quads (the integrand N_I |J| is then bilinear × bilinear
    in the face coordinates, degree <= 3 in each). Sums to the faces' total area.
    """
    P = nodes[faces]  # [F, 4, 3]
    xi = np.array([-1.0, 1.0, 1.0, -1.0])
    eta = np.array([-1.0, -1.0, 1.0, 1.0])
    w = np.zeros(len(nodes))
    for g1 in (-1.0, 1.0):
        for g2 in (-1.0, 1.0):
            a, b = g1 / math.sqrt(3.0), g2 / math.sqrt(3.0)
            N = (1 + xi * a) * (1 + eta * b) / 4
            dxi = xi * (1 + eta * b) / 4
            deta = eta * (1 + xi * a) / 4
            t1 = np.einsum("a,fai->fi", dxi, P)
            t2 = np.einsum("a,fai->fi", deta, P)
            jac = np.linalg.norm(np.cross(t1, t2), axis=1)  # [F]
            np.add.at(w, faces, N[None, :] * jac[:, None])
    return w


def min_scaled_jacobian(nodes: np.ndarray, hexes: np.ndarray) -> float:
    """Smallest scaled Jacobian over the 8 corners of all hexahedra [-] (1: a cube corner)."""
    X = nodes[hexes]
    # corner a: edges to its three neighbours in the C3D8 ordering
    nbr = np.array([[1, 3, 4], [2, 0, 5], [3, 1, 6], [0, 2, 7], [7, 5, 0], [4, 6, 1], [5, 7, 2], [6, 4, 3]])
    out = np.inf
    for a in range(8):
        e = X[:, nbr[a]] - X[:, [a]]  # [M, 3, 3]
        e /= np.linalg.norm(e, axis=-1, keepdims=True)
        out = min(out, float(np.min(np.linalg.det(e))))
    return out


def creep_times(t_first: float = CREEP_T_FIRST, t_end: float = CREEP_WINDOW_S[1],
                per_decade: int = CREEP_STEPS_PER_DECADE, per_decade_before: int | None = None) -> np.ndarray:
    """Log-spaced output times [s] from ``t_first`` to ``t_end``: ``per_decade`` per decade from
    1 s on and ``per_decade_before`` (default the same) before, with 1 s and ``t_end`` on the grid
    (the ends of the comparison window)."""
    before = per_decade if per_decade_before is None else per_decade_before
    if not (0 < t_first < 1.0 < t_end) or per_decade < 1 or before < 1:
        raise ValueError(f"creep_times: need 0 < t_first < 1 s < t_end and per_decade >= 1, got "
                         f"{t_first}, {t_end}, {per_decade}, {before}")
    lo = np.logspace(math.log10(t_first), 0.0, max(1, math.ceil(-math.log10(t_first) * before)) + 1)
    hi = np.logspace(0.0, math.log10(t_end), max(1, math.ceil(math.log10(t_end) * per_decade)) + 1)
    return np.concatenate([lo, hi[1:]])


@dataclass
class CreepModel:
    """A finalized cylinder model with what the creep history needs."""

    model: object
    mesh: CylinderMesh
    top_weights: np.ndarray
    """∫N_I dA of the top nodes [m²], shape [top]."""
    top_nodes: np.ndarray
    bottom: str
    stress: float
    """[Pa]"""


def build_creep_model(temperature_C: float = 20.0, mesh="coarse", bottom: str = "clamped",
                      device="cpu", stress: float = CREEP_STRESS, source: str = "converted",
                      material=None) -> CreepModel:
    """The loaded, supported cylinder of CA mortar at ``temperature_C`` [degC] on ``device``.

    ``material``: a :class:`warptrack.materials.Material` to use instead of the CA mortar
    (:func:`warptrack.viscoelastic.ca_mortar_material` with ν = 0.45, ρ = 1800 kg/m³ by default).
    ``stress`` [Pa] compresses (force along −z).
    """
    if bottom not in BOTTOM_MODES:
        raise ValueError(f"bottom must be one of {BOTTOM_MODES}, got {bottom!r}")
    cyl = mesh if isinstance(mesh, CylinderMesh) else cylinder_mesh(mesh)
    mat = material or ve.ca_mortar_material(temperature_C, source)
    b = ModelBuilder(merge_tolerance=1e-9)
    b.add_hexes("cylinder", cyl.nodes, cyl.hexes, b.add_material(mat))
    if b.mesh.node_count != len(cyl.nodes):
        raise RuntimeError("cylinder mesh: the builder merged nodes the mesher kept apart")
    if bottom == "clamped":
        b.fix(cyl.bottom_nodes, (0, 1, 2))
    else:
        b.fix(cyl.bottom_nodes, (2,))
        b.fix([cyl.centre_node], (0, 1))
        b.fix([cyl.rim_node], (1,))
    w = face_weights(cyl.nodes, cyl.top_faces)
    top = np.flatnonzero(w > 0)
    for i in top:
        b.add_load([int(i)], (0.0, 0.0, -stress * w[i]), distribute=False)
    model = b.finalize(device)
    return CreepModel(model=model, mesh=cyl, top_weights=w[top], top_nodes=top, bottom=bottom, stress=stress)


def mean_top_displacement(cm: CreepModel, node_u: np.ndarray) -> float:
    """Area-weighted mean axial displacement of the top face, ∫u_z dA / A [m] (positive down)."""
    return -float(np.dot(cm.top_weights, node_u[cm.top_nodes, 2]) / cm.top_weights.sum())


@dataclass
class CreepResult:
    """One FE creep history and its comparison (SI; J in [1/Pa])."""

    temperature_C: float
    mesh: str
    bottom: str
    hex_count: int
    node_count: int
    stress: float
    """[Pa]"""
    times: np.ndarray
    """[s]"""
    strain: np.ndarray
    """Axial strain (compression positive) [-]."""
    J_FE: np.ndarray
    J_FM: np.ndarray
    J_Prony: np.ndarray
    cg_iterations: np.ndarray
    """Iterations per increment of the static solve (1 for the direct solver)."""
    wall_time_s: float
    window_s: tuple = CREEP_WINDOW_S
    extra: dict = field(default_factory=dict)

    @property
    def in_window(self) -> np.ndarray:
        lo, hi = self.window_s
        return (self.times >= lo * (1 - 1e-9)) & (self.times <= hi * (1 + 1e-9))

    def _max_err(self, ref) -> float:
        sel = self.in_window
        return float(np.max(np.abs(self.J_FE[sel] / ref[sel] - 1.0)))

    @property
    def max_error_fm(self) -> float:
        """max |J_FE/J_FM − 1| over the window [-]."""
        return self._max_err(self.J_FM)

    @property
    def max_error_prony(self) -> float:
        """max |J_FE/J_Prony − 1| over the window [-]."""
        return self._max_err(self.J_Prony)

    @property
    def prony_vs_fm(self) -> float:
        """max |J_Prony/J_FM − 1| over the window [-]: the material conversion's own error."""
        sel = self.in_window
        return float(np.max(np.abs(self.J_Prony[sel] / self.J_FM[sel] - 1.0)))

    def summary(self) -> dict:
        sel = self.in_window
        ratio = self.J_FE[sel] / self.J_Prony[sel]
        return {
            "temperature_C": self.temperature_C,
            "mesh": self.mesh,
            "bottom": self.bottom,
            "hex_count": self.hex_count,
            "node_count": self.node_count,
            "stress_Pa": self.stress,
            "window_s": list(self.window_s),
            "increments": int(len(self.times)),
            "max_error_vs_fm": self.max_error_fm,
            "max_error_vs_prony": self.max_error_prony,
            "prony_vs_fm": self.prony_vs_fm,
            "J_FE_over_J_Prony_range": [float(ratio.min()), float(ratio.max())],
            "cg_iterations_total": int(self.cg_iterations.sum()),
            "cg_iterations_max": int(self.cg_iterations.max()),
            "wall_time_s": self.wall_time_s,
            **self.extra,
        }


def run_creep(temperature_C: float = 20.0, mesh="coarse", bottom: str = "clamped", device="cpu", *,
              per_decade: int = CREEP_STEPS_PER_DECADE, tol: float = CG_TOL, stress: float = CREEP_STRESS,
              per_decade_before: int | None = None, source: str = "converted", times=None) -> CreepResult:
    """Run the FE creep history (see the module docstring) and compare it with J_FM and J_Prony."""
    t0 = _time.perf_counter()
    cm = build_creep_model(temperature_C, mesh, bottom, device, stress, source)
    model = cm.model
    solver = ExplicitSolver(model)
    times = creep_times(per_decade=per_decade, per_decade_before=per_decade_before) if times is None else np.asarray(times, dtype=float)
    s0, s1 = model.state(track_energy=False), model.state(track_energy=False)
    control = Control(gravity=(0.0, 0.0, 0.0))
    disp, iters = np.zeros(len(times)), np.zeros(len(times), dtype=np.int64)
    methods = set()
    t_prev = 0.0
    for k, t in enumerate(times):
        info = solver.solve_static(s0, s1, control, dt=t - t_prev, tol=tol)
        s0, s1 = s1, s0
        t_prev = t
        disp[k] = mean_top_displacement(cm, s0.node_u.numpy())
        iters[k] = info["iterations"]
        methods.add(info.get("method", "cg"))
    strain = disp / cm.mesh.spec.height
    prony = ve.ca_mortar_prony(temperature_C, source)
    fm = ve.ca_mortar_fm(temperature_C)
    name = mesh if isinstance(mesh, str) else "custom"
    return CreepResult(
        temperature_C=float(temperature_C), mesh=name, bottom=bottom, hex_count=model.mesh.hex_count,
        node_count=model.mesh.node_count, stress=stress, times=times, strain=strain, J_FE=strain / stress,
        J_FM=fm.creep_compliance(times), J_Prony=prony.creep_compliance(times), cg_iterations=iters,
        wall_time_s=_time.perf_counter() - t0, extra={"static_solver": "/".join(sorted(methods))},
    )


def clamping_factor(mesh="coarse", device="cpu", poisson: float = ve.CA_MORTAR_POISSON, tol: float = 1e-7) -> dict:
    """Stiffening of the clamped bottom: c = u_clamped / u_frictionless from two elastic solves.

    With a constant Poisson's ratio the factor is independent of the modulus and, by the
    correspondence principle, of time in the viscoelastic test — up to the hourglass stiffness,
    which keeps the instantaneous moduli while the material relaxes; its share of the strain energy
    (``hourglass_energy_share_*``) bounds that drift. Returns {factor, stiffening (1 − c),
    hourglass energy shares [-], mean top displacement of both [m], uniaxial-stress reference σH/E
    [m]}.
    """
    from .materials import Material

    mat = Material(name="elastic", density=ve.CA_MORTAR_DENSITY, youngs_modulus=1.0e9, poisson=poisson)
    out, share = {}, {}
    control = Control(gravity=(0.0, 0.0, 0.0))
    for bottom in BOTTOM_MODES:
        cm = build_creep_model(mesh=mesh, bottom=bottom, device=device, material=mat)
        solver = ExplicitSolver(cm.model)
        s0, s1 = cm.model.state(), cm.model.state()
        solver.solve_static(s0, s1, control, tol=tol)
        out[bottom] = mean_top_displacement(cm, s1.node_u.numpy())
        # energies of the static field: one explicit step from it (v = 0: no bulk viscosity) writes
        # the strain and hourglass energies of state_in's displacements into state_out
        solver.step(s1, s0, control, 1.0e-12)
        e = s0.hex_energy.numpy().astype(np.float64).sum(axis=0)
        share[bottom] = float(e[1] / (e[0] + e[1]))
    c = out["clamped"] / out["frictionless"]
    return {
        "factor": c,
        "stiffening": 1.0 - c,
        "hourglass_energy_share_clamped": share["clamped"],
        "hourglass_energy_share_frictionless": share["frictionless"],
        "u_clamped_m": out["clamped"],
        "u_frictionless_m": out["frictionless"],
        "u_uniaxial_reference_m": CREEP_STRESS * CYLINDER_HEIGHT / mat.youngs_modulus,
        "poisson": poisson,
    }


CLAMPING_EXPLANATION = (
    "The clamped bottom (all DOFs fixed, as in the paper) stops the Poisson expansion of the lower "
    "part of the specimen, which is then in a stiffer triaxial state, so the cylinder shortens less "
    "than in uniaxial stress: J_clamped = c * J_frictionless with c < 1 fixed by nu and H/D. The CA "
    "mortar relaxes all stress components with one function (constant nu), so by the correspondence "
    "principle c is the same at every time and the clamping scales the whole creep curve. The "
    "frictionless variant (axial DOF fixed, rigid-body motion pinned) is uniaxial stress, which the "
    "hexahedra reproduce exactly: its gap to J_FM is the Prony series' own conversion error. What "
    "is left once c is divided out is a slow drift of J_clamped/J_frictionless below c: the "
    "hourglass stiffness of the one-point hexahedra keeps the instantaneous moduli while the "
    "material relaxes, so its share of the strain energy (a few per cent at the clamped edge on "
    "coarse meshes) stiffens the specimen more as it creeps."
)


def compare_bottoms(temperature_C: float = 20.0, mesh="coarse", device="cpu", **kw) -> dict:
    """Run both bottoms; returns {clamped: CreepResult, frictionless: CreepResult, summary: dict}."""
    res = {b: run_creep(temperature_C, mesh, b, device, **kw) for b in BOTTOM_MODES}
    cl, fr = res["clamped"], res["frictionless"]
    sel = cl.in_window
    c = cl.J_FE[sel] / fr.J_FE[sel]
    res["summary"] = {
        "temperature_C": float(temperature_C),
        "mesh": cl.mesh,
        "max_error_vs_fm_clamped": cl.max_error_fm,
        "max_error_vs_fm_frictionless": fr.max_error_fm,
        "prony_vs_fm": cl.prony_vs_fm,
        "clamped_over_frictionless_range": [float(c.min()), float(c.max())],
        "explanation": CLAMPING_EXPLANATION,
    }
    return res


def result_dict(result: CreepResult) -> dict:
    """JSON-ready history (J in 1/MPa as the paper) plus the summary."""
    mpa = ve.MPA
    return {
        "summary": result.summary(),
        "times_s": result.times.tolist(),
        "strain": result.strain.tolist(),
        "J_FE_per_MPa": (result.J_FE * mpa).tolist(),
        "J_FM_per_MPa": (result.J_FM * mpa).tolist(),
        "J_Prony_per_MPa": (result.J_Prony * mpa).tolist(),
    }


__all__ = [
    "BOTTOM_MODES", "CLAMPING_EXPLANATION", "CREEP_STRESS", "CREEP_WINDOW_S", "CreepModel", "CreepResult",
    "CylinderMesh", "CylinderMeshSpec", "MESH_PRESETS", "build_creep_model", "clamping_factor",
    "compare_bottoms", "creep_times", "cylinder_mesh", "face_weights", "mean_top_displacement",
    "min_scaled_jacobian", "result_dict", "run_creep",
]
