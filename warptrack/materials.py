"""Solid materials of the explicit solver: isotropic linear elasticity with an optional Prony series.

The Prony (generalised Maxwell) relaxation modulus is

    E(t) = E0 · (1 − Σ_i g_i (1 − exp(−t/τ_i)))

with E0 the instantaneous Young's modulus. With ``relax="all"`` (default) the whole stress tensor
relaxes with the same function (constant Poisson's ratio), so a uniaxial test reproduces the 1-D
series exactly; with ``relax="deviatoric"`` only the deviatoric stress relaxes and the bulk modulus
stays at its instantaneous value (ABAQUS's default for *VISCOELASTIC with shear data only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

RELAX_MODES = ("all", "deviatoric")


@dataclass(frozen=True, kw_only=True)
class Material:
    """An isotropic (visco)elastic solid.

    Attributes:
        name: label used in messages and exports.
        density: mass density [kg/m³], > 0.
        youngs_modulus: (instantaneous) Young's modulus E0 [Pa], > 0.
        poisson: Poisson's ratio [-], in (−1, 0.5).
        prony_g: Prony weights g_i [-], each ≥ 0 with Σ g_i < 1; empty for an elastic solid.
        prony_tau: relaxation times τ_i [s], each > 0, same length as ``prony_g``.
        relax: ``"all"`` (deviatoric and volumetric alike) or ``"deviatoric"``.
    """

    name: str = "material"
    density: float
    youngs_modulus: float
    poisson: float
    prony_g: tuple[float, ...] = field(default=())
    prony_tau: tuple[float, ...] = field(default=())
    relax: str = "all"

    def __post_init__(self):
        def bad(field_name, value, allowed):
            raise ValueError(f"material '{self.name}': {field_name} = {value!r} is outside {allowed}")

        if not (math.isfinite(self.density) and self.density > 0):
            bad("density", self.density, "(0, inf) kg/m^3")
        if not (math.isfinite(self.youngs_modulus) and self.youngs_modulus > 0):
            bad("youngs_modulus", self.youngs_modulus, "(0, inf) Pa")
        if not (-1.0 < self.poisson < 0.5):
            bad("poisson", self.poisson, "(-1, 0.5)")
        object.__setattr__(self, "prony_g", tuple(float(g) for g in self.prony_g))
        object.__setattr__(self, "prony_tau", tuple(float(t) for t in self.prony_tau))
        if len(self.prony_g) != len(self.prony_tau):
            bad("prony_g/prony_tau lengths", (len(self.prony_g), len(self.prony_tau)), "equal lengths")
        if any(not (g >= 0 and math.isfinite(g)) for g in self.prony_g):
            bad("prony_g", self.prony_g, "g_i >= 0")
        if sum(self.prony_g) >= 1.0:
            bad("sum(prony_g)", sum(self.prony_g), "[0, 1)")
        if any(not (t > 0 and math.isfinite(t)) for t in self.prony_tau):
            bad("prony_tau", self.prony_tau, "tau_i > 0 s")
        if self.relax not in RELAX_MODES:
            bad("relax", self.relax, RELAX_MODES)

    # -- derived elastic constants (instantaneous) -------------------------------------------
    @property
    def lame_lambda(self) -> float:
        """First Lamé parameter λ [Pa] (instantaneous)."""
        E, nu = self.youngs_modulus, self.poisson
        return E * nu / ((1 + nu) * (1 - 2 * nu))

    @property
    def shear_modulus(self) -> float:
        """Shear modulus μ [Pa] (instantaneous)."""
        return self.youngs_modulus / (2 * (1 + self.poisson))

    @property
    def bulk_modulus(self) -> float:
        """Bulk modulus K [Pa] (instantaneous)."""
        return self.youngs_modulus / (3 * (1 - 2 * self.poisson))

    @property
    def p_wave_speed(self) -> float:
        """Dilatational (P) wave speed sqrt((λ+2μ)/ρ) [m/s] with the instantaneous moduli."""
        return math.sqrt((self.lame_lambda + 2 * self.shear_modulus) / self.density)

    @property
    def s_wave_speed(self) -> float:
        """Shear (S) wave speed sqrt(μ/ρ) [m/s] with the instantaneous modulus."""
        return math.sqrt(self.shear_modulus / self.density)

    @property
    def bar_wave_speed(self) -> float:
        """Bar wave speed sqrt(E/ρ) [m/s]."""
        return math.sqrt(self.youngs_modulus / self.density)

    @property
    def is_viscoelastic(self) -> bool:
        return len(self.prony_g) > 0

    def relaxation_modulus(self, t: float) -> float:
        """Uniaxial relaxation modulus E(t) [Pa] at time t [s]."""
        return self.youngs_modulus * (
            1.0 - sum(g * (1.0 - math.exp(-t / tau)) for g, tau in zip(self.prony_g, self.prony_tau))
        )


def steel(name: str = "steel") -> Material:
    """Structural steel: ρ = 7850 kg/m³, E = 210 GPa, ν = 0.3 (verification cases)."""
    return Material(name=name, density=7850.0, youngs_modulus=210e9, poisson=0.3)
