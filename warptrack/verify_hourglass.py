"""Verification cases of the hourglass modes: a steel cantilever in bending and a near-incompressible
block in pure bending. Each case returns a dict ``{case, computed, reference, error, tolerance,
passed}`` (``error`` relative, signed: computed/reference − 1), for ``warptrack verify`` and tests.

The cantilever: 1 m × 0.1 m × 0.1 m steel (E = 210 GPa, ν = 0.3, ρ = 7850 kg/m³), the root face
x = 0 clamped (all DOFs of its nodes), 1 kN in −z shared equally by the tip-face nodes.

References
----------
* Static tip deflection, :data:`CANTILEVER_DEFLECTION_3D` = 1.907e-4 m: the converged 3-D value
  with the fully clamped root face. Timoshenko beam theory gives PL³/(3EI) + PL/(κGA) = 1.905e-4 +
  1.49e-6 = 1.919e-4 m (κ = 5/6), but clamping the whole root face also suppresses its Poisson
  contraction and warping, which stiffens the beam by ≈ 0.6 %. The 3-D value was established with
  :func:`clamped_cantilever_sequence` (host float64 direct solves): the enhanced element gives
  1.90128 / 1.90455 / 1.90547e-4 m on 40×4×4 / 80×8×8 / 120×12×12 meshes and the fully integrated
  (2×2×2 Gauss) trilinear hexahedron, an independent element that converges from below, gives
  1.83789 / 1.88794 / 1.89793e-4 m; fitting e = C hᵖ through each triple gives 1.9068e-4 (p ≈ 1.3,
  the root-edge singularity) and 1.9067e-4 (p ≈ 1.9). So 1.907e-4 m ± 0.02 %. (The "about
  1.904e-4 m" quoted in issue 3 is what an 80×8×8 mesh gives, not the converged value.)
* First bending frequency, :data:`CANTILEVER_FREQUENCY` = 82.9 Hz: Timoshenko beam (shear and rotary
  inertia; Euler–Bernoulli gives 1.8751² /(2π) √(EI/(ρAL⁴)) = 83.5 Hz). The clamped root face
  stiffens the 3-D beam by a few tenths of a percent, well inside the tolerance.
* Pure bending: a beam loaded by a tip couple M (consistent nodal forces of σ_xx = M z/I), root face
  restrained only in x (plus three rigid-body constraints), has the exact 3-D (Saint-Venant) solution
  u_z = −κ/2 (x² + ν(z² − y²)), κ = M/(EI): the tip centre deflects by κL²/2 for any ν. A locking
  element gives a fraction of it, the more the closer ν is to 1/2.
"""

from __future__ import annotations

import math

import numpy as np

#: Timoshenko beam tip deflection of the steel cantilever [m] (κ = 5/6), for reference
CANTILEVER_DEFLECTION_TIMOSHENKO = 1.919e-4
#: converged 3-D tip deflection with a fully clamped root face [m] (see the module docstring)
CANTILEVER_DEFLECTION_3D = 1.907e-4
#: first bending frequency of the steel cantilever, Timoshenko beam [Hz]
CANTILEVER_FREQUENCY = 82.9

#: the 20×2×2 mesh must be within 3 % of the 3-D deflection and of the frequency (issue 3)
TOL_COARSE = 0.03
#: distorted elements (interior nodes moved by up to ±25 % of the element size): 5 % (issue 3)
TOL_DISTORTED = 0.05
#: pure bending of the ν = 0.45 block: on box meshes the assumed strain reproduces the pure-bending
#: field (the hourglass blocks of modes 0..2 equal Wilson's incompatible-mode element, nodally exact
#: in pure bending), so only the float32 CG is left (relative residual 1e-7, measured error 4e-6);
#: 1e-3 is loose for that yet 400× tighter than the stiffness form's error (−41 % at ν = 0.45)
TOL_PURE_BENDING = 1e-3
#: static CG relative residual (float32 on the device: 1e-7 is about the attainable floor)
CG_TOL = 1e-7

