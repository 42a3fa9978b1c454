"""Verification of the vehicle model, the Hertz contact, the device coupling kernels and the
closed-form references of warptrack.analytic.

References are derived in the tests themselves (hand statics, 2-DOF eigenproblems, closed-form
FRFs, a Fourier-integral solution of the moving load) or quoted from NOTES.md with the rounding
they were quoted at; none is copied from the code's output.
"""

import math

import numpy as np
import pytest
import warp as wp
from scipy import integrate

from warptrack import analytic
from warptrack.irregularity import FraPsd, Profile
from warptrack.vehicle import (
    PAPER_VEHICLE,
    VehicleArrays,
    VehicleParams,
    advance_vehicle,
    damping_matrix,
    eval_wheel_rail_forces,
    hertz_compression,
    hertz_force,
    hertz_stiffness,
    integrate_rigid_rail,
    irregularity_table,
    mass_matrix,
    natural_frequencies,
    quarter_car_system,
    static_equilibrium,
    static_wheel_loads,
    stiffness_matrix,
    vehicle_system,
    wheel_positions,
    zhai_hertz_constant,
)

# Table 6 of the paper and NOTES.md, written out again so the tests do not lean on the defaults.
MC, MT, MW = 42400.0, 3400.0, 2200.0
JC, JT = 2.74e6, 7.2e3
KP, CP, KS, CS = 1.04e7, 5.0e4, 4.0e5, 5.0e4
LV, LB, R = 8.75, 1.25, 0.43
G_HERTZ = 3.86 * R**-0.115 * 1e-8
G = 9.81


# -- parameters, statics, modes ---------------------------------------------------------------


def test_paper_preset_values():
    """The default VehicleParams is Table 6 + NOTES.md; G = 3.86·R^-0.115·1e-8 = 4.25e-8 and
    G^-1.5 = 1.14e11 N/m^1.5 as NOTES.md quotes (3 digits: rel 5e-3)."""
    p = PAPER_VEHICLE
    assert (p.car_body_mass, p.bogie_mass, p.wheelset_mass) == (MC, MT, MW)
    assert (p.car_body_pitch_inertia, p.bogie_pitch_inertia) == (JC, JT)
    assert (p.primary_stiffness, p.primary_damping) == (KP, CP)
    assert (p.secondary_stiffness, p.secondary_damping) == (KS, CS)
    assert (p.half_bogie_distance, p.half_wheelbase, p.wheel_radius, p.friction) == (LV, LB, R, 0.3)
    assert p.hertz_constant == pytest.approx(4.25e-8, rel=5e-3)
    assert p.hertz_constant**-1.5 == pytest.approx(1.14e11, rel=5e-3)
    assert zhai_hertz_constant(R) == pytest.approx(G_HERTZ, rel=1e-14)


@pytest.mark.parametrize("name,value,needle", [
    ("car_body_mass", 0.0, "car_body_mass"),
    ("wheelset_mass", -1.0, "wheelset_mass"),
    ("bogie_pitch_inertia", float("nan"), "bogie_pitch_inertia"),
    ("primary_stiffness", -1.0e7, "primary_stiffness"),
    ("secondary_damping", -5.0, "secondary_damping"),
    ("friction", 1.5, r"friction must be in \[0, 1\]"),
    ("half_wheelbase", 9.0, "half_wheelbase must be < half_bogie_distance"),
    ("form", "quarter", "form must be 'half' or 'full'"),
    ("hertz_g", -1.0, "hertz_g"),
])
def test_params_validation_names_field(name, value, needle):
    """Bad values raise ValueError naming the field and the allowed range."""
    with pytest.raises(ValueError, match=needle):
        VehicleParams(**{name: value})
    with pytest.raises(ValueError, match=r"must be"):
        PAPER_VEHICLE.replace(**{name: value})


@pytest.mark.parametrize("form", ["half", "full"])
def test_static_wheel_loads_sum_to_weight(form):
    """Static statics: the contacts carry the weight of the part of the vehicle modelled, half
    (one rail) or all of it, shared equally by the symmetric layout: P = (Mc + 2Mt + 4Mw)g/8 =
    71.1 kN per wheel (NOTES: ~70 kN). Tolerance: linear solve round-off, rel 1e-10."""
    loads = static_wheel_loads(PAPER_VEHICLE.replace(form=form))
    weight = (MC + 2 * MT + 4 * MW) * G
    n = 4 if form == "half" else 8
    assert loads.shape == (n,)
    assert loads.sum() == pytest.approx(weight * n / 8, rel=1e-10)
    np.testing.assert_allclose(loads, weight / 8, rtol=1e-10)


