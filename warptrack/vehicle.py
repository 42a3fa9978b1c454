"""The vehicle: parameters, the 10-DOF vertical model, Hertz contact, and device wrappers.

The model (Zhai, *Vehicle–Track Coupled Dynamics*, the standard vertical multibody model)
-------------------------------------------------------------------------------------------
A car body on two bogies, each on two wheelsets; vertical motion only. DOF order (``DOF_NAMES``):

    0 Zc   car-body heave [m]         1 βc   car-body pitch [rad]
    2 Zt1  front-bogie heave [m]      3 βt1  front-bogie pitch [rad]
    4 Zt2  rear-bogie heave [m]       5 βt2  rear-bogie pitch [rad]
    6..9 Zw1..Zw4  wheelset heaves [m], wheelset 1 leading

Heaves are positive **up** (z up, as the mesh); pitches positive **nose-up** (a point a distance s
ahead of a body's centre rises by s·β). DOFs are measured from the configuration in which every
wheel just touches the undeformed smooth rail with no force: gravity is a load, and the static
state (:func:`static_equilibrium`) has compressed springs and Hertz contacts.

Geometry (travel in +x): the bogie centres lie ±lv from the car-body centre, the wheelsets ±lb
from their bogie centre; the leading wheelset is at ``x_lead`` and the others are ``0, 2lb, 2lv,
2lv + 2lb`` behind it (``wheel_offsets``).

Suspension: a secondary spring–dashpot between the car body at ±lv and each bogie centre, a
primary spring–dashpot between each bogie at ±lb and each wheelset. Wheelsets couple to the rail
only through the Hertz contact, which is not in K.

Forms (Zhai's convention: primary values per axle box, secondary per bogie side)
-------------------------------------------------------------------------------
- ``"half"``: one rail of a symmetric vehicle: half the masses and inertias, springs as listed,
  4 contacts on rail 0. Each contact carries the full static wheel load (~71 kN).
- ``"full"``: both rails: full masses and inertias, twice the per-side spring and damper values,
  8 contacts (contact c on rail c // 4, wheelset c % 4), the two rails' forces summed on the
  wheelset heave.

Device wrappers
---------------
:func:`eval_wheel_rail_forces` and :func:`advance_vehicle` launch the kernels of
:mod:`warptrack.kernels.vehicle` on plain Warp arrays, allocate nothing and never synchronise, so a
solver step that calls them can be captured in a CUDA graph. Every time-varying input (vehicle
position, speed) lives in a device array for that reason. :class:`VehicleArrays` builds the
arrays from a :class:`VehicleSystem`. The order within one step is: clear ``node_f``, track
internal forces at u_n, ``eval_wheel_rail_forces`` (uses u_n, q_n, x_n), ``advance_vehicle``
(q_n, v_{n−1/2} → q_{n+1}, v_{n+1/2}), track update.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import warp as wp

from .kernels import vehicle as vehicle_kernels

GRAVITY = 9.81
"""Standard gravity [m/s²] used for the static loads."""

DOF_NAMES = ("Zc", "beta_c", "Zt1", "beta_t1", "Zt2", "beta_t2", "Zw1", "Zw2", "Zw3", "Zw4")
DOF_COUNT = 10
CAR_HEAVE, CAR_PITCH = 0, 1
BOGIE_HEAVE = (2, 4)
BOGIE_PITCH = (3, 5)
WHEELSET_HEAVE = (6, 7, 8, 9)
WHEELSET_COUNT = 4


def zhai_hertz_constant(wheel_radius: float) -> float:
    """Hertz constant G [m/N^(2/3)] of a worn (LM) tread: 3.86·R^-0.115·1e-8 (Zhai).

    The paper prints the exponent as 0.155; NOTES.md explains why −0.115 is meant."""
    return 3.86 * wheel_radius**-0.115 * 1e-8


@dataclass(frozen=True, kw_only=True)
class VehicleParams:
    """Vehicle parameters. Defaults: the paper's Table 6 (CRH-type EMU), with the inputs the paper
    leaves out taken from NOTES.md. Masses and inertias are those of the whole vehicle;
    stiffness and damping are per axle box (primary) and per bogie side (secondary). ``form``
    decides how they enter the model (see the module docstring)."""

    form: str = "half"
    """``"half"`` (one rail, symmetric model) or ``"full"`` (both rails)."""
    car_body_mass: float = 42400.0
    """Car-body mass Mc [kg] (Table 6)."""
    bogie_mass: float = 3400.0
    """Mass of one bogie frame Mt [kg] (Table 6)."""
    wheelset_mass: float = 2200.0
    """Mass of one wheelset Mw [kg] (Table 6)."""
    car_body_pitch_inertia: float = 2.74e6
    """Car-body pitch inertia Jc [kg·m²] (Table 6)."""
    bogie_pitch_inertia: float = 7.2e3
    """Bogie pitch inertia Jt [kg·m²] (Table 6)."""
    primary_stiffness: float = 1.04e7
    """Primary stiffness per axle box Kp [N/m] (Table 6). Other sources of this parameter set give
    1.04e6 (NOTES.md); 1.04e7 is what the paper ran and puts the bogie bounce near 18 Hz."""
    primary_damping: float = 5.0e4
    """Primary damping per axle box Cp [N·s/m] (Table 6)."""
    secondary_stiffness: float = 4.0e5
    """Secondary stiffness per bogie side Ks [N/m] (Table 6)."""
    secondary_damping: float = 5.0e4
    """Secondary damping per bogie side Cs [N·s/m] (Table 6)."""
    half_bogie_distance: float = 8.75
    """Half the distance between bogie centres lv [m] (CRH2/CRH380A, NOTES.md)."""
    half_wheelbase: float = 1.25
    """Half the bogie wheelbase lb [m] (NOTES.md)."""
    wheel_radius: float = 0.43
    """Rolling radius R [m] (860 mm wheels, NOTES.md)."""
    friction: float = 0.3
    """Wheel–rail friction coefficient μ [-]: tangential force μ·q on the rail (paper §2.3)."""
    hertz_g: float | None = None
    """Hertz constant G [m/N^(2/3)]; None: Zhai's worn-tread formula at ``wheel_radius``."""
    gravity: float = GRAVITY
    """Gravitational acceleration [m/s²]."""

    def __post_init__(self):
        self.validate()

    def validate(self):
        """Raise ValueError naming the first field outside its allowed range."""

        def bad(name, rule):
            value = getattr(self, name)
            raise ValueError(f"VehicleParams.{name} must be {rule}, got {value!r}")

        if self.form not in ("half", "full"):
            bad("form", "'half' or 'full'")
        positive = {
            "car_body_mass": "[kg]",
            "bogie_mass": "[kg]",
            "wheelset_mass": "[kg]",
            "car_body_pitch_inertia": "[kg·m²]",
            "bogie_pitch_inertia": "[kg·m²]",
            "primary_stiffness": "[N/m]",
            "secondary_stiffness": "[N/m]",
            "half_bogie_distance": "[m]",
            "half_wheelbase": "[m]",
            "wheel_radius": "[m]",
        }
        for name, unit in positive.items():
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0.0):
                bad(name, f"a finite number > 0 {unit}")
        for name, unit in {"primary_damping": "[N·s/m]", "secondary_damping": "[N·s/m]",
                           "gravity": "[m/s²]"}.items():
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0.0):
                bad(name, f"a finite number >= 0 {unit}")
        if not (isinstance(self.friction, (int, float)) and 0.0 <= self.friction <= 1.0):
            bad("friction", "in [0, 1]")
        if self.half_wheelbase >= self.half_bogie_distance:
            bad("half_wheelbase", f"< half_bogie_distance = {self.half_bogie_distance} [m]")
        if self.hertz_g is not None and not (
            isinstance(self.hertz_g, (int, float)) and math.isfinite(self.hertz_g)
            and self.hertz_g > 0.0
        ):
            bad("hertz_g", "None or a finite number > 0 [m/N^(2/3)]")

    @property
    def hertz_constant(self) -> float:
        """G [m/N^(2/3)] in use (``hertz_g`` or Zhai's formula)."""
        return self.hertz_g if self.hertz_g is not None else zhai_hertz_constant(self.wheel_radius)

    @property
    def rail_count(self) -> int:
        """Rails the model spans: 1 (half) or 2 (full)."""
        return 1 if self.form == "half" else 2

    def replace(self, **changes) -> "VehicleParams":
        """A copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


PAPER_VEHICLE = VehicleParams()
"""The paper preset (Table 6 + NOTES.md defaults), half form."""


@dataclass(frozen=True, kw_only=True)
class VehicleSystem:
    """A linear multibody vehicle with a diagonal mass matrix and Hertz wheel contacts (numpy).

    ``dof_count`` n, ``contact_count`` c. Built by :func:`vehicle_system` (10 DOFs) or
    :func:`quarter_car_system` (2 DOFs, for tests)."""

    mass: np.ndarray
    """Diagonal of M [kg or kg·m²], shape [n]."""
    stiffness: np.ndarray
    """Suspension stiffness K [N/m, N·m/rad], shape [n, n]."""
    damping: np.ndarray
    """Suspension damping C [N·s/m, N·m·s/rad], shape [n, n]."""
    gravity_force: np.ndarray
    """Generalised gravity load [N or N·m], shape [n] (−m·g on heaves, z up)."""
    wheel_dof: np.ndarray
    """DOF index of each contact's wheel heave, int, shape [c]."""
    wheel_offset: np.ndarray
    """Distance of each contact behind the leading wheelset [m], shape [c]."""
    wheel_rail: np.ndarray
    """Rail index of each contact, int, shape [c]."""
    hertz_g: float
    """Hertz constant G [m/N^(2/3)]."""
    friction: float = 0.0
    """Friction coefficient μ [-] for the tangential rail load."""

    @property
    def dof_count(self) -> int:
        return self.mass.size

    @property
    def contact_count(self) -> int:
        return self.wheel_dof.size

    @property
    def rail_count(self) -> int:
        return int(self.wheel_rail.max()) + 1


