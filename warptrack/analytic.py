"""Closed-form references for the verification tests (SI units throughout).

- Beam on a Winkler foundation (Hetényi, *Beams on Elastic Foundation*, 1946; Frýba, *Vibration
  of Solids and Structures under Moving Loads*, 1972): static point load and the moving constant
  load's critical speed and undamped steady-state amplification.
- Steady-state response of a linear vehicle (quarter car, or any diagonal-mass multibody model) on
  a rigid rail with a harmonic irregularity, Hertz contact linearised about the static load.
- Section properties of a rail built from rectangles (the CHN60 three-box section).
"""

from __future__ import annotations

import math

import numpy as np

# -- beam on a Winkler foundation --------------------------------------------------------------


def winkler_beta(k, EI):
    """Characteristic wavenumber β = (k / 4EI)^(1/4) [1/m]; k foundation modulus [N/m²]
    (stiffness per unit length), EI bending stiffness [N·m²]."""
    return (k / (4.0 * EI)) ** 0.25


def winkler_static_deflection(P, k, EI, x=0.0):
    """Deflection [m] (positive in the load's direction) at distance ``x`` [m] from a point load P
    [N] on an infinite beam: w = Pβ/(2k)·e^(−β|x|)(cos β|x| + sin β|x|); w_max = Pβ/(2k)."""
    b = winkler_beta(k, EI)
    s = b * np.abs(np.asarray(x, dtype=float))
    return P * b / (2.0 * k) * np.exp(-s) * (np.cos(s) + np.sin(s))


def winkler_critical_speed(k, EI, m):
    """Critical speed v_cr = (4kEI/m²)^(1/4) [m/s] of a constant load moving on the beam; m mass
    per unit length [kg/m]."""
    return (4.0 * k * EI / m**2) ** 0.25


def winkler_moving_load_amplification(v, k, EI, m):
    """Undamped steady-state amplification of the peak deflection, 1/sqrt(1 − α²), α = v/v_cr
    (the displacement under the load relative to the static w_max, Frýba); valid for α < 1."""
    a = np.asarray(v, dtype=float) / winkler_critical_speed(k, EI, m)
    if np.any(a >= 1.0):
        raise ValueError("winkler_moving_load_amplification: v must be below v_cr")
    return 1.0 / np.sqrt(1.0 - a**2)


# -- rail sections ------------------------------------------------------------------------------

CHN60_BOXES = ((150.0e-3, 17.0e-3), (22.0e-3, 126.0e-3), (73.0e-3, 33.0e-3))
"""CHN60 three-box section, bottom to top: foot 150×17, web 22×126, head 73×33 mm as (width,
height) [m] (NOTES.md; chosen to match the real rail's A, Iy and neutral axis)."""


def box_section_properties(boxes=CHN60_BOXES):
    """Area A [m²], neutral-axis height above the bottom [m] and second moment about the
    horizontal centroidal axis Iy [m⁴] of rectangles ``(width, height)`` stacked bottom to top,
    centred on a common vertical axis."""
    widths = np.array([b[0] for b in boxes], dtype=float)
    heights = np.array([b[1] for b in boxes], dtype=float)
    tops = np.cumsum(heights)
    centres = tops - 0.5 * heights
    areas = widths * heights
    area = areas.sum()
    y_na = (areas * centres).sum() / area
    iy = (widths * heights**3 / 12.0 + areas * (centres - y_na) ** 2).sum()
    return float(area), float(y_na), float(iy)


# -- linear vehicle on a rigid rail ------------------------------------------------------------


def linear_vehicle_frf(mass, stiffness, damping, wheel_dof, wheel_offset, contact_stiffness,
                       wavelength, speed):
    """Steady state of a linear vehicle on a rigid rail, r(x) = Re(e^{iΩx}), Ω = 2π/λ.

    z up; each contact c at x_lead − offset_c pushes its wheel DOF with
    q_c = P_c + k_c (r(x_c) − z_dof(c)) (Hertz linearised about the static load, k_c =
    1.5 P_c^(1/3)/G). With x_lead = v t the excitation is e^{iωt}, ω = Ωv, delayed by
    e^{−iΩ·offset_c} at contact c. Solves
    (K + K_H + iωC − ω²M) Z = Σ_c k_c e^{−iΩ·offset_c} e_dof(c).

    Returns ``(omega [rad/s], Z [dof] complex DOF amplitude per unit irregularity amplitude,
    Q [c] complex contact-force amplitude [N per m of irregularity])``; time signals are
    Re(Z e^{iωt}) for r = a cos(Ωx) scaled by a."""
    mass = np.asarray(mass, dtype=float)
    wheel_dof = np.asarray(wheel_dof)
    k_c = np.broadcast_to(np.asarray(contact_stiffness, dtype=float), wheel_dof.shape)
    big_omega = 2.0 * math.pi / wavelength
    omega = big_omega * speed
    phase = np.exp(-1j * big_omega * np.asarray(wheel_offset, dtype=float))
    A = (np.asarray(stiffness, dtype=complex) + 1j * omega * np.asarray(damping)
         - omega**2 * np.diag(mass))
    rhs = np.zeros(mass.size, dtype=complex)
    for c, d in enumerate(wheel_dof):
        A[d, d] += k_c[c]
        rhs[d] += k_c[c] * phase[c]
    Z = np.linalg.solve(A, rhs)
    Q = k_c * (phase - Z[wheel_dof])
    return omega, Z, Q


def quarter_car_frf(*, sprung_mass, unsprung_mass, stiffness, damping, contact_stiffness,
                    omega):
    """Complex amplitudes per unit irregularity amplitude of a quarter car on a rigid rail at
    excitation frequency ``omega`` [rad/s]: ``(Z_sprung, Z_wheel, Q)`` [-, -, N/m].

    Sprung mass m_s on a spring k and dashpot c over a wheel m_u; linear contact stiffness k_H;
    z up, r = Re(a e^{iωt}), contact force perturbation q = k_H (r − z_u):

        (k + iωc − ω²m_s) Z_s − (k + iωc) Z_u = 0
        −(k + iωc) Z_s + (k + iωc + k_H − ω²m_u) Z_u = k_H

    solved in closed form by Cramer's rule."""
    w = np.asarray(omega, dtype=float)
    kc = stiffness + 1j * w * damping
    a11 = kc - w**2 * sprung_mass
    a22 = kc + contact_stiffness - w**2 * unsprung_mass
    det = a11 * a22 - kc**2
    z_u = contact_stiffness * a11 / det
    z_s = contact_stiffness * kc / det
    return z_s, z_u, contact_stiffness * (1.0 - z_u)
