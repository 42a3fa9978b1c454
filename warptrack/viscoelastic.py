"""CA-mortar viscoelasticity on the host: creep and relaxation models, fits and conversions.

Three uniaxial linear-viscoelastic models, as in Chen et al., Lubricants 2025, 13(2), 58:

* :class:`FractionalMaxwell` (spring ``E`` in series with a springpot ``eta, alpha``):
  creep ``J(t) = 1/E + t**alpha / (eta Gamma(1 + alpha))``, relaxation
  ``G(t) = E E_alpha(-(t/tau)**alpha)`` with ``tau = (eta/E)**(1/alpha)`` and ``E_alpha`` the
  Mittag-Leffler function (:func:`mittag_leffler`).
* :class:`Zener` (spring ``E1`` in series with a Kelvin-Voigt unit ``E2, lambda``):
  ``J(t) = 1/E1 + (1/E2)(1 - exp(-E2 t / lambda))``.
* :class:`PronySeries` (generalized Maxwell): ``G(t) = E0 (1 - sum g_i (1 - exp(-t/tau_i)))``; its
  creep compliance is computed exactly by partial fractions (:meth:`PronySeries.retardation`).

The FE solver consumes :func:`ca_mortar_prony`. Everything here is SI ([Pa], [s], [1/Pa]); the
paper's MPa appear only in ``data/ca_mortar.toml`` and are converted once when it is read.
"""

from __future__ import annotations

import csv
import functools
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from scipy import integrate, optimize, special

try:
    import tomllib
except ModuleNotFoundError:  # pragma: no cover - Python 3.10
    import tomli as tomllib

MPA = 1.0e6
"""[Pa] per MPa: the only place table units meet SI."""

DEFAULT_PRONY_TAU = tuple(10.0**k for k in range(-2, 5))
"""[s] Relaxation times of the converted series: one per decade 1e-2..1e4 s, as Table 3."""

PRONY_FIT_SAMPLES_PER_DECADE = 20
"""Samples of the FM relaxation modulus per decade in :func:`fm_to_prony`; the fit changes by
< 0.01 % of J between 10 and 40 per decade, so 20 leaves the NNLS solution converged."""

MIN_EQUILIBRIUM_FRACTION = 1.0e-3
"""Lower bound on ``1 - sum g`` in :func:`fm_to_prony`. The FM model has no long-term stiffness;
a Prony series with ``sum g = 1`` would creep without bound (no static solution in the FE model).
The bound is not active for the paper's four tables (their fits keep ``1 - sum g`` >= 0.27)."""

_ML_SERIES_MAX_ARG = 1.0
_ML_QUAD_RTOL = 1.0e-13


# --- Mittag-Leffler function ----------------------------------------------------------------------


def _ml_series(alpha: float, x: float) -> float:
    """E_alpha(-x) by its Taylor series; all terms have magnitude <= 1 for 0 <= x <= 1."""
    total, k = 0.0, 0
    while alpha * k + 1.0 < 171.0:  # Gamma overflows beyond 171
        term = (-x) ** k / math.gamma(alpha * k + 1.0)
        total += term
        if k > 2 and abs(term) < 1.0e-17:
            break
        k += 1
    return total


def _ml_integral(alpha: float, x: float) -> float:
    """E_alpha(-x) for 0 < alpha < 1 from the integral representation

    E_alpha(-x) = 1/(alpha pi) int_0^phi exp(-(x sin v / sin(phi - v))**(1/alpha)) dv,  phi = alpha pi,

    which follows from E_alpha(-t**alpha) = int_0^inf exp(-r t) K_alpha(r) dr (the spectral form of
    a completely monotone function) by the substitutions r = s**(1/alpha), s = x(sin v/sin(phi - v)).
    The integrand is smooth, bounded by 1 and falls from 1 to 0; it drops near v* = atan2(sin phi,
    x + cos phi), where the argument of exp is 1, so the interval is split around v*.
    """
    phi = alpha * math.pi
    cos_phi, sin_phi = math.cos(phi), math.sin(phi)
    inv_alpha = 1.0 / alpha

    def integrand(v: float) -> float:
        den = sin_phi * math.cos(v) - cos_phi * math.sin(v)  # sin(phi - v) without cancellation
        r = x * math.sin(v) / den if den > 0.0 else math.inf
        if r <= 0.0:
            return 1.0
        log_arg = inv_alpha * math.log(r)
        return math.exp(-math.exp(log_arg)) if log_arg < 7.0 else 0.0  # exp(-e^7) underflows to 0

    v_star = math.atan2(sin_phi, x + cos_phi)
    edges = [0.0] + [f * v_star for f in (0.125, 0.5, 1.0, 2.0, 8.0, 32.0) if f * v_star < phi]
    edges.append(phi)
    total = 0.0
    for a, b in zip(edges[:-1], edges[1:]):  # from v = 0, where the integrand is ~1: total > 0 after
        # the first piece, so later (tiny) pieces need only an absolute accuracy relative to it
        eps_abs = 1.0e-2 * _ML_QUAD_RTOL * total
        total += integrate.quad(integrand, a, b, epsabs=eps_abs, epsrel=_ML_QUAD_RTOL, limit=200)[0]
    return total / phi