def wheel_offsets(params: VehicleParams) -> np.ndarray:
    """Distances [m] of wheelsets 1..4 behind the leading one: 0, 2lb, 2lv, 2lv + 2lb."""
    lv, lb = params.half_bogie_distance, params.half_wheelbase
    return np.array([0.0, 2.0 * lb, 2.0 * lv, 2.0 * lv + 2.0 * lb])


def wheel_positions(params: VehicleParams, x_lead):
    """Wheelset positions x_k [m], shape [..., 4], for leading-wheelset position(s) ``x_lead``
    [m] (e.g. x_lead = x0 + v·t)."""
    return np.asarray(x_lead, dtype=float)[..., None] - wheel_offsets(params)


def _spring_rows(params: VehicleParams):
    """Elongation rows a (e = a·q, positive = extension) of the 2 secondary and 4 primary
    springs, in that order."""
    lv, lb = params.half_bogie_distance, params.half_wheelbase
    rows = []
    for bogie, sign in zip(range(2), (1.0, -1.0)):  # front bogie at +lv, rear at −lv
        a = np.zeros(DOF_COUNT)
        a[BOGIE_HEAVE[bogie]] = 1.0
        a[CAR_HEAVE] = -1.0
        a[CAR_PITCH] = -sign * lv
        rows.append(a)
    for w in range(WHEELSET_COUNT):
        bogie, sign = divmod(w, 2)
        sign = 1.0 if sign == 0 else -1.0  # first wheelset of a bogie is ahead of its centre
        a = np.zeros(DOF_COUNT)
        a[WHEELSET_HEAVE[w]] = 1.0
        a[BOGIE_HEAVE[bogie]] = -1.0
        a[BOGIE_PITCH[bogie]] = -sign * lb
        rows.append(a)
    return np.array(rows)