def test_static_equilibrium_deflections():
    """Half form at rest: wheels sink by the Hertz compression G·P^(2/3) (0.072 mm at 70 kN in
    NOTES; here P = 71.1 kN); bogies by that plus the primary deflection (Mc/2/4 + Mt/2/2)·g/Kp;
    the car body by the bogie drop plus (Mc/2/2)·g/Ks; no pitch. Tolerance rel 1e-10 (solve)."""
    s = vehicle_system(PAPER_VEHICLE)
    q, loads = static_equilibrium(s)
    P = (MC + 2 * MT + 4 * MW) * G / 8
    dw = G_HERTZ * P ** (2 / 3)
    dt_ = dw + (MC / 8 + MT / 4) * G / KP
    dc = dt_ + MC / 4 * G / KS
    np.testing.assert_allclose(q[6:], -dw, rtol=1e-10)
    np.testing.assert_allclose(q[[2, 4]], -dt_, rtol=1e-10)
    assert q[0] == pytest.approx(-dc, rel=1e-10)
    np.testing.assert_allclose(q[[1, 3, 5]], 0.0, atol=1e-12)
    assert dw == pytest.approx(0.072e-3, abs=0.002e-3)


def test_static_equilibrium_on_lowered_rail():
    """A rail top lowered uniformly by 1 mm moves every heave by −1 mm and leaves the loads
    (a rigid-body translation is in the null space of K). Round-off tolerance."""
    s = vehicle_system(PAPER_VEHICLE.replace(form="full"))
    q0, p0 = static_equilibrium(s)
    q1, p1 = static_equilibrium(s, rail_z=-1.0e-3)
    heave = [0, 2, 4, 6, 7, 8, 9]
    np.testing.assert_allclose(q1[heave] - q0[heave], -1.0e-3, rtol=1e-9)
    np.testing.assert_allclose(q1[[1, 3, 5]], q0[[1, 3, 5]], atol=1e-12)
    np.testing.assert_allclose(p1, p0, rtol=1e-10)


def _two_dof_frequencies(m1, m2, k1, k2):
    """Hz of m1 on spring k1 over m2 on spring k2 to ground: eigen of
    [[k1, −k1], [−k1, k1 + k2]] with masses [m1, m2], by the quadratic formula."""
    a = m1 * m2
    b = -(k1 * m2 + (k1 + k2) * m1)
    c = k1 * k2
    disc = math.sqrt(b * b - 4 * a * c)
    return sorted(math.sqrt((-b + s * disc) / (2 * a)) / (2 * math.pi) for s in (-1, 1))


@pytest.mark.parametrize("form", ["half", "full"])
def test_natural_frequencies_rigid_wheels(form):
    """Modes on fixed wheelsets, derived by hand (half form; the full form doubles M and K so
    its frequencies are the same):
    - symmetric bounce: (Mc/2)/2 on Ks over Mt/2 on 2Kp → ~0.97 Hz car bounce, ~17.8 Hz bogie
      bounce (NOTES: ~18 Hz with 1.04e7);
    - antisymmetric: (Jc/2)/(2 lv²) on Ks over Mt/2 on 2Kp → car pitch ~1.05 Hz, bogie bounce;
    - bogie pitch: sqrt(2 Kp lb² / (Jt/2)) / 2π (two bogies, degenerate) ~15 Hz.
    Tolerance rel 1e-9: both sides are exact eigenvalues of the same equations."""
    f = natural_frequencies(PAPER_VEHICLE.replace(form=form))
    mc, mt, jc, jt = MC / 2, MT / 2, JC / 2, JT / 2
    sym = _two_dof_frequencies(mc / 2, mt, KS, 2 * KP)
    anti = _two_dof_frequencies(jc / (2 * LV**2), mt, KS, 2 * KP)
    f_bp = math.sqrt(2 * KP * LB**2 / jt) / (2 * math.pi)
    expected = sorted([sym[0], anti[0], f_bp, f_bp, sym[1], anti[1]])
    np.testing.assert_allclose(f, expected, rtol=1e-9)
    assert 0.8 < sym[0] < 1.2 and 17.0 < sym[1] < 19.0  # NOTES' qualitative figures


def test_full_form_is_twice_half():
    """Zhai's convention: full form = full masses and twice the per-side springs, i.e. exactly
    2× the half-form M, K, C (exact in floating point: multiplications by 2)."""
    half, full = PAPER_VEHICLE, PAPER_VEHICLE.replace(form="full")
    np.testing.assert_array_equal(mass_matrix(full), 2 * mass_matrix(half))
    np.testing.assert_array_equal(stiffness_matrix(full), 2 * stiffness_matrix(half))
    np.testing.assert_array_equal(damping_matrix(full), 2 * damping_matrix(half))


