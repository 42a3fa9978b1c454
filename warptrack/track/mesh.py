"""Structured hexahedral mesh of the CRTS I track: every layer of the track bed (base, CA mortar,
slab, lug bosses) is an extrusion of one plan-view quadrilateral mesh, so layers that touch share
nodes (they are tied when the builder merges coincident nodes). The subgrade layers stand either
on the same plan mesh or (the presets, ``MeshPreset.subgrade_lateral_step`` = 4) on their own
tensor grid, whose lines are a subset of the track bed's; the base's bottom nodes off that grid
are then tied to the subgrade's top faces (track/model.py).

Plan mesh (x along the track, y lateral):

* a tensor grid of x lines (slab ends, every fastener, subdivisions between them) and y lines
  (track centre, rail seat, slab edge, base edge, subgrade edge), except
* a patch around each joint, [x_j − a_l, x_j + a_r] × [0, a_y] (mirrored to y < 0 in the full
  model), meshed as an O-grid that follows the circles of the lug boss (radius r) and of the slab
  notch (radius R). Its boundary nodes are the tensor-grid nodes on the patch edges, so patch and
  grid conform. Inside it: the boss (a core rectangle and an outer ring of cells ending on the
  circle r), the resin ring (r..R, one cell across), the notched slab ends (radial cells from the
  circle R to the patch edge) and the gap between the slabs (one cell wide).

The circles are polygons with their nodes on the true circle; the area deficit of a polygon with
angular steps Δθ_i is 1 − Σ sin Δθ_i / Σ Δθ_i (:func:`polygon_area_deficit`), e.g. 3.3 % for the
boss of the ``coarse`` preset, 2.0 % for ``paper``. The notch's chord across the gap (between the
two slab corners) cuts its circle's sagitta R − sqrt(R² − (g/2)²) = 2 mm.

Extrusions (z levels from the preset): the three subgrade layers under the whole width; the base
under the base width; CA mortar and slab under the slab cells only; the lug boss on its cells from
the base top to the boss top. The resin ring is a void by default (boss and slab are not connected:
the ring's 40 mm of resin is far softer than either concrete); with ``ring="soft"`` its cells are
extruded as a resin layer tied to both. The rail is a separate three-box grid (foot, web, head) on
its own x lines (fasteners and subdivisions), ``fastener_height`` above the slab: it touches the
slab only through the fastener connectors.
"""

from __future__ import annotations

import math
import warnings
import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .geometry import TrackGeometry

#: Plan-cell tags (what stands on a plan cell).
TAG_SLAB, TAG_GAP, TAG_BASE, TAG_SUBGRADE, TAG_BOSS, TAG_RING = range(6)

#: Nodes closer than this [m] are the same plan node.
PLAN_MERGE_TOL = 1e-7

RING_MODES = ("gap", "soft")