def _form_factors(params: VehicleParams):
    """(mass factor, spring factor) of the model form."""
    return (0.5, 1.0) if params.form == "half" else (1.0, 2.0)


def mass_matrix(params: VehicleParams) -> np.ndarray:
    """Diagonal mass matrix M, shape [10, 10], [kg] on heaves and [kg·m²] on pitches."""
    fm, _ = _form_factors(params)
    p = params
    diag = [p.car_body_mass, p.car_body_pitch_inertia,
            p.bogie_mass, p.bogie_pitch_inertia, p.bogie_mass, p.bogie_pitch_inertia,
            p.wheelset_mass, p.wheelset_mass, p.wheelset_mass, p.wheelset_mass]
    return np.diag(fm * np.array(diag))


def _assemble(params: VehicleParams, secondary: float, primary: float) -> np.ndarray:
    _, fk = _form_factors(params)
    rows = _spring_rows(params)
    values = fk * np.array([secondary] * 2 + [primary] * 4)
    return (rows.T * values) @ rows


def stiffness_matrix(params: VehicleParams) -> np.ndarray:
    """Suspension stiffness matrix K, shape [10, 10] (Σ k·aᵀa over the springs)."""
    return _assemble(params, params.secondary_stiffness, params.primary_stiffness)


def damping_matrix(params: VehicleParams) -> np.ndarray:
    """Suspension damping matrix C, shape [10, 10] (same topology as K)."""
    return _assemble(params, params.secondary_damping, params.primary_damping)