def test_stiffness_matrix_structure():
    """K is symmetric, has the wheelsets coupled only through the primary springs (Kp on the
    wheel diagonal, no wheel–wheel terms), and its null space is empty once the wheelsets are
    fixed (the suspension carries every body DOF). Also the car-body pitch diagonal is
    2·Ks·lv² (half form). Exact/round-off checks."""
    K = stiffness_matrix(PAPER_VEHICLE)
    np.testing.assert_array_equal(K, K.T)
    np.testing.assert_allclose(np.diag(K)[6:], KP, rtol=1e-14)
    assert np.count_nonzero(K[6:, 6:] - np.diag(np.diag(K[6:, 6:]))) == 0
    assert K[1, 1] == pytest.approx(2 * KS * LV**2, rel=1e-14)
    assert np.linalg.matrix_rank(K[:6, :6]) == 6


def test_wheel_positions():
    """Wheelsets at 0, 2lb, 2lv, 2lv + 2lb behind the leading one (x_lead = x0 + v t)."""
    x = wheel_positions(PAPER_VEHICLE, 100.0 + 80.0 * np.array([0.0, 0.5]))
    np.testing.assert_allclose(x[0], [100.0, 97.5, 82.5, 80.0])
    np.testing.assert_allclose(x[1], x[0] + 40.0)


# -- Hertz ------------------------------------------------------------------------------------


def test_hertz_inversion_and_stiffness():
    """hertz_force(hertz_compression(P)) = P (rel 1e-12, round-off of the 2/3 and 3/2 powers);
    no force in tension; the linearised stiffness equals a central difference of the force law
    (h = 1e-9 m: truncation ~ (h/δ)² ~ 1e-10, round-off ~1e-7 rel, tolerance 1e-6)."""
    P = np.array([1.0, 1.0e3, 7.1e4, 3.0e5])
    d = hertz_compression(P, G_HERTZ)
    np.testing.assert_allclose(hertz_force(d, G_HERTZ), P, rtol=1e-12)
    np.testing.assert_allclose(d, G_HERTZ * P ** (2 / 3), rtol=1e-14)
    assert np.all(hertz_force(np.array([-1e-4, 0.0]), G_HERTZ) == 0.0)
    h = 1e-9
    fd = (hertz_force(d + h, G_HERTZ) - hertz_force(d - h, G_HERTZ)) / (2 * h)
    np.testing.assert_allclose(hertz_stiffness(P[1:], G_HERTZ), fd[1:], rtol=1e-6)
    with pytest.raises(ValueError):
        hertz_compression(-1.0, G_HERTZ)


# -- rigid-rail dynamics vs closed form -------------------------------------------------------


def _fit_harmonic(t, y, omega):
    """Complex amplitude Z of y ≈ Re(Z e^{iωt}) + c by least squares."""
    A = np.stack([np.cos(omega * t), -np.sin(omega * t), np.ones_like(t)], axis=1)
    c = np.linalg.lstsq(A, y, rcond=None)[0]
    return c[0] + 1j * c[1]


FRF_RTOL = 0.03
"""Brief's bound for time integration vs the closed-form FRF. Expected error sources, all well
below it: the Hertz law's cubic term shifts the fundamental by ~(Δδ/δ0)²/16 < 0.2 % for the
≤ 20 % load swings used; the start-up transient decays as e^{−ζω t} (ζω ≈ 4/s for the sprung
mass), < 0.3 % of its initial size after 1.5 s, i.e. up to ~1 % of the small sprung amplitude at
30 Hz (0.07·a, far above its 6.5 Hz resonance); central-difference phase error (ωΔt)²/24 and the
damping lag ωΔt/2 on the damper force are < 1e-3."""