STEEL = dict(name="steel", density=7850.0, youngs_modulus=210e9, poisson=0.3)
#: a CA-mortar-like material (soft, nearly incompressible) for the locking check
CA_MORTAR = dict(name="ca_mortar", density=1950.0, youngs_modulus=300e6, poisson=0.45)
LENGTH, WIDTH, DEPTH = 1.0, 0.1, 0.1
TIP_LOAD = 1000.0


def _result(case, computed, reference, tolerance):
    error = computed / reference - 1.0
    return dict(case=case, computed=float(computed), reference=float(reference), error=float(error),
                tolerance=float(tolerance), passed=bool(abs(error) <= tolerance))


def cantilever_mesh(divisions, distortion: float = 0.0, seed: int = 0):
    """Nodes [m] and hexes of the cantilever; ``distortion`` moves every node that is not on a
    boundary plane normal to an axis along that axis by up to ± distortion × element size
    (seeded uniform), so the outer box stays but the elements are not parallelepipeds."""
    from .mesh import structured_block

    nodes, hexes = structured_block((0.0, 0.0, 0.0), (LENGTH, WIDTH, DEPTH), divisions)
    if distortion:
        rng = np.random.default_rng(seed)
        extent = np.array([LENGTH, WIDTH, DEPTH])
        h = extent / np.asarray(divisions)
        for ax in range(3):
            inner = (nodes[:, ax] > 1e-9) & (nodes[:, ax] < extent[ax] - 1e-9)
            nodes[inner, ax] += distortion * h[ax] * rng.uniform(-1.0, 1.0, int(inner.sum()))
    return nodes, hexes


def _cantilever_model(device, divisions, distortion, seed, material, load):
    from .builder import ModelBuilder
    from .materials import Material

    b = ModelBuilder()
    mat = b.add_material(Material(**material))
    nodes, hexes = cantilever_mesh(divisions, distortion, seed)
    b.add_hexes("beam", nodes, hexes, mat)
    b.add_node_set("root", where=lambda x, y, z: x < 1e-9)
    b.add_node_set("tip", where=lambda x, y, z: x > LENGTH - 1e-9)
    b.fix("root", (0, 1, 2))
    if load:
        b.add_load("tip", (0.0, 0.0, -TIP_LOAD))
    return b.finalize(device), b.mesh.node_set("tip")


def cantilever_deflection(device="cpu", divisions=(20, 2, 2), hourglass="enhanced", distortion=0.0,
                          seed=0, material=STEEL):
    """Static tip deflection [m] (mean −u_z of the tip nodes) and the solved state."""
    from .model import Control
    from .solver import ExplicitSolver, SolverConfig

    model, tip = _cantilever_model(device, divisions, distortion, seed, material, load=True)
    solver = ExplicitSolver(model, SolverConfig(hourglass=hourglass))
    s0, s1 = model.state(), model.state()
    info = solver.solve_static(s0, s1, Control(), tol=CG_TOL)
    u = s1.node_u.numpy().astype(np.float64)
    return float(-u[tip, 2].mean()), u, info


def cantilever_static(device="cpu", divisions=(20, 2, 2), hourglass="enhanced", distortion=0.0, seed=0):
    """Case: static tip deflection vs the converged 3-D value."""
    tol = TOL_DISTORTED if distortion else TOL_COARSE
    d, _, _ = cantilever_deflection(device, divisions, hourglass, distortion, seed)
    name = f"cantilever_static_{'x'.join(map(str, divisions))}_{hourglass}" + ("_distorted" if distortion else "")
    return _result(name, d, CANTILEVER_DEFLECTION_3D, tol)