def gravity_force(params: VehicleParams) -> np.ndarray:
    """Generalised gravity load [N], shape [10]: −m·g on the heaves, 0 on the pitches."""
    m = np.diag(mass_matrix(params)).copy()
    m[[CAR_PITCH, *BOGIE_PITCH]] = 0.0
    return -params.gravity * m


def vehicle_system(params: VehicleParams = PAPER_VEHICLE) -> VehicleSystem:
    """The 10-DOF vertical model of ``params`` as a :class:`VehicleSystem`."""
    rails = params.rail_count
    wheel = np.tile(np.arange(WHEELSET_COUNT), rails)
    return VehicleSystem(
        mass=np.diag(mass_matrix(params)).copy(),
        stiffness=stiffness_matrix(params),
        damping=damping_matrix(params),
        gravity_force=gravity_force(params),
        wheel_dof=np.asarray(WHEELSET_HEAVE)[wheel].astype(np.int32),
        wheel_offset=wheel_offsets(params)[wheel],
        wheel_rail=np.repeat(np.arange(rails), WHEELSET_COUNT).astype(np.int32),
        hertz_g=params.hertz_constant,
        friction=params.friction,
    )


def quarter_car_system(*, sprung_mass, unsprung_mass, stiffness, damping, hertz_g,
                       gravity=GRAVITY) -> VehicleSystem:
    """A quarter car: DOF 0 sprung-mass heave, DOF 1 wheel heave [m], one contact; a spring
    ``stiffness`` [N/m] and dashpot ``damping`` [N·s/m] between them."""
    a = np.array([[1.0, -1.0]])
    return VehicleSystem(
        mass=np.array([sprung_mass, unsprung_mass], dtype=float),
        stiffness=stiffness * (a.T @ a),
        damping=damping * (a.T @ a),
        gravity_force=-gravity * np.array([sprung_mass, unsprung_mass], dtype=float),
        wheel_dof=np.array([1], dtype=np.int32),
        wheel_offset=np.zeros(1),
        wheel_rail=np.zeros(1, dtype=np.int32),
        hertz_g=float(hertz_g),
    )


# -- Hertz contact ----------------------------------------------------------------------------
def hertz_force(dz, G):
    """Hertz normal force q = (δ/G)^(3/2) [N] for compression δ = ``dz`` > 0 [m], else 0."""
    dz = np.asarray(dz, dtype=float)
    return np.where(dz > 0.0, np.abs(dz / G) ** 1.5, 0.0)