@pytest.mark.parametrize("wavelength,speed", [(2.0, 20.0), (1.0, 30.0)])
def test_quarter_car_harmonic_vs_frf(wavelength, speed):
    """Quarter car (bogie + car share over a wheelset, primary spring, Hertz contact) at 10 and
    30 Hz on a rigid rail with r = a sin(2πx/λ), a = 0.5 mm: steady sprung, wheel and contact-
    force amplitudes of the nonlinear time integration vs `quarter_car_frf` linearised about
    the static load, complex error within FRF_RTOL of each magnitude."""
    ms, mu, a, dt = MC / 8 + MT / 4, MW / 2, 0.5e-3, 1.0e-4
    qc = quarter_car_system(sprung_mass=ms, unsprung_mass=mu, stiffness=KP, damping=CP,
                            hertz_g=G_HERTZ)
    T = 2.5
    steps = int(round(T / dt))
    omega = 2 * math.pi * speed / wavelength
    # r = a sin(Ωx): the wheel starts at rest-equilibrium on r(0) = 0, moving with the surface
    prof = Profile.harmonic(amplitude=a, wavelength=wavelength, length=speed * T + 10.0,
                            dx=wavelength / 200, x0=-5.0, phase=-math.pi / 2)
    h = integrate_rigid_rail(qc, table=irregularity_table(prof), speed=speed, x_lead=0.0,
                             dt=dt, steps=steps, v0=[a * omega, a * omega])
    P0 = (ms + mu) * G
    k_h = 1.5 * P0 ** (1 / 3) / G_HERTZ  # dq/dδ of q = (δ/G)^1.5 at q = P0
    zs, zu, Q = analytic.quarter_car_frf(sprung_mass=ms, unsprung_mass=mu, stiffness=KP,
                                         damping=CP, contact_stiffness=k_h, omega=omega)
    sel = h["t"] > T - 1.0
    t = h["t"][sel]
    for y, ref in ((h["q"][sel, 0], zs * a), (h["q"][sel, 1], zu * a),
                   (h["wheel_force"][sel, 0], Q * a)):
        z = _fit_harmonic(t, y, omega) * 1j  # sin(ωt) = Re(−i e^{iωt}): undo the −i
        assert abs(z - ref) <= FRF_RTOL * abs(ref), (z, ref)
    assert np.all(h["wheel_force"] > 0.0)  # stays in contact: the linearisation applies


def test_vehicle_10dof_harmonic_vs_frf():
    """Full 10-DOF half vehicle at 20 m/s on r = a cos(2πx/λ), λ = 25 m (0.8 Hz, between car
    bounce and pitch, where the body modes and the wheelset phase delays e^{−iΩ·offset} matter):
    car-body heave and pitch and the leading/trailing contact forces vs `linear_vehicle_frf`.
    FRF_RTOL applies (transient: 4 s at ζω ≥ 2.4/s leaves < 1e-4)."""
    s = vehicle_system(PAPER_VEHICLE)
    a, lam, v, dt, T = 2.0e-3, 25.0, 20.0, 2.0e-4, 5.0
    steps = int(round(T / dt))
    prof = Profile.harmonic(amplitude=a, wavelength=lam, length=v * T + 40.0, dx=0.05, x0=-30.0)
    h = integrate_rigid_rail(s, table=irregularity_table(prof), speed=v, x_lead=0.0, dt=dt,
                             steps=steps)
    P0 = (MC + 2 * MT + 4 * MW) * G / 8
    omega, Z, Q = analytic.linear_vehicle_frf(
        s.mass, s.stiffness, s.damping, s.wheel_dof, s.wheel_offset,
        1.5 * P0 ** (1 / 3) / G_HERTZ, lam, v)
    sel = h["t"] > T - 1.25  # one excitation period is 1.25 s
    t = h["t"][sel]
    for y, ref in ((h["q"][sel, 0], Z[0] * a), (h["q"][sel, 1], Z[1] * a),
                   (h["wheel_force"][sel, 0], Q[0] * a), (h["wheel_force"][sel, 3], Q[3] * a)):
        z = _fit_harmonic(t, y, omega)
        assert abs(z - ref) <= FRF_RTOL * abs(ref), (z, ref)


ENERGY_RTOL = 0.01
"""Energy balance residual / input work. The central difference conserves a modified energy to
O(Δt²); the lagged damper velocity v_{n−1/2} adds an O(ω_max Δt/2) relative error on the
dissipated part, ω_max ≈ 1.2e3 rad/s (wheel on the Hertz spring), Δt = 2e-5 s → ~1 %."""


def _energy_terms(s, h, dt):
    """Mechanical energy E_n, input work W_n = ∫ Σ q_c ṙ_c dt (the moving rail surface pushing
    the wheels) and dissipation D_n = ∫ vᵀCv dt; velocities at t_n as the mean of the half
    steps; Hertz potential (2/5) G^-1.5 δ^2.5."""
    q = h["q"]
    v_half_next = np.vstack([h["v"][1:], h["v_end"]])
    vn = 0.5 * (h["v"] + v_half_next)
    d = np.clip(h["wheel_delta"], 0.0, None)
    E = (0.5 * np.einsum("ni,i,ni->n", vn, s.mass, vn)
         + 0.5 * np.einsum("ni,ij,nj->n", q, s.stiffness, q) - q @ s.gravity_force
         + (0.4 * s.hertz_g**-1.5 * d**2.5).sum(axis=1))
    p_in = (h["wheel_force"] * np.gradient(h["r"], dt, axis=0)).sum(axis=1)
    p_d = np.einsum("ni,ij,nj->n", vn, s.damping, vn)

    def cumtrapz(p):
        return np.concatenate([[0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * dt)])

    return E, cumtrapz(p_in), cumtrapz(p_d)


