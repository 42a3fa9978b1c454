"""Small rail models for the vehicle–track verification tests: a rail of hexahedra on discrete
fastener springs to rigid ground (or on a fixed base), with its rail-top contact line.

Two cross-sections:

- ``"chn60"``: the CHN60-equivalent three-box section of NOTES.md (foot 150×17, web 22×126,
  head 73×33 mm, :data:`warptrack.analytic.CHN60_BOXES`), meshed with a few elements per box:
  foot 5×1, web 1×4, head 3×1 (y × z). The parts are tied through shared nodes (the web's
  y = ±11 mm lines run through the foot and the head). The head top has nodes at y = ±11 mm and
  ±36.5 mm, no centre node; the contact lines are the y = ±11 mm lines, each carrying half of a
  centred load.
- ``"block"``: a solid rectangle ``width × height`` with ``ny × nz`` elements (default 2 × 2, a
  centre line on top). A cheap stand-in: its coarse elements allow a ~5× larger explicit time
  step than the box section. Its bending stiffness is that of a 2-layer one-point-element beam
  (layers plus hourglass stiffness), not exactly E·bh³/12: the tests that use it do not compare
  with a beam formula.

x runs along the rail, z up with the rail foot at z = 0, y lateral with the rail centred on
y = 0. The x grid has ``per_bay`` elements per fastener bay, so every fastener sits on a node
plane. Fasteners: at x = ``first_fastener`` + i·pitch, one vertical spring–dashpot to the ground
per rail seat (``pad_stiffness`` [N/m], ``pad_damping`` [N·s/m]) shared over the foot-bottom
nodes of that plane by their tributary widths, plus a lateral spring (``lateral_stiffness``,
same sharing) that only removes the rail's lateral rigid-body modes. There is no longitudinal
pad spring: it would add a rotational restraint of the foot (k·d² per seat, d = 81 mm below the
neutral axis: ~4 % of EIβ² at 35 MN/m) that the Winkler reference does not have. The end planes
are fixed in x (``fix_ends``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .analytic import CHN60_BOXES
from .builder import ModelBuilder
from .coupling import RailTopLine, rail_top_line
from .materials import Material
from .model import Model

FASTENER_PITCH = 0.629
"""Fastener spacing of CRTS I slab track [m] (NOTES.md: 8 pairs per 4962 + 70 mm slab)."""

RAIL_STEEL = Material(name="rail steel", density=7850.0, youngs_modulus=206e9, poisson=0.3)
"""Rail steel as in the brief: E = 206 GPa, ρ = 7850 kg/m³, ν = 0.3."""

CHN60_EI = 206e9 * 3217e-8
"""Bending stiffness of the real CHN60 rail about its horizontal axis [N·m²] (NOTES.md)."""
CHN60_MASS = 60.64
"""Mass per length of CHN60 [kg/m] (NOTES.md)."""
BLOCK_SIZE = (0.2, 0.2, 2, 2)
"""Default stand-in block section: width, height [m], elements across and through the height."""
BLOCK_RAIL_MATERIAL = Material(
    name="stand-in rail", density=CHN60_MASS / (BLOCK_SIZE[0] * BLOCK_SIZE[1]),
    youngs_modulus=CHN60_EI * 12.0 / (BLOCK_SIZE[0] * BLOCK_SIZE[1] ** 3), poisson=0.3)
"""Material that gives the 0.2 × 0.2 m block CHN60's mass per length (ρ = 1516 kg/m³) and,
nominally (E·bh³/12), its bending stiffness (E = 49.7 GPa)."""


@dataclass
class RailTestModel:
    """A rail model and its node lines.

    Attributes:
        model: the finalized model.
        top_lines: rail-top contact line(s) (:class:`~warptrack.coupling.RailTopLine`): one
            centre line for ``"block"``, the y = ±11 mm lines for ``"chn60"``.
        neutral_lines: node lines at (about) the neutral-axis height, for beam deflections.
        fastener_x: fastener positions [m], shape [n].
        x: the x grid [m].
        section: ``"chn60"`` or ``"block"``.
    """

    model: Model
    top_lines: list[RailTopLine]
    neutral_lines: list[RailTopLine]
    fastener_x: np.ndarray
    x: np.ndarray
    section: str


def chn60_section_grids(boxes=CHN60_BOXES):
    """(ys, zs) node grids [m] of the foot, web and head boxes (bottom to top), with the element
    counts of the module docstring; shared lines at the web's faces tie the boxes."""
    (wf, hf), (ww, hw), (wh, hh) = boxes
    z1, z2, z3 = hf, hf + hw, hf + hw + hh
    yw = 0.5 * ww
    foot_y = np.array([-0.5 * wf, -0.5 * (0.5 * wf + yw), -yw, yw, 0.5 * (0.5 * wf + yw), 0.5 * wf])
    return [
        (foot_y, np.array([0.0, z1])),
        (np.array([-yw, yw]), np.linspace(z1, z2, 5)),
        (np.array([-0.5 * wh, -yw, yw, 0.5 * wh]), np.array([z2, z3])),
    ]