@dataclass(frozen=True, kw_only=True)
class MeshPreset:
    """Mesh density of the track model.

    Attributes:
        name: label.
        rail_cells_per_fastener: rail elements along x per fastener spacing [-].
        rail_web_cells: rail web elements over its height [-].
        track_cells_per_fastener: slab/base/subgrade elements along x per fastener spacing [-].
        slab_dy: largest lateral cell in the slab footprint before ``lateral_division`` [m].
        base_dy: largest lateral cell between the slab edge and the base edge before
            ``lateral_division`` [m].
        subgrade_dy: largest lateral cell beyond the base edge [m].
        subgrade_grading: growth ratio of the lateral cells beyond the base edge [-]: 1 (default)
            cells of ``subgrade_dy``; > 1 cells starting at ``base_dy`` / ``lateral_division``
            (the base strip's cell) at the base edge and
            growing by this ratio up to ``subgrade_dy`` (the base edge bearing on the soil is a
            stress singularity; README, static study).
        patch_extent_y: lateral half-extent a_y of the joint patch [m]; None: up to the first
            fastener node line (rail centre − fastener spread).
        patch_y_cells: cells across the patch's lateral extent before ``lateral_division`` [-].
        lateral_division: every lateral cell of the track bed (joint patch, slab footprint with
            the rail seat, base strip; the first graded subgrade cell too) cut into this many
            equal cells [-]. Why: the lateral lines run between fixed lines (patch edge, rail
            seat edges and centre, slab and base edges), and filling each interval with cells no
            longer than a size does not nest: the paper preset's cells between 0.45 m and the
            rail seat were the coarse preset's, and no preset cut the rail seat's two cells. A
            division nests: the presets keep the coarse sizes and divide by 1, 2 and 4, so each
            preset's lines hold the previous one's and every lateral cell near the probe halves
            from one preset to the next (issue 6's mesh convergence).
        lateral_grading: 0 (default): the cells between the joint patch and the rail seat and
            between the rail seat and the slab edge are equal cells no longer than ``slab_dy``.
            r > 1: they grow geometrically away from the rail seat, the first from the rail
            seat's own cell, each at most r times its neighbour (the fewest cells that allow it),
            before ``lateral_division``. Why: the CA mortar (ν = 0.45, Table 7) is nearly
            incompressible and confined between two concrete layers. Its vertical stress falls
            steeply at the slab's free edge (a boundary layer about the layer's thickness wide),
            and one-point cells wider than that answer with an overshoot of 10–25 % in the cell
            next to the edge cell; the overshoot grows with ν (none at ν = 0.30) and appears
            once the layer has interior nodes (``ca_cells_z`` >= 2). Ungraded, that cell was the
            rail seat's outboard neighbour (5 times its width) on the paper preset, so the
            probe's stress fit took it in, and the static CA stress at the probe did not
            converge (+2.04, then +2.08 kPa from coarse to paper to fine). Graded, it lies two or
            more cells from the probe (README "Mesh convergence").
        subgrade_lateral_step: 1 (default): the subgrade layers stand on the track bed's plan mesh
            and share every node with the base. n > 1: the subgrade gets its own tensor grid,
            whose x lines are the track bed's outside the probe zone and whose y lines under the
            base are every n-th of the track bed's (and the base edge; the track bed's beyond
            it); the base's bottom nodes that are not subgrade nodes are tied to the subgrade's
            top faces (``TrackOptions.tie_penalty``). Why: the CA mortar stress at the probe
            needs fine lateral cells in the track bed, and on a shared plan every lateral line
            also runs through the whole subgrade, which does not need them. Every subgrade line
            being a track bed line, each base bottom face lies on one subgrade face, and the
            tie passes the patch test (tests/test_tie.py).
        patch_margin: the patch reaches at least this far beyond the notch radius along x [m].
        boss_core_fraction: core rectangle corner radius / boss radius [-].
        boss_radial_cells, notch_radial_cells: cells from the boss core to its circle, and from the
            notch circle to the patch edge [-].
        slab_cells_z, ca_cells_z, base_cells_z, surface_cells_z, bottom_cells_z, body_cells_z:
            elements through each layer [-].
        probe_slabs: the middle slabs (an odd count, centred on the probe slab; 0: none) whose
            track bed is refined along x between their second and second-last fastener [-].
        probe_refinement: factor on ``track_cells_per_fastener`` there [-]. Why: the CA mortar's
            vertical stress has a local maximum under each fastener (on the fine mesh its envelope
            dips by roughly 10–15 % between two fasteners), and a cell of one fastener
            spacing (coarse) or half of one (paper) averages part of that peak away. Refining
            only the probe slab costs +3 % elements and lifts the paper preset's CA stress at
            the probe by +3.5 % (static study of the presets of d825dd8, README "Mesh
            convergence"), at no cost to the time step.
    """

    name: str = "custom"
    rail_cells_per_fastener: int = 5
    rail_web_cells: int = 2
    track_cells_per_fastener: int = 2
    slab_dy: float = 0.25
    base_dy: float = 0.3
    subgrade_dy: float = 1.25
    subgrade_grading: float = 1.0
    patch_extent_y: float | None = None
    patch_y_cells: int = 1
    patch_margin: float = 0.1
    boss_core_fraction: float = 0.55
    boss_radial_cells: int = 1
    notch_radial_cells: int = 1
    slab_cells_z: int = 2
    ca_cells_z: int = 1
    base_cells_z: int = 2
    surface_cells_z: int = 1
    bottom_cells_z: int = 2
    body_cells_z: int = 2
    probe_slabs: int = 0
    probe_refinement: int = 1
    lateral_division: int = 1
    lateral_grading: float = 0.0
    subgrade_lateral_step: int = 1

    def __post_init__(self):
        ints = ["rail_cells_per_fastener", "rail_web_cells", "track_cells_per_fastener", "patch_y_cells",
                "boss_radial_cells", "notch_radial_cells", "slab_cells_z", "ca_cells_z", "base_cells_z",
                "surface_cells_z", "bottom_cells_z", "body_cells_z", "probe_refinement", "lateral_division",
                "subgrade_lateral_step"]
        for n in ints:
            v = getattr(self, n)
            if not (isinstance(v, int) and 1 <= v <= 64):
                raise ValueError(f"MeshPreset.{n} = {v!r} is outside [1, 64]")
        for n in ("slab_dy", "base_dy", "subgrade_dy", "patch_margin"):
            v = getattr(self, n)
            if not (math.isfinite(v) and 0.01 <= v <= 10.0):
                raise ValueError(f"MeshPreset.{n} = {v!r} is outside [0.01, 10] m")
        if not (isinstance(self.probe_slabs, int) and 0 <= self.probe_slabs <= 63
                and (self.probe_slabs == 0 or self.probe_slabs % 2 == 1)):
            raise ValueError(f"MeshPreset.probe_slabs = {self.probe_slabs!r} is outside {{0, 1, 3, 5, ..., 63}} "
                             "(an odd count: the slabs are centred on the middle one)")
        if not (self.lateral_grading == 0.0 or (math.isfinite(self.lateral_grading) and 1.0 < self.lateral_grading <= 5.0)):
            raise ValueError(f"MeshPreset.lateral_grading = {self.lateral_grading!r} is outside {{0}} ∪ (1, 5]")
        if not (math.isfinite(self.subgrade_grading) and 1.0 <= self.subgrade_grading <= 3.0):
            raise ValueError(f"MeshPreset.subgrade_grading = {self.subgrade_grading!r} is outside [1, 3]")
        if not (0.2 <= self.boss_core_fraction <= 0.8):
            raise ValueError(f"MeshPreset.boss_core_fraction = {self.boss_core_fraction} is outside [0.2, 0.8]")


#: The presets' :attr:`MeshPreset.lateral_grading` [-]: neighbouring lateral cells of the slab
#: footprint differ by at most this factor (the usual rule for graded meshes), which keeps the
#: CA mortar's pressure smooth around the probe (README "Mesh convergence").
LATERAL_GRADING = 2.0