def test_contact_loss_over_dip_energy_balance():
    """A 2 mm deep, 1 m long cosine dip at 50 m/s asks the wheels for ~99 m/s² downward
    (depth/2·(2πv/L)²), more than the ~65 m/s² the static load can give (P/(Mw/2)): every wheel
    lifts off (q = 0 for a while), lands, and the run stays finite, with the energy balance
    E − E0 = W_in − D closed to ENERGY_RTOL of the input work (no blow-up on landing), and the
    residual shrinking ~linearly with Δt (first-order damping lag: ratio 2 ± 0.5 on halving)."""
    s = vehicle_system(PAPER_VEHICLE)
    prof = Profile.cosine_dip(depth=2.0e-3, dip_length=1.0, centre=3.0, length=60.0, dx=0.005,
                              x0=-25.0)
    assert 0.5 * 2.0e-3 * (2 * math.pi * 50.0) ** 2 > (MC / 8 + MT / 4 + MW / 2) * G / (MW / 2)
    residual = []
    for dt in (4.0e-5, 2.0e-5):
        h = integrate_rigid_rail(s, table=irregularity_table(prof), speed=50.0, x_lead=2.0,
                                 dt=dt, steps=int(round(0.5 / dt)))
        assert np.all(np.isfinite(h["q"])) and np.all(np.isfinite(h["wheel_force"]))
        F = h["wheel_force"]
        assert np.all((F == 0.0).sum(axis=0) > 0), "every wheel should lift off"
        assert np.all(F[-1] > 0.0), "every wheel should be back on the rail"
        E, W, D = _energy_terms(s, h, dt)
        res = np.max(np.abs(E - E[0] - W + D))
        assert res <= ENERGY_RTOL * np.max(np.abs(W))
        residual.append(res)
    assert residual[0] / residual[1] == pytest.approx(2.0, abs=0.5)


# -- device kernels ---------------------------------------------------------------------------


def _rail_arrays(xs_per_rail, device):
    """Rail-top tables for several rails: x [m], node ids (consecutive), CSR starts."""
    x = np.concatenate(xs_per_rail)
    start = np.cumsum([0] + [len(v) for v in xs_per_rail]).astype(np.int32)
    return (wp.array(x, dtype=wp.float64, device=device),
            wp.array(np.arange(x.size, dtype=np.int32), dtype=wp.int32, device=device),
            wp.array(start, dtype=wp.int32, device=device), x)


def _step(va, rail, irr, tab, node_u, node_f, dt, tangent=(1.0, 0.0, 0.0)):
    eval_wheel_rail_forces(
        rail_top_x=rail[0], rail_top_node=rail[1], rail_top_start=rail[2],
        wheel_offset=va.wheel_offset, wheel_dof=va.wheel_dof, wheel_rail=va.wheel_rail,
        hertz_g=va.hertz_g, friction=va.friction, tangent_dir=tangent,
        irregularity_x0=tab[0], irregularity_dx=tab[1], irregularity_values=irr,
        node_u=node_u, vehicle_q=va.q, vehicle_x=va.x,
        wheel_force=va.wheel_force, wheel_delta=va.wheel_delta, node_f=node_f)
    q, v, x = _SPARE.setdefault(id(va), (wp.empty_like(va.q), wp.empty_like(va.v), wp.empty_like(va.x)))
    advance_vehicle(
        vehicle_inv_mass=va.inv_mass, vehicle_stiffness=va.stiffness, vehicle_damping=va.damping,
        vehicle_gravity_force=va.gravity_force, wheel_dof=va.wheel_dof,
        vehicle_q_in=va.q, vehicle_v_in=va.v, vehicle_x_in=va.x, wheel_force=va.wheel_force,
        vehicle_speed=va.speed, dt=dt,
        vehicle_q_out=q, vehicle_v_out=v, vehicle_x_out=x)
    wp.copy(va.q, q)
    wp.copy(va.v, v)
    wp.copy(va.x, x)


_SPARE = {}  # per VehicleArrays: the output arrays of advance_vehicle (it does not work in place)