def hertz_compression(P, G):
    """Compression δ = G·P^(2/3) [m] under a normal load P >= 0 [N]."""
    P = np.asarray(P, dtype=float)
    if np.any(P < 0.0):
        raise ValueError("hertz_compression: the load P must be >= 0 [N]")
    return G * P ** (2.0 / 3.0)


def hertz_stiffness(P, G):
    """Linearised contact stiffness dq/dδ = 1.5·P^(1/3)/G [N/m] about a static load P [N]."""
    return 1.5 * np.cbrt(np.asarray(P, dtype=float)) / G


# -- statics and modes ------------------------------------------------------------------------
def _contacts_per_dof(system: VehicleSystem):
    return np.bincount(system.wheel_dof, minlength=system.dof_count)


def static_equilibrium(system: VehicleSystem, iterations: int = 8, rail_z=None):
    """Static state: ``(q [n], contact loads [N] shape [c])``.

    Wheel heaves sit at ``rail_z − G·P^(2/3)`` (Hertz compression below the rail top; for a
    wheelset on two rails, the mean of its contacts); the body DOFs solve
    K_ff q_f = f_f − K_fw q_w. ``rail_z`` [m], shape [c] or scalar: the rail-top height under
    each contact (e.g. the track's gravity-preload deflection plus the irregularity there);
    None: a rigid smooth rail (0). Converges in one pass for a statically determinate layout."""
    n = system.dof_count
    wheels = np.unique(system.wheel_dof)
    free = np.setdiff1d(np.arange(n), wheels)
    per = _contacts_per_dof(system)
    K, f = system.stiffness, system.gravity_force
    z0 = np.broadcast_to(np.asarray(0.0 if rail_z is None else rail_z, dtype=float),
                         system.wheel_dof.shape)
    q = np.zeros(n)
    for _ in range(iterations):
        rhs = f[free] - K[np.ix_(free, wheels)] @ q[wheels]
        q[free] = np.linalg.solve(K[np.ix_(free, free)], rhs)
        load_dof = K[wheels] @ q - f[wheels]  # what the rail must push up on each wheel DOF
        load = load_dof[np.searchsorted(wheels, system.wheel_dof)] / per[system.wheel_dof]
        if np.any(load <= 0.0):
            raise ValueError("static_equilibrium: a wheel carries no load")
        q_w_new = z0 - hertz_compression(load, system.hertz_g)
        q_w_new = np.array([q_w_new[system.wheel_dof == d].mean() for d in wheels])
        q[wheels] = q_w_new
    return q, load


def static_wheel_loads(params: VehicleParams = PAPER_VEHICLE) -> np.ndarray:
    """Static load [N] of each wheel–rail contact, shape [4] (half) or [8] (full)."""
    return static_equilibrium(vehicle_system(params))[1]


def natural_frequencies(params: VehicleParams = PAPER_VEHICLE) -> np.ndarray:
    """Undamped natural frequencies [Hz] of the vehicle on rigid, fixed wheelsets (6 modes,
    ascending): car-body bounce and pitch ~1 Hz, bogie pitch ~15 Hz and bounce ~18 Hz with the
    paper's primary stiffness."""
    from scipy.linalg import eigh

    free = [CAR_HEAVE, CAR_PITCH, *BOGIE_HEAVE, *BOGIE_PITCH]
    K = stiffness_matrix(params)[np.ix_(free, free)]
    M = mass_matrix(params)[np.ix_(free, free)]
    w2 = eigh(K, M, eigvals_only=True)
    return np.sqrt(np.clip(w2, 0.0, None)) / (2.0 * math.pi)