PRESETS = {
    # The three presets are one nested family: paper is coarse with every count doubled and every
    # size halved along every direction (refine_preset(coarse, rail=2, track_z=2, track_y=2, x=2,
    # subgrade=2)), and fine is paper doubled again, so that each preset's grid lines hold the
    # previous one's and coarse -> paper -> fine halves every cell twice (mesh convergence,
    # README; tests/test_track_builder.py checks the nesting). Not refined: the rail's
    # cross-section (its foot and head boxes). The lateral cells are the coarse sizes divided by
    # ``lateral_division`` (1, 2, 4), those of the slab footprint graded away from the rail seat
    # (``lateral_grading``, the CA mortar's pressure); the subgrade has its own grid, tied to the
    # base, with every fourth of the track bed's lateral lines under the base
    # (``subgrade_lateral_step``), so the finest lateral lines do not run through the soil; it
    # too halves from preset to preset. The rail has 2, 4, 8 cells per fastener spacing and the
    # subgrade every fourth line (they were 3, 6, 12 and every second), which pays for the graded
    # lateral cells and keeps the paper preset near the paper's element count. What that costs
    # (static, 5 slabs, one wheel; README "Mesh convergence"): halving the rail's cells moves the
    # rail foot +0.54 %, the CA stress +0.53 % and the fastener force +1.30 % from coarse, and
    # +0.15 %, +0.11 %, +0.34 % from paper; halving the subgrade moves the CA stress and the
    # fastener force by less than 0.03 % from either (the slab +0.63 %, +0.40 %).
    # All three refine the probe slab's track bed twice along x (probe_refinement): the CA
    # mortar's stress peak under the fastener is about half a fastener spacing wide.
    # Small: for host tests and short CPU runs. The tensor grid needs x lines at all 168 fastener
    # positions and both ends of each slab, so 21 slabs cannot go below ~200 x cells.
    "coarse": MeshPreset(
        name="coarse", rail_cells_per_fastener=2, rail_web_cells=1, track_cells_per_fastener=1,
        slab_dy=0.5, base_dy=0.6, subgrade_dy=2.5, patch_extent_y=0.45, patch_y_cells=1,
        slab_cells_z=1, ca_cells_z=1, base_cells_z=1, surface_cells_z=1, bottom_cells_z=1, body_cells_z=1,
        probe_slabs=1, probe_refinement=2, lateral_division=1, lateral_grading=LATERAL_GRADING, subgrade_lateral_step=4,
    ),
    # About the paper's 100,440 C3D8R elements for the full-width model (113,296).
    "paper": MeshPreset(
        name="paper", rail_cells_per_fastener=4, rail_web_cells=2, track_cells_per_fastener=2,
        slab_dy=0.5, base_dy=0.6, subgrade_dy=1.25, patch_extent_y=0.45, patch_y_cells=1,
        boss_radial_cells=2, notch_radial_cells=2,
        slab_cells_z=2, ca_cells_z=2, base_cells_z=2, surface_cells_z=2, bottom_cells_z=2, body_cells_z=2,
        probe_slabs=1, probe_refinement=2, lateral_division=2, lateral_grading=LATERAL_GRADING, subgrade_lateral_step=4,
    ),
    # Twice the paper's density along every direction (rail, track bed and subgrade; about 8x
    # the elements).
    "fine": MeshPreset(
        name="fine", rail_cells_per_fastener=8, rail_web_cells=4, track_cells_per_fastener=4,
        slab_dy=0.5, base_dy=0.6, subgrade_dy=0.625, patch_extent_y=0.45, patch_y_cells=1,
        boss_radial_cells=4, notch_radial_cells=4,
        slab_cells_z=4, ca_cells_z=4, base_cells_z=4, surface_cells_z=4, bottom_cells_z=4, body_cells_z=4,
        probe_slabs=1, probe_refinement=2, lateral_division=4, lateral_grading=LATERAL_GRADING, subgrade_lateral_step=4,
    ),
}


def get_preset(preset) -> MeshPreset:
    """A :class:`MeshPreset` from its name (``coarse``, ``paper``, ``fine``) or itself."""
    if isinstance(preset, MeshPreset):
        return preset
    try:
        return PRESETS[preset]
    except (KeyError, TypeError):
        raise ValueError(f"mesh preset {preset!r} is not one of {sorted(PRESETS)}") from None


#: The preset fields of each group of mesh directions (:func:`refine_preset`).
REFINEMENT_GROUPS = {
    "rail": ("rail_cells_per_fastener", "rail_web_cells"),
    "track_z": ("slab_cells_z", "ca_cells_z", "base_cells_z"),
    "track_y": ("lateral_division", "boss_radial_cells", "notch_radial_cells"),
    "x": ("track_cells_per_fastener",),
    "subgrade": ("subgrade_dy", "surface_cells_z", "bottom_cells_z", "body_cells_z"),
    # the subgrade group's parts, to split its change (not combined with "subgrade" itself)
    "surface_z": ("surface_cells_z",),
    "deep_z": ("bottom_cells_z", "body_cells_z"),
    "subgrade_y": ("subgrade_dy",),
}


def refine_preset(preset, name: str | None = None, **factors: int) -> MeshPreset:
    """``preset`` refined by an integer factor per group of directions: the group's cell counts
    multiplied and its cell sizes divided by the factor. Groups (:data:`REFINEMENT_GROUPS`):
    ``rail`` (rail cells along x and over the web), ``track_z`` (slab, CA mortar and base through
    their thickness), ``track_y`` (lateral cells of slab, base, joint patch, boss and notch),
    ``x`` (slab, base and subgrade cells per fastener spacing), ``subgrade`` (through each
    subgrade layer, and laterally beyond the base). All groups by 2 turn ``paper`` into ``fine``.
    The subgrade group's parts can be refined alone: ``surface_z`` (through the surface layer),
    ``deep_z`` (through the bottom layer and the body), ``subgrade_y`` (laterally beyond the
    base); overlapping groups in one call are refused.

    >>> refine_preset("paper", subgrade=4).body_cells_z
    12
    """
    p = get_preset(preset)
    changes = {}
    for group, k in factors.items():
        if group not in REFINEMENT_GROUPS:
            raise ValueError(f"refine_preset: group {group!r} is not one of {sorted(REFINEMENT_GROUPS)}")
        shared = [f for f in REFINEMENT_GROUPS[group] if f in changes]
        if shared:
            raise ValueError(f"refine_preset: group {group!r} refines {', '.join(shared)} a second time "
                             f"(groups {sorted(factors)} overlap)")
        if not (isinstance(k, int) and 1 <= k <= 16):
            raise ValueError(f"refine_preset: factor {group} = {k!r} is outside [1, 16] (an integer)")
        for f in REFINEMENT_GROUPS[group]:
            v = getattr(p, f)
            changes[f] = v * k if isinstance(v, int) else v / k
    label = name or "+".join([p.name] + [f"{g}{k}" for g, k in factors.items() if k != 1])
    return dataclasses.replace(p, name=label, **changes)