def test_advance_vehicle_refuses_in_place_update():
    """advance_vehicle runs one thread per DOF, each reading every q and v: writing into its
    inputs would race, so aliased outputs are refused with the field named."""
    s = vehicle_system(PAPER_VEHICLE)
    va = VehicleArrays.create(s, x_lead=0.0, speed=1.0, device="cpu")
    with pytest.raises(ValueError, match="vehicle_q_out is vehicle_q_in"):
        advance_vehicle(
            vehicle_inv_mass=va.inv_mass, vehicle_stiffness=va.stiffness, vehicle_damping=va.damping,
            vehicle_gravity_force=va.gravity_force, wheel_dof=va.wheel_dof,
            vehicle_q_in=va.q, vehicle_v_in=va.v, vehicle_x_in=va.x, wheel_force=va.wheel_force,
            vehicle_speed=va.speed, dt=1e-5, vehicle_q_out=va.q, vehicle_v_out=va.v, vehicle_x_out=va.x)


KERNEL_RTOL = 1e-9
"""Kernels vs the numpy twin: the same float64 arithmetic in another order (the 10×10 products,
pow vs **); round-off 1e-16 per operation, grown by at most the ~1e4 steps of a stable damped
run, and amplified at the lift-off switches; 1e-9 of the peak is far above that and far below
any modelling mistake (a wrong sign or weight changes results at the 1e-2 level)."""


@pytest.mark.parametrize("form", ["half", "full"])
def test_kernels_on_rigid_rail_match_numpy(device, form):
    """`eval_wheel_contact` + `advance_vehicle` on a rigid rail (node_u ≡ 0) with a random
    class-6 profile plus a lift-off dip (different on each rail in the full form) reproduce the
    numpy integrator step by step: wheel forces and the final state within KERNEL_RTOL."""
    s = vehicle_system(PAPER_VEHICLE.replace(form=form))
    dt, v, steps = 2.0e-5, 50.0, 4000
    base = Profile.random(FraPsd(track_class=6), length=64.0, dx=0.01, seed=5, x0=-32.0)
    dip = Profile.cosine_dip(depth=2.0e-3, dip_length=1.0, centre=1.5, length=64.0, dx=0.01,
                             x0=-32.0)
    profiles = [Profile(base.x, base.r + dip.r[: len(base)])]
    if form == "full":
        profiles.append(Profile(base.x, 0.5 * base.r + dip.r[: len(base)]))
    tab = irregularity_table(profiles, rail_count=s.rail_count)
    h = integrate_rigid_rail(s, table=tab, speed=v, x_lead=0.0, dt=dt, steps=steps)
    assert np.any(h["wheel_force"] == 0.0)  # the run includes contact loss

    va = VehicleArrays.create(s, x_lead=0.0, speed=v, device=device)
    rail = _rail_arrays([np.arange(-30.0, 10.0, 0.629)] * s.rail_count, device)
    n_nodes = rail[3].size
    node_u = wp.zeros(n_nodes, dtype=wp.vec3, device=device)
    node_f = wp.zeros(n_nodes, dtype=wp.vec3, device=device)
    irr = wp.array(tab[2], dtype=wp.float64, device=device)
    forces = np.empty((steps, s.contact_count))
    for n in range(steps):
        _step(va, rail, irr, tab, node_u, node_f, dt)
        forces[n] = va.wheel_force.numpy()
    scale = np.max(np.abs(h["wheel_force"]))
    np.testing.assert_allclose(forces, h["wheel_force"], rtol=0, atol=KERNEL_RTOL * scale)
    np.testing.assert_allclose(va.q.numpy(), h["q_end"], rtol=0,
                               atol=KERNEL_RTOL * np.max(np.abs(h["q_end"])))
    np.testing.assert_allclose(va.v.numpy(), h["v_end"], rtol=0,
                               atol=KERNEL_RTOL * np.max(np.abs(h["v"])))
    assert va.x.numpy()[0] == pytest.approx(h["x_end"], rel=1e-12)