def mittag_leffler(alpha: float, z) -> np.ndarray:
    """One-parameter Mittag-Leffler function E_alpha(z) = sum_k z**k / Gamma(alpha k + 1) for real
    z <= 0 and 0 < alpha <= 1 (the range relaxation moduli need).

    Series for |z| <= 1, the integral representation of :func:`_ml_integral` beyond, exp(z) at
    alpha = 1. Relative accuracy ~1e-12. Returns an array of the shape of ``z``.
    """
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"mittag_leffler: alpha must be in (0, 1], got {alpha}")
    z = np.asarray(z, dtype=float)
    if np.any(z > 0.0) or not np.all(np.isfinite(z)):
        raise ValueError("mittag_leffler: z must be finite and <= 0")
    out = np.empty(z.shape)
    for idx, zi in np.ndenumerate(z):
        x = -float(zi)
        if alpha == 1.0:
            out[idx] = math.exp(-x)
        elif x <= _ML_SERIES_MAX_ARG:
            out[idx] = _ml_series(alpha, x)
        else:
            out[idx] = _ml_integral(alpha, x)
    return out


# --- models -------------------------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class FractionalMaxwell:
    """Fractional Maxwell model: spring in series with a springpot."""

    youngs_modulus: float
    """E, instantaneous modulus [Pa]."""
    viscosity: float
    """eta, springpot coefficient [Pa s^alpha]."""
    alpha: float
    """Fractional order [-], 0 < alpha <= 1 (1: classical Maxwell)."""

    def __post_init__(self):
        if not (self.youngs_modulus > 0 and self.viscosity > 0 and 0 < self.alpha <= 1):
            raise ValueError(f"FractionalMaxwell: need E > 0, eta > 0, 0 < alpha <= 1, got {self}")

    @property
    def relaxation_time(self) -> float:
        """tau = (eta/E)**(1/alpha) [s]."""
        return (self.viscosity / self.youngs_modulus) ** (1.0 / self.alpha)

    def creep_compliance(self, t):
        """J(t) [1/Pa] at times t [s] >= 0."""
        t = np.asarray(t, dtype=float)
        return 1.0 / self.youngs_modulus + t**self.alpha / (
            self.viscosity * special.gamma(1.0 + self.alpha)
        )

    def relaxation_modulus(self, t):
        """G(t) = E E_alpha(-(t/tau)**alpha) [Pa] at times t [s] >= 0."""
        t = np.asarray(t, dtype=float)
        return self.youngs_modulus * mittag_leffler(self.alpha, -((t / self.relaxation_time) ** self.alpha))

    def laplace_modulus(self, s):
        """Operational modulus E*(s) = s G_hat(s) = E (s tau)**a / (1 + (s tau)**a) [Pa], s [1/s]
        real or complex (principal branch); E*(i omega) is the complex (dynamic) modulus."""
        st = (np.asarray(s) * self.relaxation_time) ** self.alpha
        return self.youngs_modulus * st / (1.0 + st)

    def complex_modulus(self, omega):
        """Dynamic modulus E'(omega) + i E''(omega) = E*(i omega) [Pa], omega [rad/s]."""
        return self.laplace_modulus(1j * np.asarray(omega, dtype=float))


@dataclass(frozen=True, kw_only=True)
class Zener:
    """Zener (standard linear solid, Kelvin form): spring E1 in series with Kelvin-Voigt (E2, lambda)."""

    youngs_modulus: float
    """E1, instantaneous modulus [Pa]."""
    delayed_modulus: float
    """E2, Kelvin-Voigt spring [Pa]."""
    viscosity: float
    """lambda, Kelvin-Voigt dashpot [Pa s]."""

    def __post_init__(self):
        if not (self.youngs_modulus > 0 and self.delayed_modulus > 0 and self.viscosity > 0):
            raise ValueError(f"Zener: need E1, E2, lambda > 0, got {self}")

    @property
    def retardation_time(self) -> float:
        """lambda / E2 [s]."""
        return self.viscosity / self.delayed_modulus

    def creep_compliance(self, t):
        """J(t) [1/Pa] at times t [s]."""
        t = np.asarray(t, dtype=float)
        return 1.0 / self.youngs_modulus + (1.0 - np.exp(-t / self.retardation_time)) / self.delayed_modulus

    def as_prony(self) -> PronySeries:
        """The same solid as a one-term Prony series: E0 = E1, g = E1/(E1 + E2),
        tau = lambda/(E1 + E2) (relaxation of the series spring against the Kelvin unit)."""
        e1, e2 = self.youngs_modulus, self.delayed_modulus
        return PronySeries(youngs_modulus=e1, g=(e1 / (e1 + e2),), tau=(self.viscosity / (e1 + e2),))