# -- grid lines ------------------------------------------------------------------------------------
def _fill(a: float, b: float, h: float, division: int = 1) -> list[float]:
    """Points after ``a`` up to and including ``b`` [m]: equal cells no longer than ``h``, each
    cut into ``division`` equal cells."""
    n = max(1, math.ceil((b - a) / h - 1e-9)) * division
    return [a + (b - a) * i / n for i in range(1, n)] + [b]


def _grown_cells(length: float, first_neighbour: float, ratio: float, h: float) -> list[float]:
    """Cells [m] filling ``length`` [m] that grow geometrically, c_i = s q^i (i = 1 … n, s =
    ``first_neighbour``, the cell before them): the fewest n for which q <= ``ratio`` and the last
    cell is no longer than ``h``; q solves Σ c_i = length (bisection; q < 1, cells shrinking, only
    if one cell of s·ratio would overshoot a short interval)."""
    for n in range(1, 200):
        lo, hi = 0.0, ratio
        total = lambda q: first_neighbour * sum(q ** i for i in range(1, n + 1))  # noqa: E731
        if total(hi) < length - 1e-12:
            continue  # n cells cannot fill it within the ratio
        for _ in range(200):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if total(mid) < length else (lo, mid)
        q = 0.5 * (lo + hi)
        cells = [first_neighbour * q ** i for i in range(1, n + 1)]
        if cells[-1] <= h * (1 + 1e-9):
            cells[-1] += length - sum(cells)  # the bisection's last rounding
            return cells
    raise ValueError(f"no graded fill of {length} m from a {first_neighbour} m cell at ratio {ratio}")


def _divided(a: float, cells, division: int) -> list[float]:
    """Points after ``a`` [m]: the ends of ``cells`` [m] laid from ``a``, each cut into
    ``division`` equal cells."""
    out, x = [], a
    for c in cells:
        out += [x + c * i / division for i in range(1, division)] + [x + c]
        x += c
    return out


def _lines(keys, h) -> np.ndarray:
    out = [keys[0]]
    for a, b in zip(keys[:-1], keys[1:]):
        out += _fill(a, b, h)
    return np.array(out)


def probe_zone(geom: TrackGeometry, preset: MeshPreset) -> tuple[float, float] | None:
    """The x range [m] refined by ``preset.probe_refinement``: from the second fastener of the first
    to the second-last fastener of the last of the ``preset.probe_slabs`` middle slabs (None when
    there is none). The bays next to the slab ends stay as they are: the joint patch around the
    lug boss reaches into them, and every joint keeps the same patch."""
    if preset.probe_slabs == 0 or preset.probe_refinement == 1:
        return None
    if preset.probe_slabs > geom.slab_count:
        raise ValueError(f"MeshPreset.probe_slabs = {preset.probe_slabs} is outside [0, {geom.slab_count}] "
                         f"(the model's slab count)")
    mid = (geom.slab_count - 1) // 2
    first, last = mid - preset.probe_slabs // 2, mid + preset.probe_slabs // 2
    if geom.fasteners_per_slab < 3:
        raise ValueError(f"MeshPreset.probe_slabs = {preset.probe_slabs}: a probe zone needs at least 3 fasteners "
                         f"per slab (the model has {geom.fasteners_per_slab})")
    return float(geom.fastener_x[first][1]), float(geom.fastener_x[last][-2])


def track_x_lines(geom: TrackGeometry, preset: MeshPreset) -> np.ndarray:
    """x lines of the track bed [m]: slab ends, every fastener, subdivisions between them
    (``probe_refinement`` times finer inside :func:`probe_zone`)."""
    h = geom.fastener_spacing / preset.track_cells_per_fastener
    zone = probe_zone(geom, preset)
    keys = []
    for x0, x1, xf in zip(geom.slab_x0, geom.slab_x1, geom.fastener_x):
        keys += [x0, *xf, x1]
    xs = [keys[0]]
    for a, b in zip(keys[:-1], keys[1:]):
        inside = zone is not None and zone[0] - 1e-9 <= a and b <= zone[1] + 1e-9
        # a gap (x1 -> next x0) is one cell when shorter than h
        xs += _fill(a, b, h / preset.probe_refinement if inside else h)
    return np.array(xs)


def track_y_lines(geom: TrackGeometry, preset: MeshPreset, spread: float) -> tuple[np.ndarray, float]:
    """y lines for y >= 0 [m] and the patch half-extent a_y [m].

    ``spread``: lateral offset of the outer fastener nodes from the rail centre [m] (0: one node).
    """
    yr = geom.rail_y
    first = yr - spread
    a_y = first if preset.patch_extent_y is None else preset.patch_extent_y
    R = geom.notch_radius
    if not (R + 0.05 <= a_y <= first + 1e-12):
        raise ValueError(f"MeshPreset.patch_extent_y = {a_y} is outside [{R + 0.05:.4g}, {first:.4g}] m")
    k = preset.lateral_division
    ys = [0.0] + _fill(0.0, a_y, a_y / preset.patch_y_cells, k)
    r = preset.lateral_grading
    seat = spread if spread > 0 else preset.slab_dy  # the rail seat's cell before division
    if first > a_y + 1e-9:
        if r > 0:  # growing from the rail seat towards the patch
            ys += _divided(a_y, list(reversed(_grown_cells(first - a_y, seat, r, preset.slab_dy))), k)
        else:
            ys += _fill(a_y, first, preset.slab_dy, k)
    if spread > 0:  # the rail seat: its edges and centre, each half cut into k cells
        ys += _fill(first, yr, spread, k) + _fill(yr, yr + spread, spread, k)
    if r > 0:
        ys += _divided(ys[-1], _grown_cells(geom.slab_width / 2 - ys[-1], seat, r, preset.slab_dy), k)
    else:
        ys += _fill(ys[-1], geom.slab_width / 2, preset.slab_dy, k)
    ys += _fill(ys[-1], geom.base_width / 2, preset.base_dy, k)
    ys += _graded(ys[-1], geom.subgrade_width / 2, preset.base_dy / k, preset.subgrade_dy,
                  preset.subgrade_grading)
    return np.array(ys), float(a_y)