# -- irregularity tables ----------------------------------------------------------------------
def irregularity_table(profiles, rail_count: int = 1, dx=None):
    """Uniform irregularity table ``(x0 [m], dx [m], values [m] shape [rail_count, n])``.

    ``profiles``: one :class:`~warptrack.irregularity.Profile` (used on every rail) or a list of
    ``rail_count`` profiles on a common uniform grid."""
    if not isinstance(profiles, (list, tuple)):
        profiles = [profiles] * rail_count
    if len(profiles) != rail_count:
        raise ValueError(f"irregularity_table: {len(profiles)} profiles for {rail_count} rails")
    tables = [p.uniform_table(dx) for p in profiles]
    x0, d = tables[0][0], tables[0][1]
    n = min(t[2].size for t in tables)
    for t in tables[1:]:
        if not (math.isclose(t[0], x0) and math.isclose(t[1], d)):
            raise ValueError("irregularity_table: the rails' profiles need the same x0 and dx")
    return x0, d, np.stack([t[2][:n] for t in tables])


def _sample_table(values, rows, x0, dx, x):
    """numpy twin of the kernel's ``sample_uniform_table`` (clamped linear interpolation)."""
    n = values.shape[1]
    s = (x - x0) / dx
    i = np.clip(np.floor(s).astype(np.int64), 0, n - 2)
    w = s - i
    out = (1.0 - w) * values[rows, i] + w * values[rows, i + 1]
    out = np.where(s <= 0.0, values[rows, 0], out)
    return np.where(s >= n - 1, values[rows, n - 1], out)


# -- numpy reference integrator ---------------------------------------------------------------
def integrate_rigid_rail(system: VehicleSystem, *, table, speed, x_lead, dt, steps,
                         q0=None, v0=None):
    """Central-difference run of ``system`` on a rigid rail with irregularity ``table``.

    The same scheme as the device kernels (module docstring of :mod:`warptrack.kernels.vehicle`):
    damping on v_{n−1/2}, velocities at half steps. ``table`` = ``(x0, dx, values[rail, n])`` as
    from :func:`irregularity_table`; ``speed`` [m/s]; ``x_lead`` [m] leading-wheel position at
    t = 0; ``q0`` defaults to :func:`static_equilibrium`, ``v0`` (= v_{−1/2}) to 0.

    Returns a dict of histories at t_n = n·dt, n = 0 … steps−1: ``t`` [s], ``x`` [m], ``q`` [n
    steps, dof], ``v`` (v_{n−1/2}), ``wheel_force`` [N] and ``wheel_delta`` [m] (shape [steps, c]),
    ``r`` [m] (irregularity under each contact), and the final ``q_end``, ``v_end``, ``x_end``."""
    x0t, dxt, values = table
    values = np.atleast_2d(np.asarray(values, dtype=float))
    m, K, C, fg = system.mass, system.stiffness, system.damping, system.gravity_force
    dof, off, rail, G = system.wheel_dof, system.wheel_offset, system.wheel_rail, system.hertz_g
    q = static_equilibrium(system)[0] if q0 is None else np.array(q0, dtype=float)
    v = np.zeros(system.dof_count) if v0 is None else np.array(v0, dtype=float)
    x = float(x_lead)
    c = system.contact_count
    hist = {k: np.empty((steps, system.dof_count)) for k in ("q", "v")}
    hist.update({k: np.empty((steps, c)) for k in ("wheel_force", "wheel_delta", "r")})
    hist["x"] = np.empty(steps)
    for n in range(steps):
        r = _sample_table(values, rail, x0t, dxt, x - off)
        delta = r - q[dof]
        qc = hertz_force(delta, G)
        hist["q"][n], hist["v"][n], hist["x"][n] = q, v, x
        hist["wheel_force"][n], hist["wheel_delta"][n], hist["r"][n] = qc, delta, r
        f = fg - K @ q - C @ v
        np.add.at(f, dof, qc)
        v = v + dt * f / m
        q = q + dt * v
        x = x + dt * speed
    hist["t"] = dt * np.arange(steps)
    hist.update(q_end=q, v_end=v, x_end=x)
    return hist


