"""Materials of the CRTS I track model.

Source of the elastic constants: Chen, Wu, Yao & Su, Lubricants 2025, 13(2), 58, Table 7
(density [kg/m³], Young's modulus [Pa], Poisson's ratio [-]). The CA mortar's modulus is not in
Table 7: it is a Prony series at the chosen temperature (the paper's Table 3 / the fractional
Maxwell fits), supplied by :func:`warptrack.viscoelastic.ca_mortar_prony` or given explicitly.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..materials import Material

#: Table 7 of Chen et al. (2025): name -> (density [kg/m³], Young's modulus [Pa], Poisson's ratio).
TABLE7 = {
    "rail": (7850.0, 2.06e11, 0.30),
    "slab": (2500.0, 3.65e10, 0.20),
    "lug_boss": (2440.0, 3.40e10, 0.20),
    "base": (2500.0, 3.60e10, 0.20),
    "subgrade_surface": (2250.0, 2.50e8, 0.27),
    "subgrade_bottom": (2130.0, 1.60e8, 0.32),
    "subgrade_body": (2000.0, 1.20e8, 0.35),
}

#: CA mortar density [kg/m³] and Poisson's ratio [-] (Table 7; its modulus comes from the Prony series).
CA_MORTAR_DENSITY = 1800.0
CA_MORTAR_POISSON = 0.45

#: Resin of the ring around the lug boss, used only when the ring is meshed as a soft layer
#: (TrackOptions.ring = "soft"). Not in the paper; a soft polymer placeholder (typical):
#: ρ = 1200 kg/m³, E = 20 MPa, ν = 0.45. Give your own with ``track_materials(resin=...)``.
RESIN_DEFAULT = (1200.0, 2.0e7, 0.45)


@dataclass(frozen=True, kw_only=True)
class TrackMaterials:
    """One :class:`~warptrack.materials.Material` per part of the track model."""

    rail: Material
    slab: Material
    lug_boss: Material
    base: Material
    subgrade_surface: Material
    subgrade_bottom: Material
    subgrade_body: Material
    ca_mortar: Material
    resin: Material

    def by_part(self) -> dict[str, Material]:
        """Part name -> material (the part names of :mod:`warptrack.track.mesh`)."""
        return {name: getattr(self, name) for name in PART_MATERIALS}


PART_MATERIALS = ("rail", "slab", "ca_mortar", "lug_boss", "base", "subgrade_surface",
                  "subgrade_bottom", "subgrade_body", "resin")


def ca_mortar_material(temperature_C: float = 20.0, *, youngs_modulus: float | None = None,
                       g=None, tau=None, source: str = "converted", relax: str = "all") -> Material:
    """The CA mortar as a Prony-series solid.

    Either give ``youngs_modulus`` [Pa] (instantaneous E0), ``g`` [-] and ``tau`` [s] explicitly,
    or leave them None to take :func:`warptrack.viscoelastic.ca_mortar_prony` at
    ``temperature_C`` [°C] (``source`` is passed on: "converted" or "table3").
    """
    explicit = [v is not None for v in (youngs_modulus, g, tau)]
    if any(explicit) and not all(explicit):
        raise ValueError("ca_mortar_material: give all of youngs_modulus, g and tau, or none of them")
    if not any(explicit):
        try:
            from ..viscoelastic import ca_mortar_prony
        except ImportError as exc:  # the viscoelastic module is developed separately
            raise ValueError(
                "ca_mortar_material: warptrack.viscoelastic.ca_mortar_prony is not available; "
                "pass youngs_modulus, g and tau explicitly"
            ) from exc
        series = ca_mortar_prony(temperature_C, source)
        youngs_modulus, g, tau = series.youngs_modulus, series.g, series.tau
    return Material(name="ca_mortar", density=CA_MORTAR_DENSITY, youngs_modulus=float(youngs_modulus),
                    poisson=CA_MORTAR_POISSON, prony_g=tuple(g), prony_tau=tuple(tau), relax=relax)


def track_materials(temperature_C: float = 20.0, *, ca_mortar: Material | None = None,
                    resin: Material | None = None, **overrides: Material) -> TrackMaterials:
    """Table 7 materials with the CA mortar at ``temperature_C`` [°C].

    ``ca_mortar``: a ready Material (e.g. from :func:`ca_mortar_material` with explicit Prony
    terms); default ``ca_mortar_material(temperature_C)``. ``overrides``: replace any other part's
    material by name (``slab=Material(...)``).
    """
    unknown = set(overrides) - set(TABLE7)
    if unknown:
        raise ValueError(f"track_materials: unknown part(s) {sorted(unknown)}; known: {sorted(TABLE7)}")
    parts = {name: Material(name=name, density=rho, youngs_modulus=E, poisson=nu)
             for name, (rho, E, nu) in TABLE7.items()}
    parts.update(overrides)
    rho, E, nu = RESIN_DEFAULT
    return TrackMaterials(
        ca_mortar=ca_mortar if ca_mortar is not None else ca_mortar_material(temperature_C),
        resin=resin if resin is not None else Material(name="resin", density=rho, youngs_modulus=E, poisson=nu),
        **parts,
    )