@dataclass(frozen=True)
class RetardationSpectrum:
    """Creep compliance of a Prony solid: J(t) = J0 + sum c_k (1 - exp(-t/theta_k))."""

    instantaneous_compliance: float
    """J0 = 1/E0 [1/Pa]."""
    c: tuple
    """Retarded compliances c_k > 0 [1/Pa]."""
    theta: tuple
    """Retardation times theta_k [s], each above the matching relaxation time."""

    @property
    def long_term_compliance(self) -> float:
        """J_inf = J0 + sum c_k = 1/E_inf [1/Pa]."""
        return self.instantaneous_compliance + math.fsum(self.c)

    def creep_compliance(self, t):
        """J(t) [1/Pa] at times t [s]."""
        t = np.asarray(t, dtype=float)[..., None]
        c, theta = np.asarray(self.c), np.asarray(self.theta)
        return self.instantaneous_compliance + np.sum(c * -np.expm1(-t / theta), axis=-1)


@dataclass(frozen=True)
class PronySeries:
    """Generalized Maxwell relaxation G(t) = E0 (1 - sum g_i (1 - exp(-t/tau_i))), the form the FE
    solver integrates (Poisson ratio and density are set with the part, not here)."""

    youngs_modulus: float
    """E0, instantaneous modulus [Pa]."""
    g: tuple
    """Relative moduli g_i >= 0 [-], sum g < 1."""
    tau: tuple
    """Relaxation times tau_i > 0 [s], one per g_i."""

    def __post_init__(self):
        object.__setattr__(self, "g", tuple(float(v) for v in self.g))
        object.__setattr__(self, "tau", tuple(float(v) for v in self.tau))
        if len(self.g) != len(self.tau):
            raise ValueError(f"PronySeries: {len(self.g)} g values but {len(self.tau)} tau values")
        if not self.youngs_modulus > 0:
            raise ValueError(f"PronySeries: youngs_modulus must be > 0 [Pa], got {self.youngs_modulus}")
        if any(not v >= 0 for v in self.g) or not math.fsum(self.g) < 1.0:
            raise ValueError(f"PronySeries: need g_i >= 0 and sum g < 1, got g={self.g}")
        if any(not v > 0 for v in self.tau):
            raise ValueError(f"PronySeries: tau_i must be > 0 [s], got {self.tau}")

    @property
    def equilibrium_modulus(self) -> float:
        """E_inf = E0 (1 - sum g) [Pa]."""
        return self.youngs_modulus * (1.0 - math.fsum(self.g))

    def relaxation_modulus(self, t):
        """G(t) [Pa] at times t [s]."""
        t = np.asarray(t, dtype=float)[..., None]
        g, tau = np.asarray(self.g), np.asarray(self.tau)
        return self.youngs_modulus * (1.0 - np.sum(g * -np.expm1(-t / tau), axis=-1))

    def laplace_modulus(self, s):
        """E*(s) = E_inf + sum E0 g_i s tau_i / (1 + s tau_i) [Pa], s [1/s] real or complex."""
        s = np.asarray(s)[..., None]
        g, tau = np.asarray(self.g), np.asarray(self.tau)
        return self.equilibrium_modulus + self.youngs_modulus * np.sum(g * s * tau / (1.0 + s * tau), axis=-1)

    def retardation(self) -> RetardationSpectrum:
        """Exact creep compliance by partial fractions.

        With a_i = E0 g_i, p_i = 1/tau_i, the creep transform is J_hat(s) = 1/(s E*(s)) and
        E*(s) = E_inf + sum a_i s/(s + p_i). E* increases strictly between consecutive poles -p_i
        (dE*/ds = sum a_i p_i/(s + p_i)**2 > 0) and runs from -inf to +inf there, so it has exactly
        one root z_k in each gap, plus one in (-p_min, 0) because E*(0) = E_inf > 0: all roots real,
        negative and interlacing the poles. Each is found by ``brentq``. The residues give
        theta_k = -1/z_k and c_k = -1/(z_k E*'(z_k)) = theta_k / E*'(z_k) > 0.
        """
        keep = [i for i, g in enumerate(self.g) if g > 0.0]
        order = sorted(keep, key=lambda i: -self.tau[i])  # poles -p ascending in p
        p = np.array([1.0 / self.tau[i] for i in order])
        a = np.array([self.youngs_modulus * self.g[i] for i in order])
        e_inf = self.equilibrium_modulus

        def e_star(s: float) -> float:
            return e_inf + float(np.sum(a * s / (s + p)))

        def e_star_slope(s: float) -> float:
            return float(np.sum(a * p / (s + p) ** 2))

        gap = 1.0e-12  # relative offset from a pole: E* is huge there with the sign of the pole side
        brackets = [(-p[0] * (1.0 - gap), 0.0)] if len(p) else []
        brackets += [(-p[k + 1] * (1.0 - gap), -p[k] * (1.0 + gap)) for k in range(len(p) - 1)]
        c, theta = [], []
        for lo, hi in brackets:
            if e_star(lo) * e_star(hi) > 0.0:  # g_i so small the root sits within `gap` of a pole
                continue  # pole-zero cancellation: that term contributes nothing to J
            z = optimize.brentq(e_star, lo, hi, xtol=1.0e-300, rtol=4.0 * np.finfo(float).eps, maxiter=500)
            theta.append(-1.0 / z)
            c.append(theta[-1] / e_star_slope(z))
        return RetardationSpectrum(1.0 / self.youngs_modulus, tuple(c), tuple(theta))

    def creep_compliance(self, t):
        """J(t) [1/Pa] at times t [s], exact (see :meth:`retardation`)."""
        return self.retardation().creep_compliance(t)