def cantilever_frequency_hz(device="cpu", divisions=(20, 2, 2), hourglass="enhanced", distortion=0.0,
                            seed=0, half_periods: int = 3):
    """First bending frequency [Hz] from free vibration: release from the static deflected shape,
    explicit central-difference steps at the stable Δt, period from the tip's zero crossings
    (linear interpolation between steps; ``half_periods`` crossing intervals are averaged)."""
    from .model import Control
    from .solver import ExplicitSolver, SolverConfig

    _, u_static, _ = cantilever_deflection(device, divisions, hourglass, distortion, seed)
    model, tip = _cantilever_model(device, divisions, distortion, seed, STEEL, load=False)
    solver = ExplicitSolver(model, SolverConfig(hourglass=hourglass))
    dt = solver.stable_dt()
    a, b = model.state(track_energy=False), model.state(track_energy=False)
    a.node_u.assign(u_static.astype(np.float32))
    control = Control()
    t_prev, w_prev = 0.0, float(-u_static[tip, 2].mean())
    crossings = []
    # a generous bound: 3 half periods of a beam 30 % softer than Euler–Bernoulli
    max_steps = int((half_periods + 1) * 0.5 / (0.7 * CANTILEVER_FREQUENCY) / dt) + 10
    for n in range(1, max_steps + 1):
        solver.step(a, b, control, dt)
        a, b = b, a
        w = float(-a.node_u.numpy()[tip, 2].mean())
        if (w_prev > 0.0) != (w > 0.0):
            crossings.append(t_prev + dt * w_prev / (w_prev - w))
            if len(crossings) == half_periods + 1:
                break
        t_prev, w_prev = n * dt, w
    if len(crossings) < 2:
        return math.nan
    return 1.0 / (2.0 * (crossings[-1] - crossings[0]) / (len(crossings) - 1))


def cantilever_frequency(device="cpu", divisions=(20, 2, 2), hourglass="enhanced", distortion=0.0, seed=0):
    """Case: first bending frequency vs the Timoshenko beam."""
    tol = TOL_DISTORTED if distortion else TOL_COARSE
    f = cantilever_frequency_hz(device, divisions, hourglass, distortion, seed)
    name = f"cantilever_frequency_{'x'.join(map(str, divisions))}_{hourglass}" + ("_distorted" if distortion else "")
    return _result(name, f, CANTILEVER_FREQUENCY, tol)


def _face_consistent_forces(nodes, faces, traction):
    """Consistent nodal forces ∫ N_I t dA [N] of a traction t(x) [Pa] (scalar, along x) on
    bilinear quadrilateral faces, 2×2 Gauss; returns {node: force}."""
    g = np.array([-1.0, 1.0]) / math.sqrt(3.0)
    xi = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64)
    out: dict[int, float] = {}
    for f in faces:
        P = nodes[f]
        for s in g:
            for t in g:
                N = 0.25 * (1 + xi[:, 0] * s) * (1 + xi[:, 1] * t)
                dNs = 0.25 * xi[:, 0] * (1 + xi[:, 1] * t)
                dNt = 0.25 * xi[:, 1] * (1 + xi[:, 0] * s)
                dA = np.linalg.norm(np.cross(dNs @ P, dNt @ P))
                tr = traction(N @ P)
                for a in range(4):
                    out[int(f[a])] = out.get(int(f[a]), 0.0) + N[a] * tr * dA
    return out