def test_contact_load_distribution(device):
    """`eval_wheel_contact` on a deformed rail: with a linear rail-top field u_z = a + b·x the
    interpolated rail height at the wheel is exact, so δ = a + b·x_w + r − z_w; the load on the
    rail nodes sums to (μq, 0, −q) and its moment Σ x_i f_i = −q·x_w (linear weights reproduce a
    point load's resultant and moment, the consistent distribution). Uneven node spacing, two
    rails, and one wheel beyond its rail's nodes (rigid rail there: u_z = 0, no node load).
    Tolerances: float32 node arrays (rel ~1e-7 of the force; 1e-5 allowed)."""
    s = vehicle_system(PAPER_VEHICLE.replace(form="full"))
    rng = np.random.default_rng(3)
    xs = [np.sort(rng.uniform(-10.0, 10.0, 40)), np.sort(rng.uniform(-25.0, 12.0, 60))]
    rail = _rail_arrays(xs, device)
    x_all = rail[3]
    a_u, b_u = -4.0e-4, 1.0e-5
    u = np.zeros((x_all.size, 3), dtype=np.float32)
    u[:, 2] = a_u + b_u * x_all
    node_u = wp.array(u, dtype=wp.vec3, device=device)
    node_f = wp.zeros(x_all.size, dtype=wp.vec3, device=device)
    prof = Profile.harmonic(amplitude=0.3e-3, wavelength=3.0, length=60.0, dx=0.01, x0=-40.0)
    tab = irregularity_table(prof, rail_count=2)
    irr = wp.array(tab[2], dtype=wp.float64, device=device)
    q0 = static_equilibrium(s)[0]
    q0[6:] -= 2.0e-4  # press the wheels in a bit more
    x_lead = 5.0  # rail 0 spans up to ~10 m: all its wheels on nodes; rail 1 too
    va = VehicleArrays.create(s, x_lead=x_lead, speed=0.0, device=device, q0=q0)
    tangent = (0.6, 0.8, 0.0)
    eval_wheel_rail_forces(
        rail_top_x=rail[0], rail_top_node=rail[1], rail_top_start=rail[2],
        wheel_offset=va.wheel_offset, wheel_dof=va.wheel_dof, wheel_rail=va.wheel_rail,
        hertz_g=va.hertz_g, friction=va.friction, tangent_dir=tangent,
        irregularity_x0=tab[0], irregularity_dx=tab[1], irregularity_values=irr,
        node_u=node_u, vehicle_q=va.q, vehicle_x=va.x,
        wheel_force=va.wheel_force, wheel_delta=va.wheel_delta, node_f=node_f)
    xw = x_lead - s.wheel_offset
    on_rail = np.array([(xs[r][0] <= x <= xs[r][-1]) for r, x in zip(s.wheel_rail, xw)])
    assert not on_rail.all() and on_rail.any()  # rail 0 ends at ~-10 m: rear wheels are off it
    z_rail = np.where(on_rail, a_u + b_u * xw, 0.0)
    r = prof.sample(xw)  # the table holds the profile on its own grid: same interpolation
    delta = z_rail + r - q0[s.wheel_dof]
    np.testing.assert_allclose(va.wheel_delta.numpy(), delta, rtol=1e-5, atol=1e-10)
    qk = hertz_force(delta, G_HERTZ)
    np.testing.assert_allclose(va.wheel_force.numpy(), qk, rtol=1e-4)
    f = node_f.numpy().astype(float)
    q_on = qk[on_rail]
    for rr in range(2):
        sl = slice(int(rail[2].numpy()[rr]), int(rail[2].numpy()[rr + 1]))
        mask = on_rail & (s.wheel_rail == rr)
        qr = qk[mask]
        total = f[sl].sum(axis=0)
        expect = np.array([0.3 * 0.6 * qr.sum(), 0.3 * 0.8 * qr.sum(), -qr.sum()])
        np.testing.assert_allclose(total, expect, rtol=1e-5, atol=1e-5 * q_on.sum())
        moment = (x_all[sl] * f[sl, 2]).sum()
        assert moment == pytest.approx(-(qr * xw[mask]).sum(), rel=1e-5)


def test_kernel_step_is_graph_capturable():
    """On CUDA, a captured step (both launches) replays to the same state as direct launches
    (proves the wrappers allocate nothing and never sync). Equal to 1e-12 rel: same kernels."""
    if not wp.is_cuda_available():
        pytest.skip("needs CUDA")
    device = "cuda:0"
    s = vehicle_system(PAPER_VEHICLE)
    prof = Profile.random(FraPsd(track_class=6), length=64.0, dx=0.01, seed=9, x0=-32.0)
    tab = irregularity_table(prof)
    irr = wp.array(tab[2], dtype=wp.float64, device=device)
    rail = _rail_arrays([np.arange(-30.0, 30.0, 0.629)], device)
    node_u = wp.zeros(rail[3].size, dtype=wp.vec3, device=device)
    node_f = wp.zeros(rail[3].size, dtype=wp.vec3, device=device)
    runs = []
    for captured in (False, True):
        va = VehicleArrays.create(s, x_lead=0.0, speed=60.0, device=device)
        if captured:
            with wp.ScopedCapture(device=device) as cap:
                _step(va, rail, irr, tab, node_u, node_f, 2.0e-5)
            for _ in range(500):
                wp.capture_launch(cap.graph)
        else:
            for _ in range(500):
                _step(va, rail, irr, tab, node_u, node_f, 2.0e-5)
        wp.synchronize_device(device)
        runs.append((va.q.numpy(), va.x.numpy()))
    np.testing.assert_allclose(runs[1][0], runs[0][0], rtol=1e-12)
    np.testing.assert_allclose(runs[1][1], runs[0][1], rtol=1e-12)