def rail_x_grid(bays: int, per_bay: int = 6, pitch: float = FASTENER_PITCH, x0: float = 0.0):
    """x nodes [m]: ``bays`` fastener bays of ``pitch`` with ``per_bay`` elements each."""
    return x0 + pitch / per_bay * np.arange(bays * per_bay + 1)


def _tributary(y: np.ndarray) -> np.ndarray:
    """Tributary widths of sorted positions y (half the gaps to the neighbours), normalised."""
    gaps = np.diff(y)
    w = np.zeros_like(y)
    w[:-1] += 0.5 * gaps
    w[1:] += 0.5 * gaps
    return w / w.sum()


def build_rail(*, bays: int, section: str = "block", per_bay: int = 6,
               pitch: float = FASTENER_PITCH, x0: float = 0.0,
               material: Material | None = None, block=BLOCK_SIZE,
               support: str = "fasteners", pad_stiffness: float = 35e6, pad_damping: float = 0.0,
               lateral_stiffness: float | None = None, first_fastener: float | None = None,
               fix_ends: bool = True, device="cpu") -> RailTestModel:
    """A straight rail from ``x0`` over ``bays`` fastener bays.

    Args:
        section: ``"chn60"`` (three boxes) or ``"block"`` (rectangle ``block`` = (width [m],
            height [m], ny, nz)).
        material: default :data:`RAIL_STEEL` (chn60) or :data:`BLOCK_RAIL_MATERIAL` (block).
        support: ``"fasteners"`` (discrete springs to ground, see the module docstring) or
            ``"fixed"`` (every foot-bottom node fixed: a rigidly supported rail).
        pad_stiffness: vertical stiffness of one rail seat [N/m]; ``pad_damping`` [N·s/m];
            ``lateral_stiffness`` [N/m] (default = ``pad_stiffness``).
        first_fastener: x of the first fastener [m] (default ``x0 + pitch/2``: the rail ends lie
            at mid-bay, fasteners at x0 + (i + ½)·pitch).
    """
    xs = rail_x_grid(bays, per_bay, pitch, x0)
    if material is None:
        material = RAIL_STEEL if section == "chn60" else BLOCK_RAIL_MATERIAL
    b = ModelBuilder()
    mat = b.add_material(material)
    if section == "chn60":
        grids = chn60_section_grids()
        for name, (ys, zs) in zip(("foot", "web", "head"), grids):
            b.add_grid_block(name, xs, ys, zs, mat)
        z_top = grids[2][1][-1]
        top_y = (-grids[1][0][1], grids[1][0][1])
        z_na = grids[1][1][2]  # web node line nearest the 81 mm neutral axis (80 mm)
        neutral_y = top_y
    elif section == "block":
        width, height, ny, nz = block
        ys = np.linspace(-0.5 * width, 0.5 * width, ny + 1)
        zs = np.linspace(0.0, height, nz + 1)
        b.add_grid_block("rail", xs, ys, zs, mat)
        if ny % 2:
            raise ValueError("build_rail: block ny must be even (a centre line on top)")
        z_top, top_y = height, (0.0,)
        z_na = zs[np.argmin(np.abs(zs - 0.5 * height))]
        neutral_y = (0.0,)
    else:
        raise ValueError(f"build_rail: section must be 'chn60' or 'block', got {section!r}")
    mesh = b.mesh
    x, y, z = mesh.nodes.T
    tol = 1e-6
    if fix_ends:
        b.fix(np.flatnonzero((np.abs(x - xs[0]) < tol) | (np.abs(x - xs[-1]) < tol)), dofs=(0,))
    base = np.abs(z) < tol
    if first_fastener is None:
        first_fastener = x0 + 0.5 * pitch
    fx = first_fastener + pitch * np.arange(bays + 1)
    fx = fx[(fx >= xs[0] - tol) & (fx <= xs[-1] + tol)]
    if support == "fixed":
        b.fix(np.flatnonzero(base), dofs=(0, 1, 2))
        fx = np.zeros(0)
    elif support == "fasteners":
        k_lat = pad_stiffness if lateral_stiffness is None else lateral_stiffness
        for xf in fx:
            ids = np.flatnonzero(base & (np.abs(x - xf) < tol))
            if ids.size == 0:
                raise ValueError(f"build_rail: no foot node at the fastener x = {xf} m "
                                 "(pitch must be a multiple of the element length)")
            ids = ids[np.argsort(y[ids])]
            for i, w in zip(ids, _tributary(y[ids])):
                b.add_connector(int(i), -1, stiffness=w * pad_stiffness, damping=w * pad_damping,
                                axis=2)
                b.add_connector(int(i), -1, stiffness=w * k_lat, axis=1)
    else:
        raise ValueError(f"build_rail: support must be 'fasteners' or 'fixed', got {support!r}")
    model = b.finalize(device)
    tops = [rail_top_line(mesh, y=yy, z=z_top) for yy in top_y]
    neutral = [rail_top_line(mesh, y=yy, z=z_na) for yy in neutral_y]
    return RailTestModel(model=model, top_lines=tops, neutral_lines=neutral, fastener_x=fx,
                         x=xs, section=section)