# --- FM -> Prony -------------------------------------------------------------------------------


@functools.lru_cache(maxsize=64)
def fm_to_prony(model: FractionalMaxwell, tau: tuple = DEFAULT_PRONY_TAU) -> PronySeries:
    """Prony series at fixed relaxation times ``tau`` [s] fitted to the FM relaxation modulus.

    Method (Park & Schapery 1999): G_FM(t) is sampled log-uniformly over [min tau, max tau]
    (:data:`PRONY_FIT_SAMPLES_PER_DECADE`), and the coefficients E_inf, a_i = E0 g_i of
    G(t) = E_inf + sum a_i exp(-t/tau_i) are fitted by bounded linear least squares on the
    *relative* residual (G - G_FM)/G_FM, with a_i >= 0 and E_inf >= MIN_EQUILIBRIUM_FRACTION * E
    (so sum g < 1 strictly); then E0 = E_inf + sum a_i and g_i = a_i/E0.

    Why this and not a fit to the creep compliance: the problem is linear and convex, so the answer
    is unique and needs no starting guess, and g_i >= 0, sum g < 1 hold by construction. A relative
    error in G is, in the Laplace domain exactly (J_hat = 1/(s^2 G_hat)) and in time roughly, a
    relative error of the same size in J, so the creep curve follows: for the four Table 2 sets the series reproduces J_FM within 0.5 % over 1-3000 s
    (tests/test_viscoelastic.py) and G_FM within 0.7 % over 1e-2..1e4 s, which is the range the
    vehicle passage (~1e-2 s) and the static preload see. The window is the tau range because a
    term cannot represent relaxation outside its time constants; sampling wider (1e-4..1e6 s)
    pushes that misfit into the window (up to 6 % creep error measured).

    E0 is fitted, so it equals G_FM at about 1 ms (0.96-0.99 E for the four tables), not the FM's
    t -> 0 limit E: relaxation faster than min tau cannot be carried by the series anyway. (Table 3
    keeps G0 ~ E instead and puts that fast relaxation into g at 1e-2 s.)
    """
    tau = tuple(float(v) for v in tau)
    lo, hi = math.log10(min(tau)), math.log10(max(tau))
    t = np.logspace(lo, hi, max(int(round(PRONY_FIT_SAMPLES_PER_DECADE * (hi - lo))) + 1, 2 * len(tau) + 2))
    g_fm = model.relaxation_modulus(t)
    basis = np.column_stack([np.ones_like(t)] + [np.exp(-t / ti) for ti in tau]) / g_fm[:, None]
    lower = np.r_[MIN_EQUILIBRIUM_FRACTION * model.youngs_modulus, np.zeros(len(tau))]
    sol = optimize.lsq_linear(basis, np.ones_like(t), bounds=(lower, np.inf), method="bvls", tol=1e-14)
    e0 = float(np.sum(sol.x))
    return PronySeries(youngs_modulus=e0, g=tuple(sol.x[1:] / e0), tau=tau)


# --- fitting creep data ------------------------------------------------------------------------


@dataclass(frozen=True)
class CreepFit:
    """Result of a least-squares creep fit."""

    model: object
    """The fitted :class:`FractionalMaxwell` or :class:`Zener` (SI)."""
    r_squared: float
    """Coefficient of determination 1 - SS_res/SS_tot of J [-]."""
    stderr: dict
    """One-sigma standard errors of the fitted fields (same units as the fields), from the
    Jacobian at the optimum and the residual variance SS_res/(n - 3)."""


