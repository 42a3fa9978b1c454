"""Verification cases of the solver core, each against a closed-form reference.

Every case returns a list of :class:`CaseResult` (case, computed, reference, error, tolerance,
passed) so that ``warptrack verify`` and the test suite run the same code. Each tolerance is a
named module constant with its justification next to it. Meshes are small so the whole set runs
in about a minute on one CPU core.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import warp as wp

from .builder import HourglassSettings, ModelBuilder
from .materials import Material, steel
from .model import Control
from .solver import ExplicitSolver, SolverConfig, static_solve_residual

# -- tolerances ----------------------------------------------------------------------------------
#: Patch test: stresses and nodal force sums are exact in exact arithmetic; float32 rounding over
#: ~100 operations per element gives relative errors ~1e-6, so 1e-5 still catches any real defect
#: (a wrong gradient gives errors of order 1).
PATCH_TOL = 1e-5
#: Static cantilever with the FB stiffness form (κ = 0.1) on 20×2×2 elements: with two elements
#: through the depth the bending stiffness depends on κ; the element is known to be ~5-10 % too
#: stiff or soft on such meshes (issue 3 adds the assumed-strain mode that fixes this). 10 % bounds
#: it. The 1-element-thick mesh relies on hourglass stiffness alone: reported, not checked.
CANTILEVER_COARSE_TOL = 0.10
#: Convergence: the 80×8×8 mesh must be within 2 % of the 3-D reference (discretisation error of
#: the one-point element is O(h²); at h = 12.5 mm it is below 1 %), and errors must shrink.
CANTILEVER_FINE_TOL = 0.02
#: Bending frequency from free vibration on 80×8×8 elements: central difference has a period error
#: (ωΔt)²/24 < 1e-6 here, so the error is the mesh's (< 3 % at this size, cf. the static case).
FREQUENCY_TOL = 0.03
#: Wave arrival time: the front of a discretised step wave spreads over a few elements (dispersion
#: of the central-difference/lumped-mass scheme); 3 % of the travel time (10 elements of 200 here
#: ≈ 5 %; the half-amplitude crossing is much sharper) bounds it. Amplitude v = σ/(ρc): the
#: overshoot (Gibbs) is removed by averaging over the plateau; 3 %.
WAVE_TIME_TOL = 0.03
WAVE_AMPLITUDE_TOL = 0.03
#: Absorbing boundary: the issue asks for reflected energy below 1 % at normal incidence.
ABSORB_TOL = 0.01
#: A fixed boundary must reflect almost all the energy: with bulk viscosity off the scheme
#: conserves energy to the drift bound below, so > 99 %.
FIXED_REFLECT_MIN = 0.99
#: Prony relaxation and creep: the issue asks for < 0.5 %; the recursion is exact for a strain
#: rate constant over the step, the remaining error is the step's O(Δt/τ) ramp and float32.
PRONY_TOL = 0.005
#: Connector oscillator: frequency and damping ratio from 10 periods of free decay; the
#: central-difference period error is (ωΔt)²/24 ≈ 4e-5 and the element's own flexibility shifts
#: the frequency by (m_block ω²/k_block) < 1e-4: 1 % bounds both with margin.
OSCILLATOR_TOL = 0.01
#: Energy balance drift over a free vibration: the issue asks for < 1 % of the peak energy.
ENERGY_DRIFT_TOL = 0.01
#: Hourglass energy below 5 % of the internal energy (ANSYS's AENE/SENE guideline, NOTES.md).
HOURGLASS_RATIO_TOL = 0.05

E_STEEL = 210e9
NU_STEEL = 0.3
RHO_STEEL = 7850.0
#: converged 3-D tip deflection of the 1 m × 0.1 m × 0.1 m steel cantilever, fully clamped root
#: face, 1 kN tip load [m] (issue 3; Timoshenko beam theory gives 1.919e-4 m with a free-warping root)
CANTILEVER_REFERENCE = 1.904e-4
#: first bending frequency of the same beam [Hz] (Timoshenko beam with shear and rotary inertia)
CANTILEVER_FREQUENCY = 82.9


@dataclass
class CaseResult:
    case: str
    computed: float
    reference: float
    error: float
    tolerance: float
    passed: bool
    unit: str = ""
    note: str = ""

    def as_dict(self) -> dict:
        return asdict(self)


def _rel(computed, reference):
    return abs(computed - reference) / abs(reference)


def _result(case, computed, reference, tol, unit="", note="", error=None, passed=None):
    err = _rel(computed, reference) if error is None else error
    ok = (err <= tol) if passed is None else passed
    return CaseResult(case, float(computed), float(reference), float(err), float(tol), bool(ok), unit, note)


# -- helpers -----------------------------------------------------------------------------------
def cantilever(divisions, device, hourglass="stiffness", distort=0.0, seed=0, material=None,
               length=1.0, depth=0.1, load=1000.0):
    """Steel cantilever along x, root face x = 0 fully clamped, tip load −z on the tip face.

    Returns (model, solver, tip node ids)."""
    b = ModelBuilder()
    m = b.add_material(material or steel())
    nx, ny, nz = divisions
    xs = np.linspace(0, length, nx + 1)
    ys = np.linspace(0, depth, ny + 1)
    zs = np.linspace(0, depth, nz + 1)
    b.add_grid_block("beam", xs, ys, zs, m)
    mesh = b.mesh
    if distort > 0:
        rng = np.random.default_rng(seed)
        h = np.array([length / nx, depth / ny, depth / nz])
        x = mesh.nodes
        interior = np.ones(len(x), bool)
        for ax, hi in enumerate((length, depth, depth)):
            interior &= (x[:, ax] > 1e-9) & (x[:, ax] < hi - 1e-9)
        x[interior] += distort * h * rng.uniform(-1, 1, size=(interior.sum(), 3))
    b.fix(b.add_node_set("root", where=lambda x, y, z: x < 1e-9))
    tip = b.add_node_set("tip", where=lambda x, y, z: x > length - 1e-9)
    b.add_load("tip", (0.0, 0.0, -load))
    model = b.finalize(device)
    return model, ExplicitSolver(model, SolverConfig(hourglass=hourglass)), tip


def distorted_layers(device, materials, seed=0, size=(0.3, 0.2, 0.2), divisions=(3, 2, 2),
                     amplitude=0.02):
    """A box of hexahedra [m] whose interior nodes are moved by up to ± ``amplitude`` [m] per axis
    (seeded uniform; the outer faces stay plane), so that no element is a parallelepiped and the
    hourglass moments y_α = Σ h_αI x_I are not zero. One material: one part; two: a lower layer
    (element centres below half the height) of ``materials[0]`` and an upper one of
    ``materials[1]``. Returns the finalized model."""
    from .mesh import structured_block

    size = np.asarray(size, dtype=np.float64)
    nodes, hexes = structured_block((0.0, 0.0, 0.0), tuple(size), divisions)
    inner = np.all((nodes > 1e-9) & (nodes < size - 1e-9), axis=1)
    nodes[inner] += np.random.default_rng(seed).uniform(-amplitude, amplitude, (int(inner.sum()), 3))
    b = ModelBuilder()
    ids = [b.add_material(m) for m in materials]
    if len(ids) == 1:
        b.add_hexes("block", nodes, hexes, ids[0])
    else:
        lower = nodes[hexes][:, :, 2].mean(axis=1) < 0.5 * size[2]
        for name, part, mat in (("lower", lower, ids[0]), ("upper", ~lower, ids[1])):
            used, local = np.unique(hexes[part], return_inverse=True)
            b.add_hexes(name, nodes[used], local.reshape(-1, 8), mat)
    return b.finalize(device)


def static_tip_deflection(model, solver, tip, tol=1e-7):
    s0, s1 = model.state(track_energy=False), model.state(track_energy=False)
    info = solver.solve_static(s0, s1, Control(), tol=tol)
    u = s1.node_u.numpy()
    return -float(u[tip, 2].mean()), info, s1


# -- cases ---------------------------------------------------------------------------------------
def case_patch(device) -> list[CaseResult]:
    """Patch test (MacNeal & Harder 1985): a linear displacement field on a distorted 3×3×3 mesh
    gives exactly the constant stress C:ε in every element, zero hourglass energy, and zero net
    internal force at interior nodes."""
    rng = np.random.default_rng(7)
    b = ModelBuilder()
    mat = Material(name="patch", density=2500.0, youngs_modulus=3.6e10, poisson=0.2)
    b.add_material(mat)
    b.add_block("cube", (0, 0, 0), (1, 1, 1), (3, 3, 3), 0)
    x = b.mesh.nodes
    inner = np.all((x > 1e-9) & (x < 1 - 1e-9), axis=1)
    x[inner] += 0.12 * rng.uniform(-1, 1, size=(inner.sum(), 3))
    model = b.finalize(device)
    solver = ExplicitSolver(model)
    A = rng.normal(size=(3, 3)) * 1e-4
    u = model.mesh.nodes @ A.T
    s_in, s_out = model.state(record_stress=True), model.state(record_stress=True)
    s_in.node_u.assign(u.astype(np.float32))
    f_int = wp.zeros(model.node_count, dtype=wp.vec3, device=model.device)
    solver.eval_internal_forces(s_in, s_out, 1e-9, f_int)
    eps = 0.5 * (A + A.T)
    sig = mat.lame_lambda * np.trace(eps) * np.eye(3) + 2 * mat.shear_modulus * eps
    ref = np.array([sig[0, 0], sig[1, 1], sig[2, 2], sig[1, 2], sig[0, 2], sig[0, 1]])
    got = s_out.hex_stress.numpy()
    scale = np.abs(ref).max()
    stress_err = float(np.abs(got - ref).max() / scale)
    f = f_int.numpy()
    typical = scale * float(np.mean(model.geometry.volume)) ** (2 / 3)
    force_err = float(np.abs(f[inner]).max() / typical)
    e = s_out.hex_energy.numpy()
    hg_ratio = float(e[:, 1].sum() / e[:, 0].sum())
    return [
        _result("patch: constant stress on distorted mesh", stress_err, 0.0, PATCH_TOL, "-",
                "max |σ − C:ε| / max|C:ε|", error=stress_err),
        _result("patch: interior nodal force", force_err, 0.0, PATCH_TOL, "-",
                "max |f_interior| / (σ h²)", error=force_err),
        _result("patch: hourglass energy / strain energy", hg_ratio, 0.0, PATCH_TOL, "-", error=hg_ratio),
    ]


def case_cantilever_static(device) -> list[CaseResult]:
    """Static tip deflection of the steel cantilever (1 kN) against the converged 3-D value
    1.904e-4 m (clamped root face; Timoshenko beam theory 1.919e-4 m), with the FB stiffness form;
    and without hourglass control, where hourglass modes leave the stiffness singular."""
    out = []
    errors = []
    model, solver, tip = cantilever((20, 1, 1), device)
    w, info, _ = static_tip_deflection(model, solver, tip)
    out.append(CaseResult("cantilever static 1-element-thick 20x1x1 (FB stiffness), reported", w,
                          CANTILEVER_REFERENCE, _rel(w, CANTILEVER_REFERENCE), math.nan, True, "m",
                          "not checked: one element through the depth bends by hourglass stiffness alone, "
                          "set by the coefficient; the assumed-strain mode (issue 3) is checked on it", ))
    for div, tol, label in [((20, 2, 2), CANTILEVER_COARSE_TOL, "coarse 20x2x2"),
                            ((40, 4, 4), CANTILEVER_COARSE_TOL, "40x4x4"),
                            ((80, 8, 8), CANTILEVER_FINE_TOL, "fine 80x8x8")]:
        model, solver, tip = cantilever(div, device)
        w, info, _ = static_tip_deflection(model, solver, tip)
        errors.append(_rel(w, CANTILEVER_REFERENCE))
        out.append(_result(f"cantilever static {label} (FB stiffness)", w, CANTILEVER_REFERENCE, tol, "m",
                           f"CG iterations {info['iterations']}"))
    shrinking = errors[0] > errors[1] > errors[2]
    out.append(_result("cantilever static: error shrinks 20x2x2 > 40x4x4 > 80x8x8", errors[2], 0.0,
                       CANTILEVER_FINE_TOL, "-", f"errors {[round(e, 4) for e in errors]}",
                       error=errors[2], passed=shrinking and errors[2] <= CANTILEVER_FINE_TOL))
    model, solver, tip = cantilever((20, 2, 2), device, hourglass="none")
    w, info, _ = static_tip_deflection(model, solver, tip)
    bad = (not np.isfinite(w)) or _rel(w, CANTILEVER_REFERENCE) > 1.0 or static_solve_residual(info) > 10 * info["tolerance"]
    out.append(CaseResult("cantilever static 20x2x2 without hourglass control: singular", float(w),
                          CANTILEVER_REFERENCE, float(_rel(w, CANTILEVER_REFERENCE)) if np.isfinite(w) else math.inf,
                          1.0, bool(bad), "m",
                          "passes when the unstabilised mesh fails (no convergence or error > 100 %)"))
    return out


def _zero_crossing_period(t, y):
    """Mean period [s] from the upward zero crossings of y(t) (linear interpolation)."""
    y = y - y.mean()
    idx = np.flatnonzero((y[:-1] < 0) & (y[1:] >= 0))
    tc = t[idx] - y[idx] * (t[idx + 1] - t[idx]) / (y[idx + 1] - y[idx])
    if len(tc) < 2:
        return math.nan
    return float((tc[-1] - tc[0]) / (len(tc) - 1))


def case_cantilever_dynamic(device) -> list[CaseResult]:
    """Free vibration of the 80×8×8 steel cantilever released from its static deflection: the
    first bending frequency against 82.9 Hz (Timoshenko), the energy balance drift against 1 % of
    the peak energy, and the hourglass energy against 5 % of the strain energy (bulk viscosity off
    so that the free vibration is conservative). With the FB stiffness form the hourglass share
    falls with the number of elements through the depth (≈ 9 % at 4, the reason for 8 here)."""
    model, _, tip = cantilever((80, 8, 8), device)
    solver = ExplicitSolver(model, SolverConfig(bulk_linear=0.0, bulk_quadratic=0.0))
    w, _, s_static = static_tip_deflection(model, solver, tip)
    # release: remove the load
    model.load_force.zero_()
    a, bst = model.state(), model.state()
    a.node_u.assign(s_static.node_u)
    dt = solver.stable_dt()
    control = Control()
    steps = int(round(2.2 / CANTILEVER_FREQUENCY / dt))
    t = np.zeros(steps)
    y = np.zeros(steps)
    balance, peak, hg_max_ratio = [], 0.0, 0.0
    for n in range(steps):
        solver.step(a, bst, control, dt)
        a, bst = bst, a
        t[n] = (n + 1) * dt
        y[n] = float(a.node_u.numpy()[tip, 2].mean()) if n % 4 == 0 else np.nan
        if n % 50 == 0 and n > 0:
            e = solver.energies(a)
            total = e["kinetic"] + e["strain"] + e["hourglass"]
            peak = max(peak, total)
            balance.append(e["balance"])
            hg_max_ratio = max(hg_max_ratio, e["hourglass"] / max(e["strain"], 1e-30))
    keep = np.isfinite(y)
    f = 1.0 / _zero_crossing_period(t[keep], y[keep])
    drift = (max(balance) - min(balance)) / peak
    return [
        _result("cantilever 80x8x8 first bending frequency", f, CANTILEVER_FREQUENCY, FREQUENCY_TOL, "Hz"),
        _result("cantilever free vibration: energy balance drift / peak energy", drift, 0.0,
                ENERGY_DRIFT_TOL, "-", error=drift),
        _result("cantilever free vibration: hourglass / strain energy", hg_max_ratio, 0.0,
                HOURGLASS_RATIO_TOL, "-", error=hg_max_ratio),
    ]


def _bar(n, device, lateral_fixed, absorbing=None, axis=2, material=None, length=1.0):
    """A column of n cubes along z, loaded at the top face; returns model, solver, top/bottom sets."""
    b = ModelBuilder()
    mat = material or Material(name="soil", density=2000.0, youngs_modulus=1.2e8, poisson=0.3)
    b.add_material(mat)
    h = length / n
    b.add_block("bar", (0, 0, 0), (h, h, length), (1, 1, n), 0)
    if lateral_fixed:
        b.fix("all", dofs=(0, 1))
    bottom = b.add_node_set("bottom", where=lambda x, y, z: z < 1e-9)
    top = b.add_node_set("top", where=lambda x, y, z: z > length - 1e-9)
    if absorbing == "absorbing":
        b.add_absorbing_plane(2, 0.0)
    elif absorbing == "fixed":
        b.fix("bottom")
    return b, mat, top, bottom


def case_bar_wave(device) -> list[CaseResult]:
    """1-D waves in a column of 200 elements under a step traction σ on the top face: the
    half-amplitude arrival at mid-height against L/2c, and the particle velocity against σ/(ρc),
    for c = c_d = sqrt((λ+2μ)/ρ) (lateral DOFs fixed: uniaxial strain) and c = c_0 = sqrt(E/ρ)
    (lateral faces free, wavelength ≫ width: uniaxial stress)."""
    out = []
    for lateral_fixed in (True, False):
        n = 200
        b, mat, top, _ = _bar(n, device, lateral_fixed)
        area = (1.0 / n) ** 2
        sigma = 1e4
        b.add_load("top", (0.0, 0.0, -sigma * area))
        model = b.finalize(device)
        solver = ExplicitSolver(model)
        c = mat.p_wave_speed if lateral_fixed else mat.bar_wave_speed
        dt = solver.stable_dt()
        mid = np.flatnonzero(np.abs(model.mesh.nodes[:, 2] - 0.5) < 1e-9)
        s0, s1 = model.state(track_energy=False), model.state(track_energy=False)
        t_end = 0.9 / c
        steps = int(t_end / dt)
        ts, vs = [], []
        for k in range(steps):
            solver.step(s0, s1, Control(), dt)
            s0, s1 = s1, s0
            if k % 2 == 0:
                ts.append((k + 1) * dt)
                vs.append(-float(s0.node_v.numpy()[mid, 2].mean()))
        ts, vs = np.array(ts), np.array(vs)
        v_ref = sigma / (mat.density * c)
        i = int(np.argmax(vs >= 0.5 * v_ref))
        t_half = ts[i - 1] + (0.5 * v_ref - vs[i - 1]) * (ts[i] - ts[i - 1]) / (vs[i] - vs[i - 1])
        plateau = vs[(ts > 0.6 / c) & (ts < 0.85 / c)].mean()
        label = "dilatational c_d (uniaxial strain)" if lateral_fixed else "bar c_0 (uniaxial stress)"
        out.append(_result(f"bar wave arrival time, {label}", t_half, 0.5 / c, WAVE_TIME_TOL, "s"))
        out.append(_result(f"bar wave particle velocity, {label}", plateau, v_ref, WAVE_AMPLITUDE_TOL, "m/s"))
    return out


def case_absorbing(device) -> list[CaseResult]:
    """A P and an S pulse (half-sine traction on the top face of a 100-element column, lateral
    DOFs constrained to the wave's polarisation) hit the bottom at normal incidence. The energy
    left in the column after the pulse has had time to leave, relative to the energy put in, is the
    reflected fraction: < 1 % with the Lysmer–Kuhlemeyer boundary, ~100 % with a fixed bottom.
    Bulk viscosity is off here so that the energy account isolates the boundary."""
    out = []
    for wave in ("P", "S"):
        for bottom in ("absorbing", "fixed"):
            n = 100
            b, mat, top, bot = _bar(n, device, lateral_fixed=False, absorbing=bottom)
            free_dof = 2 if wave == "P" else 0
            b.fix("all", dofs=[d for d in (0, 1, 2) if d != free_dof])
            c = mat.p_wave_speed if wave == "P" else mat.s_wave_speed
            area = (1.0 / n) ** 2
            pulse = 20.0 / n / c  # 20 elements long
            ts = np.linspace(0, pulse, 33)
            amp = b.add_amplitude(np.append(ts, pulse * 1.01), np.append(np.sin(np.pi * ts / pulse), 0.0))
            f = np.zeros(3)
            f[free_dof] = -1e4 * area
            b.add_load("top", f, amplitude=amp)
            model = b.finalize(device)
            solver = ExplicitSolver(model, SolverConfig(bulk_linear=0.0, bulk_quadratic=0.0))
            dt = solver.stable_dt()
            s0, s1 = model.state(), model.state()
            # the pulse enters (t = pulse), travels down (1/c) and its reflection would be back
            # in the column by 1/c later; measure when the incident pulse has fully left.
            t_in = pulse * 1.01
            t_end = t_in + 1.3 / c
            steps = int(t_end / dt)
            e_in = None
            for k in range(steps):
                solver.step(s0, s1, Control(), dt)
                s0, s1 = s1, s0
                if e_in is None and (k + 1) * dt >= t_in:
                    e = solver.energies(s0)
                    e_in = e["kinetic"] + e["strain"]
            e = solver.energies(s0)
            left = (e["kinetic"] + e["strain"] + e["hourglass"]) / e_in
            if bottom == "absorbing":
                out.append(_result(f"absorbing boundary, {wave} wave: reflected energy fraction", left, 0.0,
                                   ABSORB_TOL, "-", error=left))
            else:
                out.append(CaseResult(f"fixed boundary, {wave} wave: reflected energy fraction", left, 1.0,
                                      abs(left - 1.0), 1 - FIXED_REFLECT_MIN, bool(left >= FIXED_REFLECT_MIN), "-"))
    return out


def _single_element(device, mat, lateral="uniaxial_stress"):
    """A unit cube on symmetry planes x=0, y=0, z=0 (free lateral expansion)."""
    b = ModelBuilder()
    b.add_material(mat)
    b.add_block("cube", (0, 0, 0), (1, 1, 1), (1, 1, 1), 0)
    b.add_symmetry_plane(0, 0.0)
    b.add_symmetry_plane(1, 0.0)
    b.add_symmetry_plane(2, 0.0)
    top = b.add_node_set("top", where=lambda x, y, z: z > 1 - 1e-9)
    return b, top


PRONY_TEST = dict(g=(0.3, 0.2, 0.25), tau=(0.01, 0.1, 1.0))


def prony_creep_reference(E0, g, tau, t):
    """Creep compliance J(t) [1/Pa] of a 1-D generalised Maxwell model (spring E∞ = E0(1−Σg) in
    parallel with Maxwell arms E_i = g_i E0, η_i = E_i τ_i) under unit stress, by integrating its
    ODEs with a stiff solver at tight tolerance: independent of the FE recursion."""
    from scipy.integrate import solve_ivp

    g = np.asarray(g)
    tau = np.asarray(tau)
    Ei = g * E0
    Einf = E0 * (1 - g.sum())
    # state: total strain ε and arm viscous strains ε_v,i; σ = E∞ ε + Σ E_i (ε − ε_v,i) = 1
    # dε_v,i/dt = E_i (ε − ε_v,i)/η_i = (ε − ε_v,i)/τ_i; ε from the stress constraint.
    def eps_of(ev):
        return (1.0 + np.sum(Ei * ev)) / (Einf + Ei.sum())

    def rhs(_, ev):
        return (eps_of(ev) - ev) / tau

    sol = solve_ivp(rhs, (0, t[-1]), np.zeros(len(g)), method="Radau", t_eval=t, rtol=1e-10, atol=1e-14)
    return np.array([eps_of(ev) for ev in sol.y.T])


def case_prony(device) -> list[CaseResult]:
    """Prony series on one element (E0 = 10 MPa, ν = 0.3, 3 terms, relax="all"): (1) a strain step
    held (explicit step kernel, uniaxial strain): σ(t)/σ(0) against 1 − Σ g_i(1 − e^(−t/τ_i));
    (2) a constant uniaxial stress (quasi-static, log-spaced increments): ε(t)/σ against the creep
    compliance from the generalised-Maxwell ODEs."""
    g, tau = PRONY_TEST["g"], PRONY_TEST["tau"]
    mat = Material(name="visco", density=1000.0, youngs_modulus=1e7, poisson=0.3, prony_g=g, prony_tau=tau)
    out = []
    # (1) relaxation: impose u_z = ε0 z in one increment, then hold (v = 0) for the history
    b, top = _single_element(device, mat)
    model = b.finalize(device)
    solver = ExplicitSolver(model)
    eps0 = 1e-4
    s0, s1 = model.state(record_stress=True), model.state(record_stress=True)
    u = np.zeros((model.node_count, 3))
    u[:, 2] = eps0 * model.mesh.nodes[:, 2]
    dt = 1e-5
    s0.node_u.assign(u)
    s0.node_v.assign(u / dt)  # the step's increment: strain goes 0 -> ε0 over the first dt
    ts = np.geomspace(1e-3, 3.0, 30)
    ref = 1 - sum(gi * (1 - np.exp(-ts / ti)) for gi, ti in zip(g, tau))
    got = []
    t = 0.0
    k = 0
    for target in ts:
        while t < target - 1e-12:
            step = min(dt if k == 0 else max(dt, t * 0.02), target - t) if k else dt
            solver.step(s0, s1, Control(), step)
            s0, s1 = s1, s0
            s0.node_u.assign(u)  # hold the strain
            s0.node_v.zero_()
            t += step
            k += 1
        got.append(s0.hex_stress.numpy()[0, 2])
    got = np.array(got) / (mat.lame_lambda + 2 * mat.shear_modulus) / eps0
    err = float(np.max(np.abs(got - ref) / ref))
    out.append(_result("Prony relaxation after a strain step (max rel. error over 1 ms..3 s)", err, 0.0,
                       PRONY_TOL, "-", error=err))
    # (2) creep: constant 0.1 MPa on the top face, quasi-static increments
    b, top = _single_element(device, mat)
    sigma = 1e5
    b.add_load("top", (0.0, 0.0, -sigma * 1.0))
    model = b.finalize(device)
    solver = ExplicitSolver(model)
    s0, s1 = model.state(track_energy=False), model.state(track_energy=False)
    times = np.concatenate([[0.0], np.geomspace(1e-4, 10.0, 241)])
    strain = []
    for k in range(1, len(times)):
        solver.solve_static(s0, s1, Control(), dt=times[k] - times[k - 1], tol=1e-9)
        s0, s1 = s1, s0
        strain.append(-float(s0.node_u.numpy()[top, 2].mean()))
    J = np.array(strain) / sigma
    J_ref = prony_creep_reference(mat.youngs_modulus, g, tau, times[1:])
    sel = times[1:] >= 1e-3
    err = float(np.max(np.abs(J[sel] - J_ref[sel]) / J_ref[sel]))
    out.append(_result("Prony creep under constant stress (max rel. error over 1 ms..10 s)", err, 0.0,
                       PRONY_TOL, "-", error=err))
    return out


def case_oscillator(device) -> list[CaseResult]:
    """A stiff block (m = 7.85 kg) on four grounded vertical spring–dashpots (k, c): free decay
    frequency against sqrt(k/m)/2π and damping ratio (logarithmic decrement) against c/(2 sqrt(km))."""
    b = ModelBuilder()
    b.add_material(Material(name="rigid", density=RHO_STEEL, youngs_modulus=2e13, poisson=0.3))
    b.add_block("block", (0, 0, 0), (0.1, 0.1, 0.1), (1, 1, 1), 0)
    b.fix("all", dofs=(0, 1))
    bottom = b.add_node_set("bottom", where=lambda x, y, z: z < 1e-9)
    k_total, zeta = 4e6, 0.02
    mass = RHO_STEEL * 1e-3
    c_total = 2 * zeta * math.sqrt(k_total * mass)
    for i in bottom:
        b.add_connector(int(i), -1, stiffness=k_total / 4, damping=c_total / 4, axis=2)
    model = b.finalize(device)
    solver = ExplicitSolver(model, SolverConfig(bulk_linear=0.0, bulk_quadratic=0.0))
    s0, s1 = model.state(), model.state()
    s0.node_v.assign(np.tile([0.0, 0.0, 1.0], (model.node_count, 1)))
    dt = solver.stable_dt()
    f_ref = math.sqrt(k_total / mass) / (2 * math.pi)
    steps = int(10.5 / f_ref / dt)
    ts, zs = np.zeros(steps), np.zeros(steps)
    for k in range(steps):
        solver.step(s0, s1, Control(), dt)
        s0, s1 = s1, s0
        ts[k] = (k + 1) * dt
        zs[k] = float(s0.node_u.numpy()[:, 2].mean())  # centre of mass: no internal vibration
    fd = 1.0 / _zero_crossing_period(ts, zs)
    f_n = fd / math.sqrt(1 - zeta ** 2)
    # one peak per half period: the largest |z| between consecutive zero crossings
    cross = np.flatnonzero(np.sign(zs[:-1]) != np.sign(zs[1:]))
    peaks = [np.abs(zs[a + 1:b + 1]).max() for a, b in zip(cross[:-1], cross[1:])]
    delta = 2.0 * math.log(peaks[0] / peaks[-1]) / (len(peaks) - 1)
    zeta_got = delta / math.sqrt(4 * math.pi ** 2 + delta ** 2)
    return [
        _result("connector oscillator natural frequency", f_n, f_ref, OSCILLATOR_TOL, "Hz"),
        _result("connector oscillator damping ratio", zeta_got, zeta, OSCILLATOR_TOL, "-"),
    ]


def case_bad_input(device) -> list[CaseResult]:
    """Bad input raises a clear error that names the problem."""
    checks = []

    def expect(label, fn, words):
        try:
            fn()
        except (ValueError, KeyError) as exc:
            ok = all(w in str(exc) for w in words)
            checks.append(CaseResult(f"bad input: {label}", 1.0, 1.0, 0.0 if ok else 1.0, 0.0, ok, "", str(exc)))
            return
        checks.append(CaseResult(f"bad input: {label}", 0.0, 1.0, 1.0, 0.0, False, "", "no error raised"))

    expect("non-positive modulus", lambda: Material(density=1.0, youngs_modulus=-1.0, poisson=0.3),
           ["youngs_modulus"])
    expect("non-positive density", lambda: Material(density=0.0, youngs_modulus=1.0, poisson=0.3), ["density"])
    expect("Poisson's ratio 0.5", lambda: Material(density=1.0, youngs_modulus=1.0, poisson=0.5), ["poisson"])

    def inverted():
        b = ModelBuilder()
        b.add_material(steel())
        b.add_hexes("bad", np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1],
                                     [1, 1, 1], [0, 1, 1]], float), [[4, 5, 6, 7, 0, 1, 2, 3]], 0)
        b.finalize(device)

    expect("inverted element", inverted, ["inverted"])

    def missing_set():
        b = ModelBuilder()
        b.add_material(steel())
        b.add_block("a", (0, 0, 0), (1, 1, 1), (1, 1, 1), 0)
        b.fix("no_such_set")

    expect("unknown node set", missing_set, ["no_such_set"])
    return checks


ALL_CASES = {
    "patch": case_patch,
    "cantilever_static": case_cantilever_static,
    "cantilever_dynamic": case_cantilever_dynamic,
    "bar_wave": case_bar_wave,
    "absorbing": case_absorbing,
    "prony": case_prony,
    "oscillator": case_oscillator,
    "bad_input": case_bad_input,
}


def run_all(device="cpu", names=None) -> list[CaseResult]:
    """Run the named verification groups (all by default) on ``device``."""
    results = []
    for name, fn in ALL_CASES.items():
        if names is None or name in names:
            results.extend(fn(device))
    return results