# -- device arrays and wrappers ---------------------------------------------------------------
@dataclass
class VehicleArrays:
    """Device arrays of one vehicle (float64 throughout; int32 indices).

    Model: ``inv_mass`` [1/kg, 1/(kg·m²)] shape [10]; ``stiffness``, ``damping`` shape [10, 10];
    ``gravity_force`` [N] shape [10]; ``wheel_offset`` [m], ``wheel_dof``, ``wheel_rail`` shape
    [c]; scalars ``hertz_g`` [m/N^(2/3)] and ``friction`` [-].
    State: ``q`` [m, rad] and ``v`` (at t − dt/2) [m/s, rad/s] shape [10]; ``x`` leading-wheelset
    position [m] shape [1]. Control: ``speed`` [m/s] shape [1].
    Outputs: ``wheel_force`` [N] and ``wheel_delta`` [m] shape [c]."""

    inv_mass: wp.array
    stiffness: wp.array
    damping: wp.array
    gravity_force: wp.array
    wheel_offset: wp.array
    wheel_dof: wp.array
    wheel_rail: wp.array
    hertz_g: float
    friction: float
    q: wp.array
    v: wp.array
    x: wp.array
    speed: wp.array
    wheel_force: wp.array
    wheel_delta: wp.array
    contact_count: int = field(default=0)

    @classmethod
    def create(cls, system: VehicleSystem, *, x_lead: float, speed: float, device=None,
               q0=None, v0=None):
        """Upload ``system``; the state starts at ``q0`` (default: static equilibrium on a rigid
        rail), ``v0`` (default 0) and leading-wheelset position ``x_lead`` [m]."""
        if system.dof_count != DOF_COUNT:
            raise ValueError(f"VehicleArrays: the device kernels need {DOF_COUNT} DOFs, "
                             f"got {system.dof_count}")
        q = static_equilibrium(system)[0] if q0 is None else np.asarray(q0, dtype=float)
        v = np.zeros(DOF_COUNT) if v0 is None else np.asarray(v0, dtype=float)

        def f64(a):
            return wp.array(np.asarray(a, dtype=np.float64), dtype=wp.float64, device=device)

        def i32(a):
            return wp.array(np.asarray(a, dtype=np.int32), dtype=wp.int32, device=device)

        c = system.contact_count
        return cls(
            inv_mass=f64(1.0 / system.mass), stiffness=f64(system.stiffness),
            damping=f64(system.damping), gravity_force=f64(system.gravity_force),
            wheel_offset=f64(system.wheel_offset), wheel_dof=i32(system.wheel_dof),
            wheel_rail=i32(system.wheel_rail), hertz_g=float(system.hertz_g),
            friction=float(system.friction), q=f64(q), v=f64(v), x=f64([x_lead]),
            speed=f64([speed]), wheel_force=f64(np.zeros(c)), wheel_delta=f64(np.zeros(c)),
            contact_count=c,
        )