def _r_squared(j_data: np.ndarray, j_model: np.ndarray) -> float:
    return 1.0 - float(np.sum((j_data - j_model) ** 2) / np.sum((j_data - np.mean(j_data)) ** 2))


def _check_creep_data(t, j):
    t, j = np.asarray(t, dtype=float), np.asarray(j, dtype=float)
    if t.shape != j.shape or t.ndim != 1 or t.size < 4:
        raise ValueError(f"creep fit: need 1-D t and J of equal length >= 4, got {t.shape}, {j.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(j)) and np.all(t >= 0) and np.all(j > 0)):
        raise ValueError("creep fit: t must be finite and >= 0 [s], J finite and > 0 [1/Pa]")
    return t, j


def _least_squares_fit(t, j, names, log_fields, start, bounds, build):
    """Fit fields ``names`` (positive ones in log) to J by least squares on J/J_scale."""
    scale = float(np.mean(j))
    bounds = bounds or {}
    x0, lo, hi = [], [], []
    for name, v in zip(names, start):
        b_lo, b_hi = bounds.get(name, (0.0, math.inf) if name in log_fields else (1.0e-3, 1.0))
        if name in log_fields:
            b_lo = math.log(b_lo) if b_lo > 0 else -math.inf
            b_hi = math.log(b_hi) if b_hi < math.inf else math.inf
            v = math.log(v)
        lo.append(b_lo)
        hi.append(b_hi)
        x0.append(v)
    x0 = np.clip(x0, np.nextafter(lo, np.inf), np.nextafter(hi, -np.inf))  # strictly feasible

    def fields(x):
        return {n: (math.exp(v) if n in log_fields else float(v)) for n, v in zip(names, x)}

    def residual(x):
        return (build(**fields(x)).creep_compliance(t) - j) / scale

    sol = optimize.least_squares(residual, x0, bounds=(lo, hi), x_scale="jac", xtol=1e-14, ftol=1e-14, gtol=1e-14)
    model = build(**fields(sol.x))
    dof = max(t.size - len(names), 1)
    variance = 2.0 * sol.cost / dof
    try:
        cov = np.linalg.inv(sol.jac.T @ sol.jac) * variance
        sig = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    except np.linalg.LinAlgError:
        sig = np.full(len(names), math.inf)
    value = fields(sol.x)
    stderr = {n: (value[n] * s if n in log_fields else float(s)) for n, s in zip(names, sig)}
    return CreepFit(model, _r_squared(j, model.creep_compliance(t)), stderr)


def _linear_start(t, j, shapes):
    """Best non-negative (x1, x2) of J ~ x1 + x2 shape(t) over candidate shapes; returns its index."""
    best = (math.inf, None, None)
    for k, f in enumerate(shapes):
        x, res = optimize.nnls(np.column_stack([np.ones_like(t), f]), j)
        if res < best[0] and x[0] > 0 and x[1] > 0:
            best = (res, k, x)
    if best[1] is None:
        raise ValueError("creep fit: the data do not increase with time; no creep model fits")
    return best[1], best[2]


def fit_fractional_maxwell(t, j, *, bounds: dict | None = None) -> CreepFit:
    """Fit a :class:`FractionalMaxwell` to creep compliance data.

    t: times [s], shape [n]; j: compliance [1/Pa], shape [n]. ``bounds`` maps field names to
    (low, high) in the fields' units (default: E, eta > 0, 1e-3 <= alpha <= 1). The start is the
    best of a scan over alpha, where J is linear in 1/E and 1/eta.
    """
    t, j = _check_creep_data(t, j)
    alphas = np.linspace(0.02, 0.98, 49)
    k, (x1, x2) = _linear_start(t, j, [t**a / special.gamma(1 + a) for a in alphas])
    start = (1.0 / x1, 1.0 / x2, float(alphas[k]))
    return _least_squares_fit(
        t, j, ("youngs_modulus", "viscosity", "alpha"), {"youngs_modulus", "viscosity"}, start, bounds,
        FractionalMaxwell,
    )


def fit_zener(t, j, *, bounds: dict | None = None) -> CreepFit:
    """Fit a :class:`Zener` to creep compliance data t [s], j [1/Pa] (shape [n] each).

    ``bounds`` maps field names to (low, high) (default: all > 0). The start is the best of a scan
    over the retardation time, where J is linear in 1/E1 and 1/E2.
    """
    t, j = _check_creep_data(t, j)
    span = max(float(np.max(t)), 1e-12)
    thetas = np.logspace(math.log10(span) - 4, math.log10(span) + 1, 51)
    k, (x1, x2) = _linear_start(t, j, [-np.expm1(-t / th) for th in thetas])
    start = (1.0 / x1, 1.0 / x2, float(thetas[k]) / x2)
    return _least_squares_fit(
        t, j, ("youngs_modulus", "delayed_modulus", "viscosity"),
        {"youngs_modulus", "delayed_modulus", "viscosity"}, start, bounds, Zener,
    )


_TIME_COLUMNS = ("t", "time")
_COMPLIANCE_COLUMNS = ("j", "compliance")
_STRAIN_COLUMNS = ("strain", "eps")
_COMPLIANCE_UNITS = {"": 1.0 / MPA, "1/mpa": 1.0 / MPA, "1/pa": 1.0}


def _split_header(name: str) -> tuple[str, str]:
    """'J [1/MPa]' -> ('j', '1/mpa'); 't_s' -> ('t', 's'); 'J_per_MPa' -> ('j', '1/mpa')."""
    name = name.strip().lower()
    if "[" in name and name.endswith("]"):
        base, unit = name[:-1].split("[", 1)
        return base.strip(), unit.strip().replace(" ", "")
    for suffix, unit in (("_per_mpa", "1/mpa"), ("_per_pa", "1/pa"), ("_s", "s")):
        if name.endswith(suffix):
            return name[: -len(suffix)], unit
    return name, ""


def read_creep_csv(path, *, stress: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Read creep data from a CSV file with a header row.

    Columns: time ``t`` [s] (``t``, ``t [s]``, ``t_s`` or ``time``) and either compliance ``J``
    (``J [1/MPa]`` by default, ``J [1/Pa]`` accepted) or ``strain`` [-], which needs ``stress``
    [Pa] (the constant creep stress). Returns (t [s], J [1/Pa]), sorted by time.
    """
    path = Path(path)
    with path.open(newline="") as fh:  # (line number, cells); blank and '#' comment lines skipped
        numbered = [(n, r) for n, r in enumerate(csv.reader(fh), start=1)
                    if r and any(c.strip() for c in r) and not r[0].lstrip().startswith("#")]
    rows = [r for _, r in numbered]
    if len(rows) < 2:
        raise ValueError(f"creep CSV {path}: needs a header row and data rows")
    header = [_split_header(h) for h in rows[0]]
    found = ", ".join(repr(h.strip()) for h in rows[0])

    def column(names):
        hits = [i for i, (base, _) in enumerate(header) if base in names]
        return hits[0] if hits else None

    it, ij, ie = column(_TIME_COLUMNS), column(_COMPLIANCE_COLUMNS), column(_STRAIN_COLUMNS)
    if it is None:
        raise ValueError(f"creep CSV {path}: no time column (expected 't [s]'); found {found}")
    if header[it][1] not in ("", "s"):
        raise ValueError(f"creep CSV {path}: column {rows[0][it]!r}: time must be in [s]")
    if ij is not None:
        unit = header[ij][1]
        if unit not in _COMPLIANCE_UNITS:
            raise ValueError(f"creep CSV {path}: column {rows[0][ij]!r}: unit must be 1/MPa or 1/Pa")
        factor, iy = _COMPLIANCE_UNITS[unit], ij
    elif ie is not None:
        if stress is None or not stress > 0:
            raise ValueError(f"creep CSV {path}: column {rows[0][ie]!r} is strain; give the creep stress > 0 [Pa]")
        factor, iy = 1.0 / stress, ie
    else:
        raise ValueError(f"creep CSV {path}: no compliance column ('J [1/MPa]') or 'strain'; found {found}")

    def number(row_no, row, i, what):
        try:
            v = float(row[i])
        except (IndexError, ValueError):
            cell = row[i] if i < len(row) else ""
            where = f"creep CSV {path}: row {row_no}, column {rows[0][i]!r}"
            raise ValueError(f"{where}: {cell!r} is not a number") from None
        if not math.isfinite(v) or (what == "t" and v < 0) or (what == "y" and v <= 0):
            need = ">= 0" if what == "t" else "> 0"
            raise ValueError(f"creep CSV {path}: row {row_no}, column {rows[0][i]!r}: {v} must be finite and {need}")
        return v

    data = [(number(n, r, it, "t"), number(n, r, iy, "y")) for n, r in numbered[1:]]
    t, y = np.array(data).T
    order = np.argsort(t, kind="stable")
    return t[order], y[order] * factor


# --- CA mortar tables and temperature ------------------------------------------------------------


@dataclass(frozen=True)
class CAMortarTable:
    """Material sets of the CA mortar at tabulated temperatures (SI)."""

    temperatures_C: tuple
    """Node temperatures [degC], strictly increasing."""
    fm: tuple
    """:class:`FractionalMaxwell` per temperature."""
    zener: tuple = ()
    """:class:`Zener` per temperature (may be empty)."""
    prony: tuple = ()
    """Published :class:`PronySeries` per temperature (Table 3; may be empty)."""
    fm_r2: tuple = ()
    zener_r2: tuple = ()

    def __post_init__(self):
        temps = tuple(float(v) for v in self.temperatures_C)
        object.__setattr__(self, "temperatures_C", temps)
        if not temps or any(b <= a for a, b in zip(temps[:-1], temps[1:])):
            raise ValueError(f"CA mortar table: temperatures_C must be strictly increasing, got {temps}")
        for name in ("fm", "zener", "prony", "fm_r2", "zener_r2"):
            n = len(getattr(self, name))
            if n not in (0, len(temps)) or (name == "fm" and n == 0):
                raise ValueError(f"CA mortar table: {name} has {n} entries for {len(temps)} temperatures")

    def check_temperature(self, temperature_C: float) -> float:
        lo, hi = self.temperatures_C[0], self.temperatures_C[-1]
        if not lo <= temperature_C <= hi:
            raise ValueError(
                f"temperature_C = {temperature_C} is outside the tabulated range [{lo:g}, {hi:g}] degC; "
                "supply your own parameter table to go beyond it"
            )
        return float(temperature_C)

    def node_index(self, temperature_C: float) -> int | None:
        return self.temperatures_C.index(temperature_C) if temperature_C in self.temperatures_C else None


def _interpolate(temps, values, temperature_C, log):
    v = np.log(values) if log else np.asarray(values, dtype=float)
    out = float(np.interp(temperature_C, temps, v))
    return math.exp(out) if log else out


def parse_ca_mortar_table(doc: dict, source: str = "table") -> CAMortarTable:
    """Build a :class:`CAMortarTable` from a TOML document laid out like ``data/ca_mortar.toml``."""
    def same_length(section: str, table: dict, keys: tuple):
        """Each list of ``keys`` in ``section`` has one entry per temperature."""
        for key in keys:
            n = len(table[key])
            if n != len(temps):
                raise ValueError(f"[{section}] {key} has {n} entries for {len(temps)} temperatures_C")

    try:
        temps = doc["temperatures_C"]
        fm_doc = doc["fractional_maxwell"]
        same_length("fractional_maxwell", fm_doc, ("E_MPa", "eta_MPa_s_alpha", "alpha"))
        fm = tuple(
            FractionalMaxwell(youngs_modulus=e * MPA, viscosity=eta * MPA, alpha=a)
            for e, eta, a in zip(fm_doc["E_MPa"], fm_doc["eta_MPa_s_alpha"], fm_doc["alpha"], strict=True)
        )
        zener, zr2, prony = (), (), ()
        if "zener" in doc:
            z = doc["zener"]
            same_length("zener", z, ("E1_MPa", "E2_MPa", "lambda_MPa_s"))
            zener = tuple(
                Zener(youngs_modulus=e1 * MPA, delayed_modulus=e2 * MPA, viscosity=lam * MPA)
                for e1, e2, lam in zip(z["E1_MPa"], z["E2_MPa"], z["lambda_MPa_s"], strict=True)
            )
            zr2 = tuple(z.get("R2", ()))
        if "prony" in doc:
            p = doc["prony"]
            same_length("prony", p, ("G0_MPa", "g"))
            prony = tuple(
                PronySeries(youngs_modulus=g0 * MPA, g=tuple(g), tau=tuple(p["tau_s"]))
                for g0, g in zip(p["G0_MPa"], p["g"], strict=True)
            )
        return CAMortarTable(tuple(temps), fm, zener, prony, tuple(fm_doc.get("R2", ())), zr2)
    except KeyError as exc:
        raise ValueError(f"CA mortar table {source}: missing key {exc.args[0]!r}") from None
    except (TypeError, ValueError) as exc:
        raise ValueError(f"CA mortar table {source}: {exc}") from None


@functools.lru_cache(maxsize=8)
def load_ca_mortar_table(path: str | None = None) -> CAMortarTable:
    """The built-in table (Chen et al. 2025, Tables 2 and 3) or a user TOML file of the same layout."""
    if path is None:
        text = resources.files("warptrack").joinpath("data/ca_mortar.toml").read_text()
        return parse_ca_mortar_table(tomllib.loads(text), "data/ca_mortar.toml")
    with open(path, "rb") as fh:
        try:
            doc = tomllib.load(fh)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"CA mortar table {path}: not valid TOML ({exc})") from None
    return parse_ca_mortar_table(doc, str(path))


def _table(table) -> CAMortarTable:
    if table is None or isinstance(table, (str, Path)):
        return load_ca_mortar_table(None if table is None else str(table))
    return table


def ca_mortar_fm(temperature_C: float, *, table=None) -> FractionalMaxwell:
    """FM parameters at ``temperature_C`` [degC], piecewise-linear in T between table nodes of
    log E, log eta and alpha.

    Why these variables: with log eta and alpha linear in T, log of the creep part
    t**alpha/(eta Gamma(1 + alpha)) is linear in T at every fixed t (up to the small curvature of
    log Gamma(1 + alpha) over 0.19..0.32), and so is log(1/E): both parts of J are geometric means of
    the neighbouring tables' parts, so the interpolated creep curve lies between the two measured
    ones at every time and stays positive. The four sets are not monotone in T (eta peaks at 0 C),
    so no single shift-factor law (WLF, Arrhenius) passes through them; piecewise-linear is the
    least assumption. Outside the node range a ValueError names ``temperature_C``.
    """
    tab = _table(table)
    temperature_C = tab.check_temperature(temperature_C)
    k = tab.node_index(temperature_C)
    if k is not None:  # exactly the tabulated set (exp(log x) would round)
        return tab.fm[k]
    temps = tab.temperatures_C
    return FractionalMaxwell(
        youngs_modulus=_interpolate(temps, [m.youngs_modulus for m in tab.fm], temperature_C, True),
        viscosity=_interpolate(temps, [m.viscosity for m in tab.fm], temperature_C, True),
        alpha=_interpolate(temps, [m.alpha for m in tab.fm], temperature_C, False),
    )


def ca_mortar_zener(temperature_C: float, *, table=None) -> Zener:
    """Zener parameters at ``temperature_C`` [degC], piecewise-linear in T of their logs."""
    tab = _table(table)
    temperature_C = tab.check_temperature(temperature_C)
    if not tab.zener:
        raise ValueError("CA mortar table has no Zener fits")
    k = tab.node_index(temperature_C)
    if k is not None:
        return tab.zener[k]
    temps = tab.temperatures_C
    return Zener(**{
        f: _interpolate(temps, [getattr(z, f) for z in tab.zener], temperature_C, True)
        for f in ("youngs_modulus", "delayed_modulus", "viscosity")
    })


def ca_mortar_prony(temperature_C: float, source: str = "converted", *, table=None) -> PronySeries:
    """Prony series of the CA mortar at ``temperature_C`` [degC], SI (youngs_modulus [Pa], tau [s]).

    source="converted": :func:`ca_mortar_fm` (interpolated in T) turned into a 7-term series at
    tau = 1e-2..1e4 s by :func:`fm_to_prony`; any temperature in the table's range.
    source="table3": the paper's published series, only at its node temperatures (-20, 0, 20, 40 C);
    Prony coefficients are not unique, so interpolating them would not follow the FM curves.
    ``table``: a :class:`CAMortarTable` or a TOML path; default the built-in table.
    """
    tab = _table(table)
    if source == "converted":
        return fm_to_prony(ca_mortar_fm(temperature_C, table=tab))
    if source == "table3":
        tab.check_temperature(temperature_C)
        k = tab.node_index(float(temperature_C))
        if not tab.prony or k is None:
            nodes = ", ".join(f"{v:g}" for v in tab.temperatures_C) if tab.prony else "none in this table"
            raise ValueError(f"temperature_C = {temperature_C}: source='table3' exists only at {nodes} degC")
        return tab.prony[k]
    raise ValueError(f"ca_mortar_prony: source must be 'converted' or 'table3', got {source!r}")


CA_MORTAR_POISSON = 0.45
"""CA mortar Poisson's ratio [-] (Chen et al. 2025, Table 7)."""
CA_MORTAR_DENSITY = 1800.0
"""CA mortar density [kg/m^3] (Chen et al. 2025, Table 7)."""


def ca_mortar_material(temperature_C: float, source: str = "converted", *, table=None,
                       poisson: float = CA_MORTAR_POISSON, density: float = CA_MORTAR_DENSITY,
                       relax: str = "all"):
    """The CA mortar as a :class:`warptrack.materials.Material` (the FE solver's input) at
    ``temperature_C`` [degC], from :func:`ca_mortar_prony`; density [kg/m^3], poisson [-]."""
    from .materials import Material

    prony = ca_mortar_prony(temperature_C, source, table=table)
    return Material(name=f"ca_mortar_{temperature_C:g}C", density=density, youngs_modulus=prony.youngs_modulus,
                    poisson=poisson, prony_g=prony.g, prony_tau=prony.tau, relax=relax)


def max_relative_creep_error(model, reference, t) -> float:
    """max |J_model/J_reference - 1| over times t [s] [-]."""
    return float(np.max(np.abs(model.creep_compliance(t) / reference.creep_compliance(t) - 1.0)))