def pure_bending_deflection(device="cpu", divisions=(20, 2, 2), hourglass="enhanced", material=CA_MORTAR,
                            moment: float = 100.0):
    """Tip-centre deflection [m] of the beam under a tip couple ``moment`` [N·m] (bending in x–z)
    and the exact value κL²/2."""
    from .builder import ModelBuilder
    from .materials import Material
    from .model import Control
    from .solver import ExplicitSolver, SolverConfig

    mat = Material(**material)
    inertia = WIDTH * DEPTH**3 / 12.0
    kappa = moment / (mat.youngs_modulus * inertia)
    b = ModelBuilder()
    m = b.add_material(mat)
    b.add_block("beam", (0.0, 0.0, 0.0), (LENGTH, WIDTH, DEPTH), divisions, m)
    yc, zc = 0.5 * WIDTH, 0.5 * DEPTH
    b.add_symmetry_plane(0, 0.0)
    centre = b.find_node((0.0, yc, zc))
    b.fix([centre], (1, 2))
    b.fix([b.find_node((0.0, yc, 0.0))], (1,))
    faces, _ = b.mesh.faces_on_plane(0, LENGTH)
    forces = _face_consistent_forces(b.mesh.nodes, faces, lambda p: mat.youngs_modulus * kappa * (p[2] - zc))
    for node, fx in forces.items():
        b.add_load([node], (fx, 0.0, 0.0), distribute=False)
    tip = b.find_node((LENGTH, yc, zc))
    model = b.finalize(device)
    solver = ExplicitSolver(model, SolverConfig(hourglass=hourglass))
    s0, s1 = model.state(), model.state()
    solver.solve_static(s0, s1, Control(), tol=CG_TOL)
    return float(-s1.node_u.numpy()[tip, 2]), 0.5 * kappa * LENGTH**2


def pure_bending(device="cpu", divisions=(20, 2, 2), hourglass="enhanced", material=CA_MORTAR):
    """Case: ν = 0.45 (CA-mortar-like) block in pure bending vs the exact 3-D value: no locking."""
    d, ref = pure_bending_deflection(device, divisions, hourglass, material)
    name = f"pure_bending_nu{material['poisson']:g}_{'x'.join(map(str, divisions))}_{hourglass}"
    return _result(name, d, ref, TOL_PURE_BENDING)


def hourglass_cases(device="cpu", hourglass="enhanced") -> list[dict]:
    """All cases of this module for one hourglass mode (a few seconds on a CPU)."""
    return [
        cantilever_static(device, (10, 1, 1), hourglass),
        cantilever_static(device, (20, 2, 2), hourglass),
        cantilever_static(device, (40, 4, 4), hourglass),
        cantilever_static(device, (20, 2, 2), hourglass, distortion=0.25),
        cantilever_frequency(device, (20, 2, 2), hourglass),
        cantilever_frequency(device, (20, 2, 2), hourglass, distortion=0.25),
        pure_bending(device, (20, 2, 2), hourglass),
    ]


# -- host reference (float64, direct solve): how CANTILEVER_DEFLECTION_3D was established ----------