def eval_wheel_rail_forces(
    *,
    rail_top_x, rail_top_node, rail_top_start,
    wheel_offset, wheel_dof, wheel_rail, hertz_g, friction, tangent_dir,
    irregularity_x0, irregularity_dx, irregularity_values,
    node_u, vehicle_q, vehicle_x,
    wheel_force, wheel_delta, node_f,
    patch_length=0.0,
):
    """Hertz contact forces of all wheels and their loads on the rail (one launch, no sync).

    Model: ``rail_top_x`` wp.float64 [m] shape [rail_top_count], sorted ascending within each
    rail; ``rail_top_node`` wp.int32 mesh node of each entry; ``rail_top_start`` wp.int32 shape
    [rail_count + 1], rail r owning entries ``rail_top_start[r] … rail_top_start[r+1]−1``;
    ``wheel_offset`` wp.float64 [m], ``wheel_dof`` wp.int32, ``wheel_rail`` wp.int32, shape [c];
    ``hertz_g`` [m/N^(2/3)], ``friction`` μ [-], ``tangent_dir`` unit 3-vector (direction of the
    tangential load μ·q on the rail); ``irregularity_x0``, ``irregularity_dx`` [m] and
    ``irregularity_values`` wp.float64 [m] shape [rail_count, n] (z-up heights);
    ``patch_length`` h [m]: 0 (default) point contact, rail height and load by the linear shape
    functions of the two rail-top nodes bracketing the wheel; > 0 both averaged over the contact
    patch [x − h/2, x + h/2] (clipped to the rail's line).
    State in: ``node_u`` wp.vec3 [m] shape [node_count]; ``vehicle_q`` wp.float64 shape [10];
    ``vehicle_x`` wp.float64 [m] shape [1] (leading wheelset at this step).
    State out: ``wheel_force`` wp.float64 [N] shape [c] (overwritten), ``wheel_delta`` wp.float64
    [m] shape [c] (compression; < 0 separated), ``node_f`` wp.vec3 [N] (added to, not cleared:
    −q in z plus μ·q·tangent_dir, on the rail-top nodes with the weights that interpolate the
    rail height; nothing for a wheel beyond its rail's nodes, which meets a rigid rail)."""
    count = wheel_force.shape[0]
    if count == 0:
        return
    wp.launch(
        vehicle_kernels.eval_wheel_contact,
        dim=count,
        inputs=[rail_top_x, rail_top_node, rail_top_start, wheel_offset, wheel_dof, wheel_rail,
                wp.float64(hertz_g), wp.float64(friction), wp.vec3(*tangent_dir),
                wp.float64(patch_length), wp.float64(irregularity_x0),
                wp.float64(irregularity_dx), irregularity_values,
                node_u, vehicle_q, vehicle_x],
        outputs=[wheel_force, wheel_delta, node_f],
        device=wheel_force.device,
    )


def advance_vehicle(
    *,
    vehicle_inv_mass, vehicle_stiffness, vehicle_damping, vehicle_gravity_force, wheel_dof,
    vehicle_q_in, vehicle_v_in, vehicle_x_in, wheel_force,
    vehicle_speed, dt,
    vehicle_q_out, vehicle_v_out, vehicle_x_out,
):
    """One central-difference step of the 10 vehicle DOFs (one launch of 10 threads, no sync).

    Model: ``vehicle_inv_mass`` wp.float64 shape [10]; ``vehicle_stiffness``,
    ``vehicle_damping`` wp.float64 shape [10, 10]; ``vehicle_gravity_force`` wp.float64 [N] shape
    [10]; ``wheel_dof`` wp.int32 shape [c].
    State in: ``vehicle_q_in`` (q_n), ``vehicle_v_in`` (v_{n−1/2}), ``vehicle_x_in`` [m] shape
    [1]; ``wheel_force`` [N] shape [c] from :func:`eval_wheel_rail_forces` at this step.
    Control: ``vehicle_speed`` wp.float64 [m/s] shape [1]; ``dt`` [s] (the track's step).
    State out: ``vehicle_q_out`` (q_{n+1}), ``vehicle_v_out`` (v_{n+1/2}), ``vehicle_x_out``;
    they must be other arrays than the inputs (ValueError otherwise)."""
    for name, a, b in (("q", vehicle_q_in, vehicle_q_out), ("v", vehicle_v_in, vehicle_v_out),
                       ("x", vehicle_x_in, vehicle_x_out)):
        if a.ptr == b.ptr:
            raise ValueError(f"advance_vehicle: vehicle_{name}_out is vehicle_{name}_in; pass another array")
    wp.launch(
        vehicle_kernels.advance_vehicle,
        dim=DOF_COUNT,
        inputs=[vehicle_inv_mass, vehicle_stiffness, vehicle_damping, vehicle_gravity_force,
                wheel_dof, vehicle_q_in, vehicle_v_in, vehicle_x_in, wheel_force,
                vehicle_speed, wp.float64(dt)],
        outputs=[vehicle_q_out, vehicle_v_out, vehicle_x_out],
        device=vehicle_q_out.device,
    )