def _graded(a: float, b: float, h0: float, h: float, ratio: float) -> list[float]:
    """Points after ``a`` up to and including ``b`` [m]: cells growing from ``h0`` by ``ratio``
    until they reach ``h``, then equal cells no longer than ``h`` (ratio 1: :func:`_fill`)."""
    if ratio <= 1.0 or h0 >= h:
        return _fill(a, b, h)
    out, x, step = [], a, h0
    while step < h and x + step < b - 1e-9:
        x += step
        out.append(x)
        step *= ratio
    return out + _fill(x, b, h) if x < b - 1e-9 else out


def subgrade_lines(geom: TrackGeometry, preset: MeshPreset, track_y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x and y lines (y >= 0) [m] of the subgrade's own tensor grid (``preset.subgrade_lateral_step``
    n > 1): the track bed's x lines without the probe zone's refinement; under the base every
    n-th of the track bed's y lines ``track_y`` (from the centre line) and the base edge, beyond
    it the track bed's lines. Each is a track bed line, so the subgrade grid nests in the base's."""
    xs = track_x_lines(geom, dataclasses.replace(preset, probe_refinement=1))
    edge = geom.base_width / 2
    under = track_y[track_y <= edge + 1e-9]
    ys = list(under[::preset.subgrade_lateral_step])
    if ys[-1] < edge - 1e-9:
        ys.append(under[-1])
    ys += [float(y) for y in track_y if y > edge + 1e-9]
    return xs, np.array(ys)


def _mirrored(ys_half: np.ndarray) -> np.ndarray:
    """Lines y >= 0 (from 0) [m] mirrored to the full width: −y_n … −y_1, 0, y_1 … y_n."""
    return np.concatenate([-ys_half[:0:-1], ys_half])


def _tensor_plan(xs: np.ndarray, ys: np.ndarray):
    """Nodes (P, 2) and counter-clockwise quads (Q, 4) of the tensor grid of ``xs`` × ``ys``."""
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    ny = len(ys)
    i, j = np.meshgrid(np.arange(len(xs) - 1), np.arange(ny - 1), indexing="ij")
    i, j = i.ravel(), j.ravel()
    quads = np.stack([i * ny + j, (i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1], axis=1)
    return np.stack([X.ravel(), Y.ravel()], axis=1), quads


def rail_lines(geom: TrackGeometry, preset: MeshPreset):
    """Rail grid lines: x [m] (every fastener and subdivisions) and, relative to the rail centre
    and foot bottom, (y, z) of the foot, web and head boxes [m]."""
    h = geom.fastener_spacing / preset.rail_cells_per_fastener
    keys = [0.0, *np.sort(geom.fastener_x.ravel()), geom.length]
    xs = _lines(keys, h)
    wf, ww, wh = geom.rail_foot_width / 2, geom.rail_web_width / 2, geom.rail_head_width / 2
    hf, hw, hh = geom.rail_foot_height, geom.rail_web_height, geom.rail_head_height
    foot = (np.array([-wf, -ww, 0.0, ww, wf]), np.array([0.0, hf]))
    web = (np.array([-ww, 0.0, ww]), hf + np.linspace(0.0, hw, preset.rail_web_cells + 1))
    head = (np.array([-wh, -ww, 0.0, ww, wh]), np.array([hf + hw, hf + hw + hh]))
    return xs, (foot, web, head)


# -- the joint patch ---------------------------------------------------------------------------
def polygon_area_deficit(angles) -> float:
    """Relative area lost by the polygon inscribed in a circle through nodes at ``angles`` [rad]:
    1 − Σ sin Δθ / Σ Δθ [-]."""
    d = np.diff(np.asarray(angles, dtype=np.float64))
    return float(1.0 - np.sum(np.sin(d)) / np.sum(d))


@dataclass
class JointPatch:
    """The O-grid around one joint for y >= 0 in local coordinates (u = x − x_j, v = y) [m].

    Attributes:
        nodes: plan nodes [m], shape [P, 2]; quads: node indices, shape [Q, 4]; tags: [Q].
        boss_angles: angles of the boss polygon's nodes on its half circle [rad].
        notch_deficit: area [m²] by which the two notch polygons (left and right slab, y >= 0)
            fall short of their circular segments: Σ R²/2 (Δθ − sin Δθ) over their chords.
    """

    nodes: np.ndarray
    quads: np.ndarray
    tags: np.ndarray
    boss_angles: np.ndarray
    notch_deficit: float = 0.0


def joint_patch(geom: TrackGeometry, preset: MeshPreset, top_right, top_left, side_v) -> JointPatch:
    """O-grid of the joint patch (y >= 0).

    Args:
        top_right: u of the tensor nodes on the patch's top edge right of the gap, increasing from
            g/2 to a_r [m]; top_left: the same on the left, decreasing from −g/2 to −a_l.
        side_v: v of the tensor nodes on the patch's side edges, increasing from 0 to a_y [m].
    """
    r, R, g2 = geom.boss_radius, geom.notch_radius, geom.slab_gap / 2
    a_y = side_v[-1]
    pts: list[tuple[float, float]] = []
    quads: list[list[int]] = []
    tags: list[int] = []

    def node(p):
        pts.append((float(p[0]), float(p[1])))
        return len(pts) - 1

    def strip(inner, outer, cells, tag):
        """Quads between two node polylines (lists of points) of equal length, ``cells`` across."""
        rows = []
        for layer in range(cells + 1):
            t = layer / cells
            rows.append([node((1 - t) * np.asarray(a) + t * np.asarray(b)) for a, b in zip(inner, outer)])
        for layer in range(cells):
            lo, hi = rows[layer], rows[layer + 1]
            for i in range(len(inner) - 1):
                quads.append([lo[i], lo[i + 1], hi[i + 1], hi[i]])
                tags.append(tag)
        return rows

    theta_g = math.acos(g2 / R)

    def side(top_u, a):
        """Outer polyline (gap corner -> top edge -> side edge -> v = 0) and its arc on R."""
        outer = [(u, a_y) for u in top_u] + [(a, v) for v in side_v[-2::-1]]
        phi = np.array([math.atan2(v, abs(u)) for u, v in outer])
        theta = theta_g * phi / phi[0]
        arc = [(math.copysign(R * math.cos(t), a), R * math.sin(t)) for t in theta]
        arc[0] = (math.copysign(g2, a), math.sqrt(R * R - g2 * g2))  # the slab corner, exactly
        d = np.abs(np.diff(theta))
        return arc, outer, float(0.5 * R * R * np.sum(d - np.sin(d)))

    arc_r, outer_r, deficit_r = side(top_right, top_right[-1])
    arc_l, outer_l, deficit_l = side(top_left, top_left[-1])
    m_s = preset.notch_radial_cells
    rows_r = strip(arc_r, outer_r, m_s, TAG_SLAB)
    rows_l = strip(arc_l, outer_l, m_s, TAG_SLAB)
    # the gap: one cell between the slab ends, from the notch chord to the patch edge
    for layer in range(m_s):
        a, b = rows_l[layer][0], rows_r[layer][0]
        c, d = rows_r[layer + 1][0], rows_l[layer + 1][0]
        quads.append([a, b, c, d])
        tags.append(TAG_GAP)
    # the ring: notch polygon (angle 0 -> pi) over the boss polygon (uniform angles)
    notch_poly = arc_r[::-1] + arc_l
    n_t = len(notch_poly) - 1
    alpha = np.pi * np.arange(n_t + 1) / n_t
    boss_poly = [(r * math.cos(t), r * math.sin(t)) for t in alpha]
    strip(boss_poly, notch_poly, 1, TAG_RING)
    # the boss: core rectangle n_top x n_side, and an outer ring from its boundary to the circle
    n_side = max(1, round(n_t / 4))
    n_top = n_t - 2 * n_side
    if n_top < 1:
        n_side, n_top = (n_t - 1) // 2, n_t - 2 * ((n_t - 1) // 2)
    rho = preset.boss_core_fraction * r
    U, V = rho * math.cos(alpha[n_side]), rho * math.sin(alpha[n_side])
    core_u = U - 2 * U * np.arange(n_top + 1) / n_top
    core_v = V * np.arange(n_side + 1) / n_side
    core_edge = ([(U, v) for v in core_v] + [(u, V) for u in core_u[1:]] + [(-U, v) for v in core_v[-2::-1]])
    strip(core_edge, boss_poly, preset.boss_radial_cells, TAG_BOSS)
    ids = [[node((u, v)) for v in core_v] for u in core_u]
    for i in range(n_top):
        for j in range(n_side):
            quads.append([ids[i][j], ids[i + 1][j], ids[i + 1][j + 1], ids[i][j + 1]])
            tags.append(TAG_BOSS)
    nodes, q = _merge_plan(np.array(pts), np.array(quads))
    return JointPatch(nodes=nodes, quads=q, tags=np.array(tags, dtype=np.int64), boss_angles=alpha,
                      notch_deficit=deficit_r + deficit_l)


def _merge_plan(nodes: np.ndarray, quads: np.ndarray):
    """Merge coincident plan nodes and orient every quad counter-clockwise (seen from +z)."""
    key = np.round(nodes / PLAN_MERGE_TOL).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inverse = inverse.ravel()
    quads = inverse[quads]
    nodes = nodes[first]
    p = nodes[quads]
    area2 = np.sum(p[:, :, 0] * np.roll(p[:, :, 1], -1, axis=1) - np.roll(p[:, :, 0], -1, axis=1) * p[:, :, 1], axis=1)
    flip = area2 < 0
    quads[flip] = quads[flip][:, ::-1]
    return nodes, quads


def quad_areas(nodes: np.ndarray, quads: np.ndarray) -> np.ndarray:
    """Areas of plan quads [m²] (shoelace), shape [Q]."""
    p = nodes[quads]
    return 0.5 * np.sum(p[:, :, 0] * np.roll(p[:, :, 1], -1, axis=1) - np.roll(p[:, :, 0], -1, axis=1) * p[:, :, 1], axis=1)


# -- the plan mesh and its extrusions ------------------------------------------------------------
@dataclass
class TrackMesh:
    """Everything the builder needs to mesh the track, on the host.

    Attributes:
        plan_nodes [m] (P, 2), plan_quads (Q, 4) counter-clockwise, plan_tags (Q): the plan mesh.
        x_lines, y_lines: the tensor grid lines [m] (y_lines over the modelled width).
        z_levels: part name -> z levels [m] of its extrusion.
        parts: (name, nodes [m] (n, 3), hexes (m, 8)) of the extruded parts, in build order.
        rail_blocks: (rail y [m], [(xs, ys, zs) per box]) for each rail.
        boss_angles: node angles of the boss polygons [rad]; boss_area_deficit: its relative
            area deficit against π r² [-]. notch_deficit: total area by which the notch polygons
            fall short of the circular notches [m²] (the slab's plan area exceeds its closed form
            by this much).
        half: True for the half model (y >= 0).
        subgrade_x_lines, subgrade_y_lines: the subgrade's own tensor grid lines [m] (over the
            modelled width; ``preset.subgrade_lateral_step`` > 1), or None when the subgrade
            stands on the plan mesh.
    """

    geometry: TrackGeometry
    preset: MeshPreset
    half: bool
    ring: str
    plan_nodes: np.ndarray
    plan_quads: np.ndarray
    plan_tags: np.ndarray
    x_lines: np.ndarray
    y_lines: np.ndarray
    patch_extent: tuple
    z_levels: dict
    parts: list = field(default_factory=list)
    rail_blocks: list = field(default_factory=list)
    boss_angles: np.ndarray | None = None
    boss_area_deficit: float = 0.0
    notch_deficit: float = 0.0
    subgrade_x_lines: np.ndarray | None = None
    subgrade_y_lines: np.ndarray | None = None

    @property
    def hex_count(self) -> int:
        """Number of hexahedra (before merging; merging keeps every element)."""
        n = sum(len(h) for _, _, h in self.parts)
        for _, boxes in self.rail_blocks:
            n += sum((len(xs) - 1) * (len(ys) - 1) * (len(zs) - 1) for xs, ys, zs in boxes)
        return n


def _plan_mesh(geom: TrackGeometry, preset: MeshPreset, half: bool, spread: float):
    xs = track_x_lines(geom, preset)
    ys_half, a_y = track_y_lines(geom, preset, spread)
    margin = geom.notch_radius + preset.patch_margin
    pts, quads, tags = [], [], []
    patch_rects = []
    boss_angles = None
    notch_deficit = 0.0
    base_offset = 0
    for xj in geom.joint_x:
        right = xs[(xs > xj) & (xs <= xj + 10 * geom.slab_length)]
        left = xs[(xs < xj)][::-1]
        a_r = right[np.argmax(right - xj >= margin - 1e-12)] - xj
        a_l = xj - left[np.argmax(xj - left >= margin - 1e-12)]
        top_right = right[right <= xj + a_r + 1e-12] - xj
        top_left = left[left >= xj - a_l - 1e-12] - xj
        side_v = ys_half[ys_half <= a_y + 1e-12]
        patch = joint_patch(geom, preset, top_right, top_left, side_v)
        boss_angles = patch.boss_angles
        notch_deficit += patch.notch_deficit * (1 if half else 2)
        copies = [(1.0, patch.nodes)] if half else [(1.0, patch.nodes), (-1.0, patch.nodes)]
        for sign, pn in copies:
            p = pn.copy()
            p[:, 0] += xj
            p[:, 1] *= sign
            pts.append(p)
            quads.append(patch.quads + base_offset)
            tags.append(patch.tags)
            base_offset += len(p)
        patch_rects.append((xj - a_l, xj + a_r))
    ys = ys_half if half else _mirrored(ys_half)
    # tensor cells outside the patches
    grid_nodes, grid_quads = _tensor_plan(xs, ys)
    centre = grid_nodes[grid_quads].mean(axis=1)
    xc, yc = centre[:, 0], centre[:, 1]
    in_patch = np.zeros(xc.shape, dtype=bool)
    for x0, x1 in patch_rects:
        in_patch |= (xc > x0) & (xc < x1) & (np.abs(yc) < a_y)
    on_slab = np.zeros(xc.shape, dtype=bool)
    for x0, x1 in zip(geom.slab_x0, geom.slab_x1):
        on_slab |= (xc > x0) & (xc < x1)
    tag = np.where(np.abs(yc) > geom.base_width / 2, TAG_SUBGRADE,
                   np.where(np.abs(yc) > geom.slab_width / 2, TAG_BASE, np.where(on_slab, TAG_SLAB, TAG_GAP)))
    keep = ~in_patch
    g = grid_quads[keep]
    pts.append(grid_nodes)
    quads.append(g + base_offset)
    tags.append(tag[keep])
    nodes, q = _merge_plan(np.concatenate(pts), np.concatenate(quads))
    return xs, ys, a_y, nodes, q, np.concatenate(tags), boss_angles, notch_deficit


def _levels(z0, thickness, cells):
    return z0 + thickness * np.arange(cells + 1) / cells


def _extrude(plan_nodes, quads, zs):
    """Hexahedra (C3D8 order) standing on ``quads`` between the levels ``zs`` [m]."""
    used, local = np.unique(quads, return_inverse=True)
    local = local.reshape(quads.shape)
    n, nz = len(used), len(zs)
    xy = plan_nodes[used]
    nodes = np.concatenate([np.column_stack([xy, np.full(n, z)]) for z in zs])
    hexes = np.concatenate([np.hstack([local + k * n, local + (k + 1) * n]) for k in range(nz - 1)])
    return nodes, hexes


def build_track_mesh(geom: TrackGeometry | None = None, preset="coarse", *, half: bool = True,
                     fastener_spread: float | None = None, ring: str = "gap") -> TrackMesh:
    """The plan mesh, z levels and parts of the track model (host only, no Warp).

    ``fastener_spread``: lateral offset of the outer fastener nodes from the rail centre [m];
    None: half the rail-foot width; 0: one node pair per fastener.
    """
    geom = geom or TrackGeometry()
    preset = get_preset(preset)
    if ring not in RING_MODES:
        raise ValueError(f"ring = {ring!r} is not one of {RING_MODES}")
    spread = geom.rail_foot_width / 2 if fastener_spread is None else float(fastener_spread)
    if not (0.0 <= spread <= geom.rail_foot_width / 2):
        raise ValueError(f"fastener_spread = {spread} is outside [0, {geom.rail_foot_width / 2}] m")
    xs, ys, a_y, pn, pq, pt, alpha, notch_deficit = _plan_mesh(geom, preset, half, spread)
    p = preset
    zb = geom.z_bottom
    z_body = _levels(zb, geom.body_thickness, p.body_cells_z)
    z_bottom = _levels(z_body[-1], geom.bottom_thickness, p.bottom_cells_z)
    z_surface = _levels(z_bottom[-1], geom.surface_thickness, p.surface_cells_z)
    z_surface[-1] = 0.0
    z_base = _levels(0.0, geom.base_thickness, p.base_cells_z)
    z_ca = _levels(geom.z_base_top, geom.ca_thickness, p.ca_cells_z)
    z_slab = _levels(geom.z_ca_top, geom.slab_thickness, p.slab_cells_z)
    z_ring = np.concatenate([z_ca, z_slab[1:]])
    if ring == "soft" or geom.z_boss_top <= z_slab[-2] + 0.01:
        z_boss = np.concatenate([z_ring[z_ring < geom.z_boss_top - 1e-9], [geom.z_boss_top]])
    else:  # the boss top replaces the slab top level: no sliver layer on the boss
        z_boss = np.concatenate([z_ring[:-1], [geom.z_boss_top]])
    in_base = pt != TAG_SUBGRADE
    sub_x = sub_y = None
    if p.subgrade_lateral_step == 1:  # the subgrade on the track bed's plan: shared nodes
        sub_nodes, sub_quads = pn, pq
    else:  # its own tensor grid; the base's bottom nodes off it are tied (track/model.py)
        sub_x, sub_y = subgrade_lines(geom, p, ys[ys >= 0.0])
        if not half:
            sub_y = _mirrored(sub_y)
        sub_nodes, sub_quads = _tensor_plan(sub_x, sub_y)
    levels = {
        "subgrade_body": (z_body, sub_nodes, sub_quads),
        "subgrade_bottom": (z_bottom, sub_nodes, sub_quads),
        "subgrade_surface": (z_surface, sub_nodes, sub_quads),
        "base": (z_base, pn, pq[in_base]),
        "ca_mortar": (z_ca, pn, pq[pt == TAG_SLAB]),
        "slab": (z_slab, pn, pq[pt == TAG_SLAB]),
        "lug_boss": (z_boss, pn, pq[pt == TAG_BOSS]),
    }
    if ring == "soft":
        levels["resin_ring"] = (z_ring[z_ring <= geom.z_slab_top + 1e-9], pn, pq[pt == TAG_RING])
    mesh = TrackMesh(geometry=geom, preset=preset, half=half, ring=ring, plan_nodes=pn, plan_quads=pq,
                     plan_tags=pt, x_lines=xs, y_lines=ys, patch_extent=(a_y,),
                     z_levels={k: v[0] for k, v in levels.items()}, boss_angles=alpha,
                     boss_area_deficit=polygon_area_deficit(alpha), notch_deficit=notch_deficit,
                     subgrade_x_lines=sub_x, subgrade_y_lines=sub_y)
    for name, (zs, nodes2d, quads) in levels.items():
        nodes, hexes = _extrude(nodes2d, quads, zs)
        mesh.parts.append((name, nodes, hexes))
    rx, boxes = rail_lines(geom, preset)
    rails = [geom.rail_y] if half else [-geom.rail_y, geom.rail_y]
    for y in rails:
        blocks = [(rx, y + by, geom.z_rail_bottom + bz) for by, bz in boxes]
        mesh.rail_blocks.append((y, blocks))
        mesh.z_levels["rail"] = geom.z_rail_bottom + np.unique(np.concatenate([b[1] for b in boxes]))
    return mesh


# -- element size against the shortest wavelength of interest ------------------------------------
@dataclass(frozen=True, kw_only=True)
class MeshCheck:
    """The element-size check of :func:`check_element_size`.

    Attributes:
        frequency_max: highest frequency the model must resolve [Hz] (100: a 1 m irregularity
            wavelength at 350 km/h excites ~97 Hz, NOTES.md).
        elements_per_wavelength: elements required per shear wavelength V_s/f [-] (8, typical for
            linear elements).
        rail_wavelength: shortest irregularity wavelength along the rail [m] (1.0).
        exempt: parts not checked against their own shear wavelength. Default the CA mortar (and
            the resin ring): a 50 mm layer bonded between two concrete layers, whose deformation
            follows the slab and base (it acts as a distributed spring), not waves travelling in it.
        enabled: False skips the check.
    """

    frequency_max: float = 100.0
    elements_per_wavelength: float = 8.0
    rail_wavelength: float = 1.0
    exempt: tuple = ("ca_mortar", "resin_ring")
    enabled: bool = True

    def __post_init__(self):
        for n in ("frequency_max", "elements_per_wavelength", "rail_wavelength"):
            v = getattr(self, n)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"MeshCheck.{n} = {v!r} is outside (0, inf)")


def check_element_size(mesh, materials: dict, check: MeshCheck | None = None, warn: bool = True) -> list[str]:
    """Compare element sizes with the shortest wavelength of interest; warn if too coarse.

    For each part (element set named as a material key in ``materials``) the largest element edge
    h must satisfy h <= V_s / (f_max · n); the rail's element length along x must also satisfy
    Δx <= λ_rail / n. Returns the findings (one line each); with ``warn`` they are issued as one
    :class:`UserWarning`.
    """
    check = check or MeshCheck()
    if not check.enabled:
        return []
    edges = [(0, 1), (1, 2), (2, 3), (3, 0), (4, 5), (5, 6), (6, 7), (7, 4), (0, 4), (1, 5), (2, 6), (3, 7)]
    findings = []
    n = check.elements_per_wavelength
    for name, mat in materials.items():
        if name not in mesh.hex_sets or name in check.exempt:
            continue
        X = mesh.nodes[mesh.hexes[mesh.hex_sets[name]]]
        if len(X) == 0:
            continue
        h = max(float(np.max(np.linalg.norm(X[:, a] - X[:, b], axis=1))) for a, b in edges)
        limit = mat.s_wave_speed / check.frequency_max / n
        if h > limit * (1 + 1e-9):
            findings.append(f"{name}: largest element edge {h:.3g} m > V_s/(f n) = {mat.s_wave_speed:.4g}/"
                            f"({check.frequency_max:g}·{n:g}) = {limit:.3g} m")
        if name == "rail":
            dx = float(np.max(X[:, :, 0].max(axis=1) - X[:, :, 0].min(axis=1)))
            lim = check.rail_wavelength / n
            if dx > lim * (1 + 1e-9):
                findings.append(f"rail: element length {dx:.3g} m > λ/n = {check.rail_wavelength:g}/{n:g} = {lim:.3g} m")
    if findings and warn:
        warnings.warn("mesh too coarse for the wavelengths of interest: " + "; ".join(findings), stacklevel=3)
    return findings
