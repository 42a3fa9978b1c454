"""CRTS I slab track on subgrade: the dimensions of every part (SI units, metres).

Coordinates: x along the track, y lateral (y = 0 the track centre line), z up with z = 0 at the
formation level (top of the subgrade surface layer). From the bottom up:

    subgrade body | subgrade bottom layer | subgrade surface layer | z = 0 | concrete base |
    CA mortar | track slab | (fastener) | rail

The slabs lie end to end with a gap between them; the model runs from the outer end of the first
slab (x = 0) to the outer end of the last, so its length is n·L_s + (n − 1)·g (21 slabs: 105.602 m).
At every joint between two slabs a cylindrical convex retaining block ("lug boss") stands on the
base, centred on the track centre line; each slab end has a semicircular notch around it with a
resin ring (notch radius − boss radius) between. The outer ends of the first and last slab carry no
notch (the blocks beyond them are outside the model).

Sources: NOTES.md of the project's reference folder (CRTS I design summaries, CHN60 three-box rail);
values marked "(typical)" are common practice, not from one source, and are configurable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True)
class TrackGeometry:
    """Dimensions of the CRTS I track model. Every length in metres.

    Attributes:
        slab_count: number of track slabs [-], >= 3 (the probe slab must have neighbours).
        slab_length: slab length along x [m] (4.962).
        slab_width: slab width along y [m] (2.40).
        slab_thickness: slab thickness [m] (0.19).
        slab_gap: gap between consecutive slabs [m] (0.07).
        fasteners_per_slab: fastener pairs (rail seats per rail) on one slab [-] (8).
        fastener_spacing: fastener pitch along x [m] (0.629; 8 × 0.629 = 4.962 + 0.07).
        fastener_edge_distance: first fastener's distance from the slab end [m]; None places the
            fasteners centred on the slab ((L_s − (n−1)·p)/2 = 0.2795).
        fastener_height: rail-foot bottom above the slab top [m] (0.03, rail pad and plate,
            typical). Must be > 0: the rail touches the slab only through the fasteners.
        rail_pad_length: length along x of the rail pad under the rail foot [m] (0.169, WJ-7
            fastener's rubber pad, 169 × 168 × 12 mm, WJ-7 product data). The distributed fastener
            (``TrackOptions.fastener_model``) spreads its load over this length × the foot width.
        baseplate_length, baseplate_width: the fastener's footprint on the slab along x and y
            [m] (0.204 × 0.486, the insulating pad under the WJ-7 iron base plate, 486 × 204 × 5 mm,
            WJ-7 product data; WJ-7 is a fastener for slab tracks such as CRTS I), centred
            under the rail; it must lie on the slab and clear the neighbouring fastener.
        rail_spacing: distance between the two rail centres [m] (1.505; gauge 1.435 + head 0.07).
        rail_head_width, rail_head_height: head box [m] (0.073 × 0.033).
        rail_web_width, rail_web_height: web box [m] (0.022 × 0.126).
        rail_foot_width, rail_foot_height: foot box [m] (0.150 × 0.017). The three boxes match the
            CHN60 area, second moment and neutral axis (NOTES.md).
        ca_thickness: CA mortar layer thickness [m] (0.05); its footprint is the slab's.
        boss_radius: lug-boss (convex retaining block) radius [m] (0.26, approximate).
        boss_height: lug-boss height above the base top [m] (0.25).
        notch_radius: radius of the semicircular notch in each slab end [m] (0.30); the ring
            notch_radius − boss_radius (0.04) holds the resin.
        base_width: concrete base width [m] (3.0, typical).
        base_thickness: concrete base thickness [m] (0.30, typical).
        subgrade_width: width of the modelled subgrade [m] (8.0, typical; the lateral sides are
            absorbing by default).
        surface_thickness: subgrade surface layer (graded gravel) [m] (0.4).
        bottom_thickness: subgrade bottom layer [m] (2.3).
        body_thickness: subgrade body modelled below [m] (3.0, typical; 3–5 m in practice).
    """

    slab_count: int = 21
    slab_length: float = 4.962
    slab_width: float = 2.40
    slab_thickness: float = 0.19
    slab_gap: float = 0.07
    fasteners_per_slab: int = 8
    fastener_spacing: float = 0.629
    fastener_edge_distance: float | None = None
    fastener_height: float = 0.03
    rail_pad_length: float = 0.169
    baseplate_length: float = 0.204
    baseplate_width: float = 0.486
    rail_spacing: float = 1.505
    rail_head_width: float = 0.073
    rail_head_height: float = 0.033
    rail_web_width: float = 0.022
    rail_web_height: float = 0.126
    rail_foot_width: float = 0.150
    rail_foot_height: float = 0.017
    ca_thickness: float = 0.05
    boss_radius: float = 0.26
    boss_height: float = 0.25
    notch_radius: float = 0.30
    base_width: float = 3.0
    base_thickness: float = 0.30
    subgrade_width: float = 8.0
    surface_thickness: float = 0.4
    bottom_thickness: float = 2.3
    body_thickness: float = 3.0

    def __post_init__(self):
        def need(ok, name, allowed):
            if not ok:
                raise ValueError(f"TrackGeometry.{name} = {getattr(self, name)!r} is outside {allowed}")

        lengths = [
            "slab_length", "slab_width", "slab_thickness", "slab_gap", "fastener_spacing",
            "fastener_height", "rail_pad_length", "baseplate_length", "baseplate_width", "rail_spacing", "rail_head_width", "rail_head_height",
            "rail_web_width", "rail_web_height", "rail_foot_width", "rail_foot_height",
            "ca_thickness", "boss_radius", "boss_height", "notch_radius", "base_width",
            "base_thickness", "subgrade_width", "surface_thickness", "bottom_thickness",
            "body_thickness",
        ]
        for name in lengths:
            v = getattr(self, name)
            need(isinstance(v, (int, float)) and math.isfinite(v) and v > 0, name, "(0, inf) m")
        need(isinstance(self.slab_count, int) and 3 <= self.slab_count <= 200, "slab_count", "[3, 200]")
        need(isinstance(self.fasteners_per_slab, int) and 1 <= self.fasteners_per_slab <= 40,
             "fasteners_per_slab", "[1, 40]")
        span = (self.fasteners_per_slab - 1) * self.fastener_spacing
        need(span < self.slab_length, "fastener_spacing",
             f"(0, {self.slab_length / max(self.fasteners_per_slab - 1, 1):.4g}) m (fasteners must fit on the slab)")
        e = self.fastener_edge
        need(0 < e and e + span < self.slab_length, "fastener_edge_distance",
             f"(0, {self.slab_length - span:.4g}) m")
        need(self.boss_radius < self.notch_radius, "boss_radius", f"(0, notch_radius = {self.notch_radius}) m")
        need(self.slab_gap / 2 < 0.5 * self.notch_radius, "slab_gap",
             f"(0, notch_radius = {self.notch_radius}) m")
        need(self.notch_radius < 0.25 * self.slab_length, "notch_radius",
             f"(boss_radius, slab_length/4 = {0.25 * self.slab_length:.4g}) m")
        need(self.boss_height > self.ca_thickness, "boss_height", f"({self.ca_thickness}, inf) m")
        half_foot = self.rail_foot_width / 2
        need(self.rail_spacing / 2 - half_foot > self.notch_radius + 0.1, "rail_spacing",
             f"({2 * (self.notch_radius + 0.1 + half_foot):.4g}, {self.slab_width - self.rail_foot_width:.4g}) m")
        need(self.rail_spacing / 2 + half_foot < self.slab_width / 2, "slab_width",
             f"({self.rail_spacing + self.rail_foot_width:.4g}, base_width) m")
        need(self.slab_width < self.base_width, "base_width", f"({self.slab_width}, subgrade_width) m")
        need(self.base_width < self.subgrade_width, "subgrade_width", f"({self.base_width}, inf) m")
        need(self.rail_pad_length < self.fastener_spacing, "rail_pad_length", f"(0, {self.fastener_spacing}) m")
        need(self.baseplate_length < self.fastener_spacing and self.baseplate_length / 2 < e,
             "baseplate_length", f"(0, min(fastener_spacing, 2 * fastener edge distance = {2 * e:.4g})) m")
        need(self.rail_spacing / 2 + self.baseplate_width / 2 < self.slab_width / 2
             and self.baseplate_width < self.rail_spacing, "baseplate_width",
             f"(0, min(slab_width - rail_spacing, rail_spacing) = "
             f"{min(self.slab_width - self.rail_spacing, self.rail_spacing):.4g}) m")
        need(self.rail_web_width < self.rail_head_width and self.rail_web_width < self.rail_foot_width,
             "rail_web_width", "(0, min(rail_head_width, rail_foot_width)) m")

    # -- along the track ------------------------------------------------------------------------
    @property
    def slab_pitch(self) -> float:
        """Slab length plus gap [m]."""
        return self.slab_length + self.slab_gap

    @property
    def length(self) -> float:
        """Model length: outer end of the first slab to outer end of the last [m]."""
        return self.slab_count * self.slab_length + (self.slab_count - 1) * self.slab_gap

    @property
    def fastener_edge(self) -> float:
        """First fastener's distance from the slab end [m] (resolved default)."""
        if self.fastener_edge_distance is not None:
            return float(self.fastener_edge_distance)
        return 0.5 * (self.slab_length - (self.fasteners_per_slab - 1) * self.fastener_spacing)

    @property
    def slab_x0(self) -> np.ndarray:
        """x of each slab's start [m], shape [slab_count]."""
        return np.arange(self.slab_count) * self.slab_pitch

    @property
    def slab_x1(self) -> np.ndarray:
        """x of each slab's end [m], shape [slab_count]."""
        return self.slab_x0 + self.slab_length

    @property
    def joint_x(self) -> np.ndarray:
        """x of each joint centre (lug-boss axis) between two slabs [m], shape [slab_count − 1]."""
        return self.slab_x1[:-1] + 0.5 * self.slab_gap

    @property
    def fastener_x(self) -> np.ndarray:
        """x of every fastener [m], shape [slab_count, fasteners_per_slab]."""
        k = np.arange(self.fasteners_per_slab) * self.fastener_spacing
        return self.slab_x0[:, None] + self.fastener_edge + k[None, :]

    # -- across the track -----------------------------------------------------------------------
    @property
    def rail_y(self) -> float:
        """Lateral position of the (right, y > 0) rail centre [m]."""
        return 0.5 * self.rail_spacing

    # -- heights --------------------------------------------------------------------------------
    @property
    def z_bottom(self) -> float:
        """Bottom of the model (subgrade body bottom) [m]."""
        return -(self.surface_thickness + self.bottom_thickness + self.body_thickness)

    @property
    def z_base_top(self) -> float:
        return self.base_thickness

    @property
    def z_ca_top(self) -> float:
        return self.base_thickness + self.ca_thickness

    @property
    def z_slab_top(self) -> float:
        return self.z_ca_top + self.slab_thickness

    @property
    def z_boss_top(self) -> float:
        return self.base_thickness + self.boss_height

    @property
    def z_rail_bottom(self) -> float:
        return self.z_slab_top + self.fastener_height

    @property
    def rail_height(self) -> float:
        return self.rail_foot_height + self.rail_web_height + self.rail_head_height

    @property
    def z_rail_top(self) -> float:
        return self.z_rail_bottom + self.rail_height

    # -- closed-form quantities used by the tests and reports --------------------------------------
    @property
    def rail_area(self) -> float:
        """Cross-section area of the three-box rail [m²]."""
        return (self.rail_head_width * self.rail_head_height + self.rail_web_width * self.rail_web_height
                + self.rail_foot_width * self.rail_foot_height)

    @property
    def notch_area(self) -> float:
        """Plan area cut from one slab end by its notch [m²]: the circular segment of radius R
        beyond the slab end, which lies slab_gap/2 from the notch centre."""
        R, d = self.notch_radius, 0.5 * self.slab_gap
        return R * R * math.acos(d / R) - d * math.sqrt(R * R - d * d)

    @property
    def slab_plan_area(self) -> float:
        """Plan area of all slabs (minus notches) [m²], full width."""
        notches = 2 * (self.slab_count - 1)
        return self.slab_count * self.slab_length * self.slab_width - notches * self.notch_area