def assemble_stiffness(nodes, hexes, lam: float, mu: float, element: str = "enhanced"):
    """Global stiffness [N/m] (scipy CSR, DOF 3I + i) of one homogeneous material.

    ``element``: ``"enhanced"`` (the one-point element with the assumed-strain hourglass stiffness,
    exactly what the device kernel applies), ``"onepoint"`` (no hourglass stiffness: singular) or
    ``"full"`` (the fully integrated 2×2×2 Gauss trilinear hexahedron, an independent element for
    the reference).
    """
    import scipy.sparse as sp

    from .hourglass import enhanced_hourglass_matrix, hourglass_node_matrix
    from .mesh import hex_geometry, hex_shape_functions

    M = len(hexes)
    C = np.zeros((6, 6))
    C[:3, :3] = lam
    C[range(3), range(3)] += 2 * mu
    C[range(3, 6), range(3, 6)] = mu

    def bmat(d):  # d: [M, 8, 3] shape gradients -> [M, 6, 24] (xx, yy, zz, yz, xz, xy)
        B = np.zeros((M, 6, 24))
        for a in range(8):
            dx, dy, dz = d[:, a, 0], d[:, a, 1], d[:, a, 2]
            B[:, 0, 3 * a], B[:, 1, 3 * a + 1], B[:, 2, 3 * a + 2] = dx, dy, dz
            B[:, 3, 3 * a + 1], B[:, 3, 3 * a + 2] = dz, dy
            B[:, 4, 3 * a], B[:, 4, 3 * a + 2] = dz, dx
            B[:, 5, 3 * a], B[:, 5, 3 * a + 1] = dy, dx
        return B

    if element in ("enhanced", "onepoint"):
        geo = hex_geometry(nodes, hexes)
        B = bmat(geo.b)
        Ke = geo.volume[:, None, None] * np.einsum("mpa,pq,mqb->mab", B, C, B)
        if element == "enhanced":
            K = enhanced_hourglass_matrix(nodes, hexes, geo.volume, np.full(M, lam), np.full(M, mu))
            Ke += hourglass_node_matrix(geo.gamma, K)
    elif element == "full":
        X = nodes[hexes]
        Ke = np.zeros((M, 24, 24))
        g = np.array([-1.0, 1.0]) / math.sqrt(3.0)
        for x in g:
            for y in g:
                for z in g:
                    _, dN = hex_shape_functions(x, y, z)
                    J = np.einsum("aj,mai->mij", dN, X)
                    B = bmat(np.einsum("aj,mji->mai", dN, np.linalg.inv(J)))
                    Ke += np.linalg.det(J)[:, None, None] * np.einsum("mpa,pq,mqb->mab", B, C, B)
    else:
        raise ValueError(f"element {element!r} is not 'enhanced', 'onepoint' or 'full'")
    dof = (3 * hexes[:, :, None] + np.arange(3)).reshape(M, 24)
    rows = np.repeat(dof, 24, axis=1).ravel()
    cols = np.tile(dof, (1, 24)).ravel()
    n = 3 * len(nodes)
    return sp.csr_matrix((Ke.ravel(), (rows, cols)), shape=(n, n))


def host_cantilever_deflection(divisions, element="enhanced", distortion=0.0, seed=0, material=STEEL) -> float:
    """Tip deflection [m] of the clamped cantilever by a float64 sparse direct solve on the host."""
    import scipy.sparse.linalg as spl

    from .materials import Material

    mat = Material(**material)
    nodes, hexes = cantilever_mesh(divisions, distortion, seed)
    K = assemble_stiffness(nodes, hexes, mat.lame_lambda, mat.shear_modulus, element)
    n = len(nodes)
    root = np.flatnonzero(nodes[:, 0] < 1e-9)
    tip = np.flatnonzero(nodes[:, 0] > LENGTH - 1e-9)
    f = np.zeros(3 * n)
    f[3 * tip + 2] = -TIP_LOAD / len(tip)
    free = np.ones(3 * n, dtype=bool)
    free[(3 * root[:, None] + np.arange(3)).ravel()] = False
    u = np.zeros(3 * n)
    u[free] = spl.spsolve(K[free][:, free].tocsc(), f[free])
    return float(-u[3 * tip + 2].mean())


def clamped_cantilever_sequence(levels=(2, 4, 6), elements=("enhanced", "full")) -> dict:
    """Deflections on (10k × k × k) meshes for each element and their extrapolated limit
    (fit d = d∞ − C hᵖ through three levels). Levels 2, 4, 6 take about two minutes."""
    out = {}
    for element in elements:
        d = [host_cantilever_deflection((10 * k, k, k), element) for k in levels]
        h = 1.0 / np.asarray(levels, dtype=np.float64)
        # solve for p by bisection on the ratio of successive differences, then d∞
        r = (d[1] - d[0]) / (d[2] - d[1])

        def ratio(p):
            return (h[0] ** p - h[1] ** p) / (h[1] ** p - h[2] ** p) - r

        lo, hi = 0.1, 6.0
        for _ in range(100):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if ratio(lo) * ratio(mid) > 0 else (lo, mid)
        p = 0.5 * (lo + hi)
        c = (d[2] - d[1]) / (h[1] ** p - h[2] ** p)
        out[element] = dict(deflections=d, order=p, limit=d[2] + c * h[2] ** p)
    return out


#: groups collected by ``warptrack verify``
ALL_CASES = {"hourglass_enhanced": hourglass_cases}