# -- Winkler beam and the rail section --------------------------------------------------------

E_RAIL, IY_CHN60, M_CHN60, SPACING, P_WHEEL = 2.06e11, 3217e-8, 60.64, 0.629, 70.0e3


@pytest.mark.parametrize("k_pad,w_notes_mm,vcr_notes", [
    (25e6, 0.98, 732.0), (35e6, 0.76, 796.0), (60e6, 0.51, 911.0)])
def test_winkler_worked_numbers(k_pad, w_notes_mm, vcr_notes):
    """NOTES.md: CHN60 (E = 2.06e11 Pa, Iy = 3217 cm⁴, 60.64 kg/m), k = k_pad/0.629 m,
    P = 70 kN. w_max is quoted to 2 digits and NOTES does not say which Iy (real 3217 or box
    3220 cm⁴) or rounding it used, so rel 1 %; v_cr to the metre (abs 0.5 m/s)."""
    k = k_pad / SPACING
    EI = E_RAIL * IY_CHN60
    w = analytic.winkler_static_deflection(P_WHEEL, k, EI)
    assert w * 1e3 == pytest.approx(w_notes_mm, rel=0.01)
    assert analytic.winkler_critical_speed(k, EI, M_CHN60) == pytest.approx(vcr_notes, abs=0.5)
    assert w == pytest.approx(P_WHEEL * analytic.winkler_beta(k, EI) / (2 * k), rel=1e-14)


@pytest.mark.parametrize("alpha", [0.3, 0.7, 0.9])
def test_winkler_moving_load_by_fourier_integral(alpha):
    """Undamped steady state of EI w'''' + m v² w'' + k w = P δ(ξ) (moving frame) under the load,
    w(0) = (P/π) ∫_0^∞ dκ / (EIκ⁴ − m v² κ² + k), by quadrature, equals w_max/sqrt(1 − α²).
    Tolerance rel 1e-6 (quadrature accuracy); also the static shape integrates to the load,
    k ∫ w dx = P (rel 1e-8)."""
    k, EI = 35e6 / SPACING, E_RAIL * IY_CHN60
    v = alpha * analytic.winkler_critical_speed(k, EI, M_CHN60)
    val, _ = integrate.quad(lambda x: 1.0 / (EI * x**4 - M_CHN60 * v * v * x * x + k),
                            0.0, np.inf, limit=500, epsabs=0.0, epsrel=1e-10)
    w0 = P_WHEEL / math.pi * val
    amp = analytic.winkler_moving_load_amplification(v, k, EI, M_CHN60)
    assert w0 == pytest.approx(analytic.winkler_static_deflection(P_WHEEL, k, EI) * amp, rel=1e-6)
    area, _ = integrate.quad(lambda x: analytic.winkler_static_deflection(P_WHEEL, k, EI, x),
                             0.0, np.inf, limit=500, epsabs=0.0, epsrel=1e-12)
    assert 2 * k * area == pytest.approx(P_WHEEL, rel=1e-8)


def test_chn60_three_box_section():
    """Foot 150×17, web 22×126, head 73×33 mm: A = 77.3 cm², Iy = 3220 cm⁴, neutral axis 81 mm
    above the foot (NOTES, to the digits quoted: ±0.05 cm², ±0.5 cm⁴... ±1 cm⁴ allowing for the
    box rounding, ±0.5 mm), and within 0.5 % of the real CHN60's A = 77.45 cm², Iy = 3217 cm⁴."""
    area, y_na, iy = analytic.box_section_properties(analytic.CHN60_BOXES)
    assert area * 1e4 == pytest.approx(77.3, abs=0.05)
    assert iy * 1e8 == pytest.approx(3220.0, abs=1.0)
    assert y_na * 1e3 == pytest.approx(81.0, abs=0.5)
    assert area * 1e4 == pytest.approx(77.45, rel=0.005)
    assert iy * 1e8 == pytest.approx(3217.0, rel=0.005)
    # a hand check of the algebra on a single rectangle: bh³/12 about its centre
    a1, y1, i1 = analytic.box_section_properties([(0.1, 0.2)])
    assert (a1, y1) == pytest.approx((0.02, 0.1)) and i1 == pytest.approx(0.1 * 0.2**3 / 12)
