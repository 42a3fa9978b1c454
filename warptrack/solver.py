"""ExplicitSolver: central-difference dynamics, the stable time step, energies, and a matrix-free
static / quasi-static solve on the same kernels.

``step(state_in, state_out, control, dt)`` only launches kernels: no host synchronisation and no
allocation, so a loop of steps can be captured into a CUDA graph.
"""

from __future__ import annotations

import itertools
import math
import weakref
from concurrent.futures import ThreadPoolExecutor
from concurrent.futures import wait as futures_wait
from dataclasses import dataclass
from functools import partial

import numpy as np
import warp as wp

from . import launch_order
from .kernels import absorbing as k_absorbing
from .kernels import connectors as k_connectors
from .kernels import hex8 as k_hex8
from .kernels import integrate as k_integrate
from .kernels import linalg as k_linalg
from .kernels import springs as k_springs
from .model import Control, Model, State, is_row
from .springs import spring_count, spring_matrix

HOURGLASS_MODES = {
    "stiffness": k_hex8.HOURGLASS_STIFFNESS,
    "viscous": k_hex8.HOURGLASS_VISCOUS,
    "enhanced": k_hex8.HOURGLASS_ENHANCED,
    "none": k_hex8.HOURGLASS_NONE,
}


#: CUDA threads per block of the element-force kernel: 128 measured fastest on an H100 against 256
#: (benchmarks/NOTES.md §9); a speed setting, results do not depend on it.
ELEMENT_BLOCK_DIM = 128

#: Ways the element forces reach the nodes (:attr:`SolverConfig.force_assembly`).
FORCE_ASSEMBLY_MODES = ("gather", "atomic")

#: Allowed :attr:`SolverConfig.streams`.
STREAM_COUNTS = (1, 2, 3, 4)

#: Largest :attr:`SolverConfig.short_spring_entries`: beyond a block's 32 lanes a serial thread
#: can only be slower.
SHORT_SPRING_ENTRIES_MAX = k_springs.SPRING_BLOCK_DIM

#: Largest :attr:`SolverConfig.cpu_threads`.
CPU_THREADS_MAX = 256


@dataclass(frozen=True, kw_only=True)
class SolverConfig:
    """Settings of the explicit solver.

    Attributes:
        hourglass: hourglass control: ``"stiffness"`` (default), ``"viscous"``, ``"enhanced"`` or
            ``"none"`` (only for demonstrating hourglass modes).
        bulk_linear: linear bulk-viscosity coefficient b1 [-] (ABAQUS default 0.06).
        bulk_quadratic: quadratic bulk-viscosity coefficient b2 [-] (ABAQUS default 1.2).
        safety_factor: fraction of the stable time step used by :meth:`ExplicitSolver.stable_dt` [-].
        element_block_dim: CUDA threads per block of the element-force kernel, a multiple of 32 in
            [32, 1024] (default :data:`ELEMENT_BLOCK_DIM`).
        force_assembly: how the element forces reach the nodes: ``"gather"`` (default) writes
            them per element corner and the integrator sums each node's corners in a fixed order,
            so results are bit-identical run to run on every device; ``"atomic"`` adds them to the
            nodal force buffer with atomics, which moves fewer bytes but makes GPU results vary
            in the last float32 bits from run to run (the order of the additions varies). The CPU
            runs serially, so both are reproducible there.
        streams: CUDA streams one step's force kernels run on [-], 1 to 4 (default 4, measured
            fastest on an H100: benchmarks/NOTES.md §33). 1: one after another. 2: the node
            forces (connectors, multi-point springs, absorbing faces, nodal loads, wheel contacts
            and the vehicle's step: small latency-bound kernels) on a second stream, beside the
            element kernels, joined before the integrator. 3: also the second element group
            (elastic and Prony elements are launched as two kernels) on a third stream. 4: also
            the node forces split over two streams, the connectors and springs on one, the
            absorbing faces, nodal loads and extensions on the other. The element kernels write
            their own corners and the node forces add to the nodal buffers with atomics, so the
            results are the same numbers whatever the count, up to the order of those atomic
            additions (which varies run to run on CUDA anyway). Effective only on CUDA with the
            ``"gather"`` assembly (:attr:`ExplicitSolver.streams_used`): the CPU has one stream, and
            atomic assembly adds the element forces to the same nodal buffer as the node forces.
        short_spring_entries: multi-point springs (and the nodes they touch) with at most this
            many entries are evaluated one thread each, the others one 32-lane block each
            (kernels/springs.py) [-], 0 to :data:`SHORT_SPRING_ENTRIES_MAX` (default 8, measured
            faster on an H100: benchmarks/NOTES.md §32); 0: every one on a block. A speed
            setting: on the CPU both kinds sum the entries in the same order and give the same
            bits; on CUDA the block's tree sum rounds differently (float32).
        cpu_threads: host threads one step's force kernels run on, on the CPU device [-], 1 to
            :data:`CPU_THREADS_MAX` (default 1). A Warp CPU launch runs serially on the thread
            that makes it; with N > 1 every element group is cut into N slices of its element
            list, launched from the stepping thread and a pool of N − 1 more beside the node
            forces (the CPU twin of ``streams``), joined, then the integrator in N node ranges.
            The kernels write disjoint outputs (each element its own corners, the node forces the
            nodal buffers, each integrator thread its nodes), so the results are the same bits as
            with 1. Effective only on the CPU with the ``"gather"`` assembly
            (:attr:`ExplicitSolver.cpu_threads_used`); the static solves (the preload) stay on
            one thread.
        programmatic_launch: in a captured step loop on an sm_90+ CUDA device, let each kernel
            start while the one before it finishes (programmatic dependent launch,
            :mod:`warptrack.launch_order`; default True). Every kernel of a step waits for its
            inputs before it reads them, so the numbers are the same; only the launches overlap.
            Applied only to a step that runs on one stream (:attr:`ExplicitSolver.
            programmatic_launch_used`: measured faster there, slower over four streams). No
            effect on the CPU, on older GPUs, or without CUDA graphs.
    """

    hourglass: str = "stiffness"
    bulk_linear: float = 0.06
    bulk_quadratic: float = 1.2
    safety_factor: float = 0.9
    element_block_dim: int = ELEMENT_BLOCK_DIM
    force_assembly: str = "gather"
    streams: int = 4
    short_spring_entries: int = 8
    cpu_threads: int = 1
    programmatic_launch: bool = True

    def __post_init__(self):
        if self.hourglass not in HOURGLASS_MODES:
            raise ValueError(f"hourglass = {self.hourglass!r} is not one of {sorted(HOURGLASS_MODES)}")
        if not (0.0 <= self.bulk_linear <= 1.0):
            raise ValueError(f"bulk_linear = {self.bulk_linear} is outside [0, 1]")
        if not (0.0 <= self.bulk_quadratic <= 5.0):
            raise ValueError(f"bulk_quadratic = {self.bulk_quadratic} is outside [0, 5]")
        if not (0.0 < self.safety_factor <= 1.0):
            raise ValueError(f"safety_factor = {self.safety_factor} is outside (0, 1]")
        b = self.element_block_dim
        if not (isinstance(b, int) and 32 <= b <= 1024 and b % 32 == 0):
            raise ValueError(f"element_block_dim = {b!r} is not a multiple of 32 in [32, 1024]")
        if self.force_assembly not in FORCE_ASSEMBLY_MODES:
            raise ValueError(f"force_assembly = {self.force_assembly!r} is not one of {list(FORCE_ASSEMBLY_MODES)}")
        if not (isinstance(self.streams, int) and self.streams in STREAM_COUNTS):
            raise ValueError(f"streams = {self.streams!r} is not an integer in [{min(STREAM_COUNTS)}, {max(STREAM_COUNTS)}]")
        n = self.short_spring_entries
        if not (isinstance(n, int) and not isinstance(n, bool) and 0 <= n <= SHORT_SPRING_ENTRIES_MAX):
            raise ValueError(f"short_spring_entries = {n!r} is not an integer in [0, {SHORT_SPRING_ENTRIES_MAX}]")
        n = self.cpu_threads
        if not (isinstance(n, int) and not isinstance(n, bool) and 1 <= n <= CPU_THREADS_MAX):
            raise ValueError(f"cpu_threads = {n!r} is not an integer in [1, {CPU_THREADS_MAX}]")
        if not isinstance(self.programmatic_launch, bool):
            raise ValueError(f"programmatic_launch = {self.programmatic_launch!r} is not a bool (true or false)")


# -- host wrappers, one per kernel ------------------------------------------------------------

def stream_plan(streams: int, hex_groups: int) -> tuple[int, bool, int]:
    """How :attr:`SolverConfig.streams` maps onto a CUDA step with ``hex_groups`` element groups:
    (side streams, node forces split over two of them, element groups on side streams). The node
    forces take one side stream (two when ``streams`` >= 4), the element groups the device's
    stream and, while streams are left, one side stream each after the first."""
    if streams <= 1:
        return 0, False, 0
    split = streams >= 4
    node = 2 if split else 1
    extra_groups = max(0, min(streams - node, hex_groups) - 1)
    return node + extra_groups, split, extra_groups


def eval_hex8_forces(model: Model, hourglass_mode: int, hourglass_coeff: wp.array, node_u, node_v,
                     prony_in, dissipation_in, dt, increment_scale, bulk_linear, bulk_quadratic,
                     dynamic, prony_out, energy_out, dissipation_out, stress_out, node_f, hex_force=None,
                     bulk_pressure_in=None, bulk_pressure_out=None, node_u_lo=None,
                     block_dim: int = ELEMENT_BLOCK_DIM, group_streams=None, groups=None,
                     node_kinematics=None):
    """Internal forces of all hexahedra: per corner into ``hex_force`` (8, M) if given (gathered
    by :func:`integrate_nodes`), else subtracted from ``node_f`` [N]. ``bulk_pressure_in/out``
    (State.hex_bulk_pressure) carry the viscous pressure between steps for the dissipation
    account; without them no bulk-viscosity dissipation is booked. ``node_u_lo`` (State.node_u_lo)
    is the displacement's remainder, or None for a plain float32 field. ``group_streams``: a CUDA
    stream per element group (None: the device's current stream for all). ``groups``: the
    element groups [(has Prony terms, element ids, first)] to launch (None: ``model.hex_groups``,
    all of them; a slice of a group's ids computes those elements only; ``first`` ≥ 0: the ids
    are first, first + 1, …, and the kernel numbers them without reading the list).
    ``node_kinematics``: (u, u_lo, v) as the rows of one (3, N) array
    (State.packed_kinematics(), rows equal to ``node_u``, ``node_u_lo``, ``node_v``), read in
    their place with one address computation per corner; None: the three arrays apart."""
    if hex_force is None:
        hex_force = _empty(model, (0, 8), wp.vec3)
    bulk_pressure_in = _empty(model, 0, float) if bulk_pressure_in is None else bulk_pressure_in
    bulk_pressure_out = _empty(model, 0, float) if bulk_pressure_out is None else bulk_pressure_out
    node_u_lo = _empty(model, 0, wp.vec3) if node_u_lo is None else node_u_lo
    if model.hex_count == 0:
        return
    energy = energy_out.shape[0] > 0
    gather, remainder = hex_force.shape[0] > 0, node_u_lo.shape[0] > 0
    packed = node_kinematics is not None
    if packed:  # the kernel reads the rows in place of the arrays: they must be the same memory
        for k, row in enumerate((node_u, node_u_lo if remainder else None, node_v)):
            if row is not None and not is_row(node_kinematics, k, row):
                raise ValueError(f"node_kinematics row {k} is not the array passed for it "
                                 "(pass node_kinematics=None to read the arrays apart)")
    else:
        node_kinematics = _empty(model, (0, 0), wp.vec3)
    for g, (prony, ids, first) in enumerate(model.hex_groups if groups is None else groups):  # elastic, Prony: one kernel each
        wp.launch(
            k_hex8.hex8_force_kernel(prony, int(hourglass_mode), energy, first >= 0, gather=gather,
                                     remainder=remainder, packed=packed),
            dim=ids.shape[0],
            inputs=[
                ids if first < 0 else _empty(model, 0, wp.int32), int(max(first, 0)), model.hex_nodes, model.hex_class, model.hex_prony_offset, model.class_b, model.class_hourglass_x,
                model.class_volume, model.class_length, model.class_material, hourglass_coeff,
                model.class_hourglass_enhanced,
                model.material_lambda, model.material_mu, model.material_density, model.material_wave_speed,
                model.material_prony_start, model.material_prony_count, model.material_relax,
                model.prony_g, model.prony_tau, int(model.prony_stride),
                node_u, node_u_lo, node_v, node_kinematics, prony_in, dissipation_in, bulk_pressure_in,
                float(dt), float(increment_scale), float(bulk_linear), float(bulk_quadratic), int(dynamic),
            ],
            outputs=[prony_out, energy_out, dissipation_out, bulk_pressure_out, stress_out, hex_force, node_f],
            device=model.device,
            block_dim=block_dim,
            stream=None if group_streams is None else group_streams[g],
        )


_EMPTY: dict = {}


def _empty(model: Model, shape, dtype) -> wp.array:
    """A cached empty array of the model's device (an unused optional kernel argument)."""
    key = (model.device.alias, shape, dtype)
    if key not in _EMPTY:
        _EMPTY[key] = wp.zeros(shape, dtype=dtype, device=model.device)
    return _EMPTY[key]


def eval_connector_forces(model: Model, node_u, node_v, energy_in, dt, damping_on, force_out,
                          energy_out, node_f, dv_in=None, dv_out=None):
    """Spring–dashpot forces of all connectors, added to ``node_f`` [N]. ``dv_in/out``
    (State.connector_dv) carry the relative velocity between steps for the dashpot account."""
    if model.connector_count == 0:
        return
    dv_in = _empty(model, 0, wp.vec3) if dv_in is None else dv_in
    dv_out = _empty(model, 0, wp.vec3) if dv_out is None else dv_out
    wp.launch(
        k_connectors.eval_connector_force,
        dim=model.connector_count,
        inputs=[
            model.connector_node_a, model.connector_node_b, model.connector_axis,
            model.connector_stiffness, model.connector_damping,
            node_u, node_v, energy_in, dv_in, float(dt), int(damping_on),
        ],
        outputs=[force_out, energy_out, dv_out, node_f],
        device=model.device,
    )


@dataclass(frozen=True)
class SpringPlan:
    """Which multi-point springs and touched nodes the tiled kernels take (one 32-lane block
    each) and which the one-thread kernels take (:attr:`SolverConfig.short_spring_entries`):
    int32 index arrays on the model's device, built once (:func:`spring_plan`)."""

    tiled_springs: wp.array
    short_springs: wp.array
    tiled_touched: wp.array
    short_touched: wp.array


def spring_plan(model: Model, short_entries: int = 0) -> SpringPlan:
    """The launch plan of the model's springs: those with at most ``short_entries`` entries
    (and the touched nodes with at most that many) one thread each, the rest tiled."""
    sp = model.host["springs"]
    per_spring = np.diff(sp["start"])
    per_node = np.unique(sp["node"], return_counts=True)[1]  # the builder's touched-node order

    def ids(mask):
        return wp.array(np.flatnonzero(mask).astype(np.int32), dtype=wp.int32, device=model.device)

    return SpringPlan(ids(per_spring > short_entries), ids(per_spring <= short_entries),
                      ids(per_node > short_entries), ids(per_node <= short_entries))


def _spring_inputs(model: Model, node_u, node_u_lo, node_v, energy_in, rate_in, dt, damping_on) -> list:
    """The inputs the two spring-force kernels share after their index list."""
    return [
        model.spring_start, model.spring_node, model.spring_coeff, model.spring_coeff_sum,
        model.spring_stiffness, model.spring_damping, node_u,
        _empty(model, 0, wp.vec3) if node_u_lo is None else node_u_lo, node_v, energy_in, rate_in,
        float(dt), int(damping_on),
    ]


def eval_spring_forces(model: Model, spring_ids, node_u, node_v, energy_in, rate_in, dt, damping_on, force_out,
                       energy_out, rate_out, node_u_lo=None):
    """Force of the multi-point springs ``spring_ids`` (int32) into ``force_out`` [N or N·m]
    (State.spring_force), one ``SPRING_BLOCK_DIM``-lane block each (kernels/springs.py);
    ``rate_in/out`` (State.spring_rate) carry ḋ between steps for the dashpot account;
    ``node_u_lo`` the displacement's float32 remainder (State.node_u_lo) or None."""
    if spring_ids.shape[0] == 0:
        return
    wp.launch_tiled(k_springs.eval_spring_force, dim=[spring_ids.shape[0]], block_dim=k_springs.SPRING_BLOCK_DIM,
                    inputs=[spring_ids, *_spring_inputs(model, node_u, node_u_lo, node_v, energy_in, rate_in, dt,
                                                        damping_on)],
                    outputs=[force_out, energy_out, rate_out], device=model.device)


def eval_short_spring_forces(model: Model, spring_ids, node_u, node_v, energy_in, rate_in, dt, damping_on,
                             force_out, energy_out, rate_out, node_u_lo=None):
    """As :func:`eval_spring_forces`, one thread per spring (springs of few entries)."""
    if spring_ids.shape[0] == 0:
        return
    wp.launch(k_springs.eval_short_spring_force, dim=spring_ids.shape[0], block_dim=k_springs.SPRING_BLOCK_DIM,
              inputs=[spring_ids, *_spring_inputs(model, node_u, node_u_lo, node_v, energy_in, rate_in, dt,
                                                  damping_on)],
              outputs=[force_out, energy_out, rate_out], device=model.device)


def _touched_inputs(model: Model, spring_force) -> list:
    """The inputs the two scatter kernels share after their index list."""
    return [model.spring_touched_node, model.spring_touched_start, model.spring_touched_entry,
            model.spring_entry_row, model.spring_coeff, spring_force]


def scatter_spring_forces(model: Model, touched_ids, spring_force, node_f):
    """The springs' nodal forces −Σ F_s g_e on the touched nodes ``touched_ids`` (int32), added
    to ``node_f`` [N], one block per node."""
    if touched_ids.shape[0] == 0:
        return
    wp.launch_tiled(k_springs.scatter_spring_force, dim=[touched_ids.shape[0]], block_dim=k_springs.SPRING_BLOCK_DIM,
                    inputs=[touched_ids, *_touched_inputs(model, spring_force)], outputs=[node_f], device=model.device)


def scatter_short_spring_forces(model: Model, touched_ids, spring_force, node_f):
    """As :func:`scatter_spring_forces`, one thread per touched node (nodes of few entries)."""
    if touched_ids.shape[0] == 0:
        return
    wp.launch(k_springs.scatter_short_spring_force, dim=touched_ids.shape[0], block_dim=k_springs.SPRING_BLOCK_DIM,
              inputs=[touched_ids, *_touched_inputs(model, spring_force)], outputs=[node_f], device=model.device)


def eval_absorbing_forces(model: Model, node_u, node_v, energy_in, dt, damping_on, energy_out, node_f,
                          damper_in=None, damper_out=None):
    """Absorbing-boundary tractions of all faces, added to ``node_f`` [N]. ``damper_in/out``
    (State.face_damper) carry the corner dashpot forces between steps for the account."""
    if model.face_count == 0:
        return
    damper_in = _empty(model, 0, wp.vec3) if damper_in is None else damper_in
    damper_out = _empty(model, 0, wp.vec3) if damper_out is None else damper_out
    wp.launch(
        k_absorbing.eval_absorbing_force,
        dim=model.face_count,
        inputs=[
            model.face_nodes, model.face_normal, model.face_area, model.face_impedance,
            model.face_spring, model.node_u_ref, node_u, node_v, energy_in, damper_in, float(dt),
            int(damping_on),
        ],
        outputs=[energy_out, damper_out, node_f],
        device=model.device,
    )


def apply_nodal_loads(model: Model, time, node_f_ext):
    """External nodal loads × amplitude at ``time`` [s], added to ``node_f_ext`` [N]."""
    if model.load_count == 0:
        return
    wp.launch(
        k_integrate.apply_nodal_loads,
        dim=model.load_count,
        inputs=[
            model.load_node, model.load_force, model.load_amplitude, model.amplitude_start,
            model.amplitude_count, model.amplitude_time, model.amplitude_value, time,
        ],
        outputs=[node_f_ext],
        device=model.device,
    )


def integrate_nodes(model: Model, state_in: State, node_f, node_f_ext, control: Control, dt,
                    state_out: State, hex_force_corners, nodes: tuple[int, int] | None = None,
                    buffers_used: tuple[bool, bool] = (True, True)):
    """Central-difference update of all nodes and of the time, gathering the element forces from
    ``hex_force_corners`` (flat, 8M); clears ``node_f`` and ``node_f_ext`` for the next step.
    ``nodes``: (first, end) of the nodes to update (None: all; the time advances with node 0).
    The model's incidence layout picks the kernel variant
    (:func:`kernels.integrate.integrate_nodes_kernel`): the padded one (``node_hex_slots``)
    skips a buffer that ``buffers_used`` (:meth:`ExplicitSolver.force_buffers_used`) marks
    unused; the CSR one reads both (benchmarks/NOTES.md §34)."""
    first, end = (0, model.node_count) if nodes is None else nodes
    if model.node_hex_slots.shape[0] > 0:  # the padded variant skips a buffer marked unused
        empty = _empty(model, 0, wp.vec3)
        node_f, node_f_ext = (node_f if buffers_used[0] else empty), (node_f_ext if buffers_used[1] else empty)
    wp.launch(
        k_integrate.integrate_nodes_kernel(model.node_hex_slots.shape[0]),
        dim=end - first,
        inputs=[
            model.node_mass, model.node_free, model.node_free_code, model.node_f_const, model.node_hex_slots,
            model.node_hex_start, model.node_hex_slot, hex_force_corners,
            state_in.node_u, state_in.node_u_lo, state_in.node_v, state_in.node_work, state_in.time,
            wp.vec3(*control.gravity), float(control.mass_damping), float(dt), int(first), node_f, node_f_ext,
        ],
        outputs=[state_out.node_u, state_out.node_u_lo, state_out.node_v, state_out.node_work, state_out.time],
        device=model.device,
    )


def advance_time(model: Model, state_in: State, dt, state_out: State):
    """t_{n+1} = t_n + Δt on the device."""
    wp.launch(k_integrate.advance_time, dim=1, inputs=[state_in.time, float(dt)],
              outputs=[state_out.time], device=model.device)


def element_stable_dt(model: Model) -> float:
    """2/ω_max over all elements [s]: the exact largest eigenvalue of M_e⁻¹K_e of each distinct
    element (geometry, material and hourglass stiffness rounded to 6 digits; structured meshes have
    only a few), with K_e = V BᵀCB + k_hg Σ_α γ_α γ_αᵀ ⊗ I and M_e the element's lumped-mass shares."""
    geo = model.geometry
    mats = model.materials
    mat_of = model.mesh.hex_material
    lam = np.array([x.lame_lambda for x in mats])[mat_of]
    mu = np.array([x.shear_modulus for x in mats])[mat_of]
    rho = np.array([x.density for x in mats])[mat_of]
    k_hg = model.host["hex_hourglass_stiffness"]
    scale = geo.volume ** (1.0 / 3.0)
    feats = np.concatenate(
        [(geo.b * scale[:, None, None]).reshape(len(scale), -1), (geo.shares / geo.volume[:, None]),
         geo.gamma.reshape(len(scale), -1), mat_of[:, None], (k_hg / (scale * (lam + 2 * mu)))[:, None]],
        axis=1,
    )
    key = np.round(feats, 6)
    _, idx, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    omega2 = np.empty(len(idx))
    for j, e in enumerate(idx):
        b = geo.b[e]  # [8, 3]
        B = np.zeros((6, 24))
        for a in range(8):
            bx, by, bz = b[a]
            B[:, 3 * a:3 * a + 3] = [[bx, 0, 0], [0, by, 0], [0, 0, bz], [0, bz, by], [bz, 0, bx], [by, bx, 0]]
        C = np.zeros((6, 6))
        C[:3, :3] = lam[e]
        C[np.arange(3), np.arange(3)] += 2 * mu[e]
        C[np.arange(3, 6), np.arange(3, 6)] = mu[e]
        K = geo.volume[e] * B.T @ C @ B
        G = geo.gamma[e]  # [4, 8]
        K += k_hg[e] * np.kron(G.T @ G, np.eye(3))
        minv = 1.0 / np.sqrt(np.repeat(rho[e] * geo.shares[e], 3))
        omega2[j] = np.linalg.eigvalsh(minv[:, None] * K * minv[None, :]).max()
    # scale back the elements that share a key but differ in size: ω ∝ 1/size at equal shape
    inv = inv.ravel()
    omega = np.sqrt(omega2[inv]) * scale[idx][inv] / scale
    return float(2.0 / omega.max())


CG_REFINEMENTS = 4
"""Most refinement rounds of a CG static solve (:meth:`ExplicitSolver.solve_static`): each solves
for the correction of the float64 displacement from its true residual."""


def cg_graph_option(cg, capture: bool) -> dict:
    """The keyword that asks ``warp.optim.linear.cg`` to capture its iterations in a CUDA graph:
    ``use_graph`` from Warp 1.20 (``use_cuda_graph`` is deprecated there and goes in 1.24),
    ``use_cuda_graph`` before it (Warp 1.19, the GPU machines' wheel)."""
    import inspect

    name = "use_graph" if "use_graph" in inspect.signature(cg).parameters else "use_cuda_graph"
    return {name: capture}


def cg_iteration_cap(node_count: int, maxiter: int | None = None) -> int:
    """The iteration cap of a static CG solve: ``maxiter`` if given, else 20 per node, at most
    50,000 (the same for the device CG and the host CG, Jacobi or AMG, of
    :func:`~warptrack.coupling.host_static_solve`); a preload solve that stops there is refused
    (:func:`~warptrack.scenario.check_preload_solve`)."""
    return maxiter or min(20 * node_count, 50_000)


def static_solve_residual(report: dict) -> float:
    """The residual [N] a static solve's ``report`` is judged by against its ``tolerance``: a
    refined CG's own (``cg_residual``, :meth:`ExplicitSolver.solve_static`: the true residual of
    the float32 force evaluation after it may sit above the tolerance), else ``residual``."""
    return float(report.get("cg_residual", report["residual"]))


def refine_displacement(u, set_displacement, true_residual, correction, atol: float):
    """Mixed-precision iterative refinement of a fully relaxed static solution ``u`` [m] (float64,
    [N, 3]): the rule of :meth:`ExplicitSolver._refine_cg`, shared by the host AMG CG.

    ``set_displacement(u)`` writes u into the state (float32 + remainder), ``true_residual()``
    evaluates that state's residual [N] with the step's kernels, ``correction(r) -> (du,
    iterations)`` solves for a correction to :data:`CG_REFINEMENT_TOL` of ``r``. At most
    :data:`CG_REFINEMENTS` rounds, until the residual is within ``atol`` [N]; a round that does not
    halve it ends the refinement (the float32 force evaluation's rounding is then the floor), one
    that made it larger is taken back, and a non-finite residual (a singular model) ends it and
    is reported. Leaves the state at the returned u; returns (u, residual norm [N], rounds,
    iterations of the corrections)."""
    rounds, last, iters = 0, math.inf, 0
    while True:
        set_displacement(u)
        r = true_residual()
        resid = float(np.linalg.norm(r))
        if not math.isfinite(resid):  # e.g. a singular model: reported, not refined
            break
        if resid > last:  # the last correction made it worse: take it back
            u, resid = u_prev, last
            rounds -= 1
            set_displacement(u)
            break
        if resid <= atol or rounds >= CG_REFINEMENTS or resid > 0.5 * last:
            break
        last, u_prev = resid, u
        du, it = correction(r)
        iters += int(it)
        u = u + du
        rounds += 1
    return u, resid, rounds, iters


CG_REFINEMENT_TOL = 1e-3
"""Relative tolerance of each refinement round's CG: it only has to shrink a residual that is
already small; three orders per round reach the outer tolerance in one or two rounds."""

DIRECT_MAX_DOFS = 300_000
"""Largest model (3 × nodes) that :meth:`ExplicitSolver.solve_static` factorises directly on a CPU
device with ``method="auto"``. Measured with SuperLU (COLAMD) on a 24 GB workstation: the paper
preset's half model (219k DOFs) factorises in about 2 minutes; the fine preset on 11 slabs (465k
DOFs) ran out of memory. Larger models use matrix-free CG."""


def auto_static_method(model: Model, dt: float = math.inf) -> str:
    """What ``solve_static(method="auto")`` uses for the time increment ``dt`` [s]: on CPU devices
    "direct" up to :data:`DIRECT_MAX_DOFS`, above it "amg" for the fully relaxed solve (dt = inf)
    and "cg" for a finite increment; "cg" on GPUs."""
    if not model.device.is_cpu:
        return "cg"
    if 3 * model.node_count <= DIRECT_MAX_DOFS:
        return "direct"
    return "amg" if math.isinf(dt) else "cg"


def dashpot_rates(model: Model) -> np.ndarray:
    """Gershgorin bound of the damping rate λ of every node DOF [1/s], shape [N, 3]: the largest
    eigenvalue of M⁻¹C for the connectors' and absorbing faces' dashpots does not exceed
    max λ_i, λ_i = Σ_d c_d (1/m_i + 1/√(m_i m_j)) over the dashpots d on DOF i (m_j the mass of
    the dashpot's other node [kg]; grounded dashpots and faces: c_d/m_i); a multi-point spring's
    dashpot adds c_s |g_si|/√m_i Σ_j |g_sj|/√m_j. Fixed DOFs get 0."""
    mass = model.host["node_mass"]
    lam = np.zeros((model.node_count, 3))
    con = model.host["connectors"]
    if len(con):
        a = con[:, 0].astype(int)
        b = con[:, 1].astype(int)
        c = con[:, 3]
        axes = np.asarray(model.host["connector_axis"], dtype=int)
        mask = np.where(axes[:, None] >= 0, np.eye(3)[np.maximum(axes, 0)], 1.0)  # [C, 3]
        grounded = b < 0
        mb = mass[np.maximum(b, 0)]
        cross = np.where(grounded, 0.0, 1.0 / np.sqrt(mass[a] * mb))
        np.add.at(lam, a, (c * (1.0 / mass[a] + cross))[:, None] * mask)
        nb = ~grounded
        np.add.at(lam, b[nb], (c[nb] * (1.0 / mb[nb] + cross[nb]))[:, None] * mask[nb])
    springs = model.host["springs"]
    if spring_count(springs):
        # C = Gᵀ diag(c) G; row i of M^-1/2 C M^-1/2 is bounded by Σ_s c_s |g_si|/√m_i Σ_j |g_sj|/√m_j
        G = abs(spring_matrix(springs, model.node_count))
        inv_sqrt_m = np.repeat(1.0 / np.sqrt(mass), 3)
        h = G @ inv_sqrt_m
        lam += ((G.T @ (springs["damping"] * h)) * inv_sqrt_m).reshape(-1, 3)
    fn = model.host["face_nodes"]
    if len(fn):
        c_face = 0.25 * model.host["face_area"] * model.host["face_impedance"].max(axis=1)
        np.add.at(lam, fn, (c_face[:, None] / mass[fn])[:, :, None] * np.ones(3))
    return lam * model.host["node_free"]


class ExplicitSolver:
    """Explicit central-difference solver over a :class:`Model`."""

    def __init__(self, model: Model, config: SolverConfig | None = None):
        self.model = model
        self.config = config or SolverConfig()
        self.hourglass_mode = HOURGLASS_MODES[self.config.hourglass]
        d = model.device
        N = model.node_count
        # scratch, allocated once
        self.node_f = wp.zeros(N, dtype=wp.vec3, device=d)
        self.node_f_ext = wp.zeros(N, dtype=wp.vec3, device=d)
        # unused optional kernel arguments: one cache, filled here, never inside a graph capture
        _empty(model, (0, 8), wp.vec3)
        _empty(model, (0, 0), wp.vec3)
        _empty(model, 0, wp.vec3)
        _empty(model, 0, wp.int32)
        _empty(model, 0, float)
        if self.config.force_assembly == "gather":
            self.hex_force = wp.zeros((8, model.hex_count), dtype=wp.vec3, device=d)  # corner-major
            self._hex_force_flat = self.hex_force.flatten()
        else:  # atomics into node_f: no corner buffer
            self.hex_force = None
            self._hex_force_flat = _empty(model, 0, wp.vec3)
        self._empty_vec2 = _empty(model, 0, wp.vec2)
        self._empty_vec3d = _empty(model, 0, wp.vec3d)
        self._empty_vec2d = _empty(model, 0, wp.vec2d)
        self._empty_vec6 = _empty(model, 0, k_hex8.vec6)
        self._empty_vec3 = _empty(model, 0, wp.vec3)
        self._empty_float = _empty(model, 0, float)
        self._spring_force = wp.zeros(model.spring_count, dtype=float, device=d)  # static solves' scratch
        self.spring_plan = spring_plan(model, self.config.short_spring_entries)
        self._zero_prony = wp.zeros(model.prony_history_count, dtype=k_hex8.vec6, device=d)
        self._scratch_prony = wp.zeros(model.prony_history_count, dtype=k_hex8.vec6, device=d)
        self._zero_nodes = wp.zeros(N, dtype=wp.vec3, device=d)
        self._static = None
        # concurrent streams of the step (SolverConfig.streams), created here, never in a capture:
        # side streams and the fork/join events that order them against the device's stream.
        # Node forces on _side_streams[0] (and the boundary/extension part on the last one with
        # 4 streams), element groups on the device's stream and _side_streams[1 : 1 + extra]
        self._side_streams, self._split_node_forces, self._group_side_streams = [], False, []
        self._deferred_pending = False  # a deferred extension advance not yet joined (step)
        if d.is_cuda and self.config.force_assembly == "gather":
            n_side, self._split_node_forces, extra_groups = stream_plan(self.config.streams, len(model.hex_groups))
            self._side_streams = [wp.Stream(d) for _ in range(n_side)]
            self._group_side_streams = self._side_streams[1:1 + extra_groups]
            self._fork_events = [wp.Event(d) for _ in range(n_side)]
            self._join_events = [wp.Event(d) for _ in range(n_side)]
            self._deferred_event = wp.Event(d)  # the integrator done, for a deferred extension advance
            self._deferred_join_event = wp.Event(d)  # that advance done (join_deferred)
        # host threads of a CPU step (SolverConfig.cpu_threads): the pool and the element groups
        # cut into slices (views of the groups' id arrays), made here, once
        self._cpu_pool, self._cpu_slices, self._cpu_node_slices, self._cpu_warm = None, [], [], set()
        n = self.config.cpu_threads
        if d.is_cpu and self.config.force_assembly == "gather" and n > 1 and model.hex_count > 0:
            def cuts(count):
                c = np.linspace(0, count, n + 1).round().astype(int)
                return [(int(a), int(b)) for a, b in zip(c[:-1], c[1:]) if b > a]
            for prony, ids, first in model.hex_groups:
                self._cpu_slices += [[(prony, ids[a:b], first + a if first >= 0 else -1)]
                                     for a, b in cuts(ids.shape[0])]
            self._cpu_node_slices = cuts(N)
            self._cpu_pool = ThreadPoolExecutor(max_workers=n - 1, thread_name_prefix="warptrack-step")
            weakref.finalize(self, self._cpu_pool.shutdown, wait=False)

    @property
    def streams_used(self) -> int:
        """CUDA streams made for a step (1 on the CPU and with atomic assembly; see
        :attr:`SolverConfig.streams`). A step forks only the side streams that get work
        (:meth:`_side_streams_used`), so a model without node forces and with one element group
        runs on the device's stream alone whatever this says."""
        return 1 + len(self._side_streams)

    @property
    def cpu_threads_used(self) -> int:
        """Host threads one step's force kernels run on (1 on CUDA and with atomic assembly; see
        :attr:`SolverConfig.cpu_threads`)."""
        return 1 if self._cpu_pool is None else self.config.cpu_threads

    @property
    def programmatic_launch_used(self) -> bool:
        """Whether a captured step loop gets programmatic kernel edges:
        :attr:`SolverConfig.programmatic_launch`, on a device that has them, for a step whose
        kernels all run on the device's stream (no side stream gets work). Measured on an H200
        (benchmarks/NOTES.md §37, code of 527d254): the 93k block's step gained (16.6 → 14.5 µs;
        its kernels ran on the device's stream, though that code still forked and joined two
        empty side streams), the paper case's step over four busy streams lost (6.95 → 7.19 s),
        so a step over several streams keeps plain edges. Decided from the model's counts at the
        call, like :meth:`force_buffers_used`."""
        return (self.config.programmatic_launch and launch_order.supported(self.model.device)
                and not self._side_streams_used())

    def prepare_graph(self, graph) -> dict:
        """Apply :func:`warptrack.launch_order.make_programmatic` to a just-captured step loop
        when :attr:`programmatic_launch_used`; returns its counts ({} when not applied)."""
        if not self.programmatic_launch_used:
            return {}
        return launch_order.make_programmatic(graph, self.model.device)

    # -- time step ---------------------------------------------------------------------------
    def hourglass_coefficients(self, dynamic: bool = True) -> wp.array:
        """Per-class hourglass stiffness [N/m] or damping [N·s/m] for the active mode."""
        if self.config.hourglass == "viscous" and dynamic:
            return self.model.class_hourglass_damping
        return self.model.class_hourglass_stiffness

    def stable_dt(self) -> float:
        """Stable time step [s] × safety factor.

        Elements: Δt = (2/ω_max)(sqrt(1 + ξ²) − ξ), ξ = b1 (linear bulk viscosity), where ω_max is
        the largest natural frequency of any single element with its own share of the lumped mass
        (instantaneous moduli, hourglass stiffness included). By Irons' theorem the assembled
        mesh's highest frequency does not exceed it, so the bound is rigorous; for a free cube at
        ν = 0.3 it is 0.735 L/c_d (the one-point element's breathing mode), tighter than the 1-D
        estimate L/c_d. Connectors: Δt = 2/ω with ω² = k (1/m_a + 1/m_b); a multi-point spring
        d = Σ g_e·u: ω² = k Σ_e |g_e|²/m_e (the exact frequency of the spring on its nodes' masses,
        which for a two-node connector is the line before). Dashpots (connectors, springs and
        absorbing faces), whose force lags by half a step: Δt = 2/λ_max(M⁻¹C), bounded per DOF by
        Gershgorin's theorem, λ ≤ Σ_d c_d (1/m_i + 1/√(m_i m_j)) over the dashpots d acting on node
        i's DOF (m_j the other node's mass; a grounded dashpot or an absorbing face has no second
        term). An axis-aligned connector acts on its own axis only; a connector along all three
        axes and an absorbing face (its larger impedance) count on every axis.
        """
        m = self.model
        dt = element_stable_dt(m) * (math.sqrt(1 + self.config.bulk_linear ** 2) - self.config.bulk_linear)
        mass = m.host["node_mass"]
        con = m.host["connectors"]
        if len(con):
            a = con[:, 0].astype(int)
            b = con[:, 1].astype(int)
            inv_m = 1.0 / mass[a] + np.where(b >= 0, 1.0 / mass[np.maximum(b, 0)], 0.0)
            omega = np.sqrt(con[:, 2] * inv_m)
            if np.any(omega > 0):
                dt = min(dt, float(2.0 / omega.max()))
        if spring_count(m.host["springs"]):
            G = spring_matrix(m.host["springs"], m.node_count)
            omega = np.sqrt(m.host["springs"]["stiffness"] * (G.multiply(G) @ np.repeat(1.0 / mass, 3)))
            if np.any(omega > 0):
                dt = min(dt, float(2.0 / omega.max()))
        lam = dashpot_rates(m)
        if np.any(lam > 0):
            dt = min(dt, float(2.0 / lam.max()))
        for ext in m.extensions.values():
            if hasattr(ext, "stable_dt"):
                dt = min(dt, ext.stable_dt(m))
        return self.config.safety_factor * dt

    def eval_internal_forces(self, state_in: State, state_out: State, dt: float, node_f: wp.array,
                             hex_force: wp.array | None = None, group_streams=None, groups=None) -> None:
        """Element forces only (the first stage of :meth:`step`): subtracted from ``node_f`` [N],
        or written per corner into ``hex_force``; element energies, stresses and Prony histories go
        to ``state_out``. ``group_streams``, ``groups``: see :func:`eval_hex8_forces`."""
        cfg = self.config
        eval_hex8_forces(
            self.model, self.hourglass_mode, self.hourglass_coefficients(True), state_in.node_u,
            state_in.node_v, state_in.hex_prony, state_in.hex_dissipation, dt, dt,
            cfg.bulk_linear, cfg.bulk_quadratic, 1, state_out.hex_prony, state_out.hex_energy,
            state_out.hex_dissipation, state_out.hex_stress, node_f, hex_force,
            state_in.hex_bulk_pressure, state_out.hex_bulk_pressure, state_in.node_u_lo,
            block_dim=cfg.element_block_dim, group_streams=group_streams, groups=groups,
            node_kinematics=state_in.packed_kinematics(),
        )

    def eval_springs(self, node_u, node_v, energy_in, rate_in, dt, damping_on, force_out, energy_out, rate_out,
                     node_f, node_u_lo=None) -> None:
        """The multi-point springs' forces into ``force_out`` [N or N·m] and their nodal forces
        added to ``node_f`` [N], by the solver's launch plan (:attr:`spring_plan`: the long
        springs and nodes one block each, the short ones one thread each). Arguments as
        :func:`eval_spring_forces`."""
        model, plan = self.model, self.spring_plan  # each launch is skipped when its list is empty
        eval_spring_forces(model, plan.tiled_springs, node_u, node_v, energy_in, rate_in, dt, damping_on,
                           force_out, energy_out, rate_out, node_u_lo)
        eval_short_spring_forces(model, plan.short_springs, node_u, node_v, energy_in, rate_in, dt, damping_on,
                                 force_out, energy_out, rate_out, node_u_lo)
        scatter_spring_forces(model, plan.tiled_touched, force_out, node_f)
        scatter_short_spring_forces(model, plan.short_touched, force_out, node_f)

    def eval_node_forces(self, state_in: State, state_out: State, control: Control, dt: float) -> None:
        """The forces other than the elements' (the second stage of :meth:`step`): connectors,
        multi-point springs and absorbing faces into ``node_f``, nodal loads and the extensions'
        forces (wheel contacts) into ``node_f_ext`` [N]; their state to ``state_out``. Each
        extension's ``advance_with_forces`` (the vehicle's step, which needs only its contact
        forces) follows its forces here, beside the element kernels; its ``advance`` (what needs
        the track's new velocities) runs after the integrator. The two halves
        (:meth:`eval_coupling_forces`, :meth:`eval_boundary_forces`) add to the buffers with
        atomics, so they may run on two streams (``streams = 4``)."""
        self.eval_coupling_forces(state_in, state_out, dt)
        self.eval_boundary_forces(state_in, state_out, control, dt)

    def eval_coupling_forces(self, state_in: State, state_out: State, dt: float) -> None:
        """First half of :meth:`eval_node_forces`: connectors and multi-point springs."""
        model = self.model
        eval_connector_forces(model, state_in.node_u, state_in.node_v, state_in.connector_energy, dt, 1,
                              state_out.connector_force, state_out.connector_energy, self.node_f,
                              state_in.connector_dv, state_out.connector_dv)
        self.eval_springs(state_in.node_u, state_in.node_v, state_in.spring_energy, state_in.spring_rate, dt, 1,
                          state_out.spring_force, state_out.spring_energy, state_out.spring_rate, self.node_f,
                          state_in.node_u_lo)

    def eval_boundary_forces(self, state_in: State, state_out: State, control: Control, dt: float) -> None:
        """Second half of :meth:`eval_node_forces`: absorbing faces, nodal loads, the extensions'
        forces and their ``advance_with_forces``."""
        model = self.model
        eval_absorbing_forces(model, state_in.node_u, state_in.node_v, state_in.face_energy, dt, 1,
                              state_out.face_energy, self.node_f, state_in.face_damper, state_out.face_damper)
        apply_nodal_loads(model, state_in.time, self.node_f_ext)
        for ext in model.extensions.values():
            ext.eval_forces(model, state_in, control, dt, self.node_f, self.node_f_ext)
            advance_with_forces = getattr(ext, "advance_with_forces", None)  # optional in an extension
            if advance_with_forces is not None:
                advance_with_forces(model, state_in, state_out, control, dt)

    # -- one explicit step -------------------------------------------------------------------
    def step(self, state_in: State, state_out: State, control: Control, dt: float,
             defer_extensions: bool = False) -> None:
        """Advance from t_n to t_{n+1} = t_n + dt (kernel launches only). The force buffers start
        at zero (the previous step's integration cleared them). On CUDA the element kernels and
        the node forces run side by side (:attr:`SolverConfig.streams`).

        ``defer_extensions``: on CUDA with side streams, the extensions' ``advance`` (the
        vehicle's energy account, which needs the new track velocities) is left on the stream of
        the extensions' forces after the integrator, instead of on the device's stream, so that it
        runs beside the next step's element kernels; the next step's join waits for it. The next
        call must then be another ``step`` on ``state_out`` (it writes the buffers that account
        reads only after its own join) or :meth:`join_deferred`. A chunk of steps defers every
        step but its last (:class:`warptrack.runner.ChunkRunner`), so that each chunk ends
        joined. The same kernels on the same inputs: the same numbers. Ignored on the CPU (one
        stream)."""
        model = self.model
        energy = state_out.hex_energy.shape[0] > 0  # which element kernels this step launches
        if self._cpu_pool is not None and energy in self._cpu_warm:
            self._cpu_step(state_in, state_out, control, dt)
        else:
            if not self._side_streams:  # one after another (also a CPU pool's first step: it loads the kernels)
                self.eval_internal_forces(state_in, state_out, dt, self.node_f, self.hex_force)
                self.eval_node_forces(state_in, state_out, control, dt)
            else:  # side streams fork from the device's stream and join it before the integrator
                main = wp.get_stream(model.device)
                used = self._side_streams_used()
                for k in used:
                    self._side_streams[k].wait_stream(main, event=self._fork_events[k])

                def on(k):  # side stream k if it was forked, else the device's stream
                    return wp.ScopedStream(self._side_streams[k] if k in used else main, sync_enter=False)

                if self._split_node_forces:
                    with on(0):
                        self.eval_coupling_forces(state_in, state_out, dt)
                    with on(len(self._side_streams) - 1):  # the extension stream
                        self.eval_boundary_forces(state_in, state_out, control, dt)
                else:
                    with on(0):
                        self.eval_node_forces(state_in, state_out, control, dt)
                groups = [main] + self._group_side_streams
                self.eval_internal_forces(state_in, state_out, dt, self.node_f, self.hex_force,
                                          group_streams=[groups[g % len(groups)] for g in range(len(model.hex_groups))])
                for k in used:
                    main.wait_stream(self._side_streams[k], event=self._join_events[k])
                self._deferred_pending = False  # the join waited for it
            integrate_nodes(model, state_in, self.node_f, self.node_f_ext, control, dt, state_out,
                            self._hex_force_flat, buffers_used=self.force_buffers_used())
            if self._cpu_pool is not None:
                self._cpu_warm.add(energy)
        if defer_extensions and self._side_streams and model.extensions:  # (their stream is in use)
            side = self._extension_stream()
            side.wait_stream(wp.get_stream(model.device), event=self._deferred_event)  # after the integrator
            with wp.ScopedStream(side, sync_enter=False):
                for ext in model.extensions.values():
                    ext.advance(model, state_in, state_out, control, dt)
            self._deferred_pending = True
        else:
            for ext in model.extensions.values():
                ext.advance(model, state_in, state_out, control, dt)

    def force_buffers_used(self) -> tuple[bool, bool]:
        """Whether anything in the model adds to (``node_f``, ``node_f_ext``): the padded-layout
        integrator neither reads nor clears a buffer marked unused (24 B per node;
        benchmarks/NOTES.md §34). ``node_f`` takes the connectors, multi-point springs,
        absorbing faces, extensions and atomic element assembly; ``node_f_ext`` the nodal loads
        and the extensions. Decided at each call from the model's counts (host only, no sync), so
        an extension added after the solver was made is seen."""
        m = self.model
        internal = (m.connector_count or m.spring_count or m.face_count or m.extensions
                    or self.config.force_assembly != "gather")
        return bool(internal), bool(m.load_count or m.extensions)

    def _side_streams_used(self) -> list[int]:
        """Indices of the side streams that get work in this step: the element groups' always;
        the node-force streams only when the model has forces of their kind (connectors and
        springs; absorbing faces, nodal loads and extensions), else those forces' (empty) launches
        stay on the device's stream. A stream forked and joined without work would carry the
        capture's dependencies on from step to step, and a captured loop of n steps would get
        O(n²) redundant graph edges (5,149 for 100 steps of the bench block, benchmarks/NOTES.md
        §37). Decided at each step from the model's counts, like :meth:`force_buffers_used`."""
        if not self._side_streams:
            return []
        m = self.model
        coupling = bool(m.connector_count or m.spring_count)
        boundary = bool(m.face_count or m.load_count or m.extensions)
        n = len(self._side_streams)
        groups = range(1, 1 + len(self._group_side_streams))
        if self._split_node_forces:
            node = ([0] if coupling else []) + ([n - 1] if boundary else [])
        else:
            node = [0] if (coupling or boundary) else []
        return sorted(set(node) | set(groups))

    def _extension_stream(self):
        """The side stream of the extensions' forces (and of a deferred extension advance)."""
        return self._side_streams[-1] if self._split_node_forces else self._side_streams[0]

    def join_deferred(self) -> None:
        """Make the device's stream wait for a deferred extension advance (``step(...,
        defer_extensions=True)`` not yet followed by a step): call before reading the vehicle's
        state or energies by any other route, or before ending a graph capture. A no-op when none
        is pending. :meth:`energies` calls it."""
        if self._deferred_pending:
            wp.get_stream(self.model.device).wait_stream(self._extension_stream(), event=self._deferred_join_event)
            self._deferred_pending = False

    def _cpu_step(self, state_in: State, state_out: State, control: Control, dt: float) -> None:
        """A CPU step's force stages and integrator on N host threads (:attr:`SolverConfig.cpu_threads`):
        the node forces and every slice of the element groups, then the integrator's node ranges,
        each stage shared out by :meth:`_cpu_share` and joined before the next."""
        self._cpu_share([partial(self.eval_node_forces, state_in, state_out, control, dt)]
                        + [partial(self.eval_internal_forces, state_in, state_out, dt, self.node_f, self.hex_force,
                                   None, groups) for groups in self._cpu_slices])
        self._cpu_share([partial(integrate_nodes, self.model, state_in, self.node_f, self.node_f_ext, control, dt,
                                 state_out, self._hex_force_flat, nodes, self.force_buffers_used())
                         for nodes in self._cpu_node_slices])

    def _cpu_share(self, tasks: list) -> None:
        """Run ``tasks`` on the calling thread and the pool's N − 1 threads, each taking the next
        task not yet taken (in list order; the step lists its longest, the node forces, first)
        until none is left; returns when all have ended. The first error is raised once every
        thread has stopped (a Ctrl-C or a failing launch leaves no kernel running behind it)."""
        order = itertools.count()  # next() on it is atomic under the GIL

        def drain():
            for i in order:
                if i >= len(tasks):
                    return
                tasks[i]()

        helpers = [self._cpu_pool.submit(drain) for _ in range(self.config.cpu_threads - 1)]
        try:
            drain()
        finally:
            futures_wait(helpers)
        for helper in helpers:
            helper.result()  # re-raises a helper's error

    # -- energies ----------------------------------------------------------------------------
    def energies(self, state: State) -> dict[str, float]:
        """Energy account of a state written by :meth:`step` (host sync) [J].

        Keys: kinetic, strain (elements and springs, stored), hourglass (stored + viscous
        dissipation), dissipated_bulk_viscosity, dissipated_prony, dissipated_dashpots,
        dissipated_absorbing, dissipated_mass_damping, external_work, balance
        (= kinetic + strain + hourglass + dissipated − external_work; 0 for a perfect integration).
        """
        if not state.track_energy:
            raise ValueError("energies: the state was created with track_energy=False")
        self.join_deferred()
        he = state.hex_energy.numpy().astype(np.float64)
        hd = state.hex_dissipation.numpy()
        nw = state.node_work.numpy()
        ce = state.connector_energy.numpy().reshape(-1, 2)
        fe = state.face_energy.numpy().reshape(-1, 2)
        se = state.spring_energy.numpy().reshape(-1, 2)
        out = {
            "kinetic": float(nw[:, 2].sum()) if nw.size else 0.0,
            "strain": float(he[:, 0].sum() + ce[:, 0].sum() + se[:, 0].sum() + fe[:, 0].sum()),
            "hourglass": float(he[:, 1].sum() + hd[:, 2].sum()),
            "dissipated_bulk_viscosity": float(hd[:, 0].sum()),
            "dissipated_prony": float(hd[:, 1].sum()),
            "dissipated_dashpots": float(ce[:, 1].sum() + se[:, 1].sum()),
            "dissipated_absorbing": float(fe[:, 1].sum()),
            "dissipated_mass_damping": float(nw[:, 1].sum()) if nw.size else 0.0,
            "external_work": float(nw[:, 0].sum()) if nw.size else 0.0,
        }
        for ext in self.model.extensions.values():
            if hasattr(ext, "energies"):
                for k, v in ext.energies(state).items():
                    out[k] = out.get(k, 0.0) + v
        dissipated = sum(v for k, v in out.items() if k.startswith("dissipated_"))
        out["balance"] = out["kinetic"] + out["strain"] + out["hourglass"] + dissipated - out["external_work"]
        return out

    # -- static / quasi-static ---------------------------------------------------------------
    def static_forces(self, u, du, prony_in, prony_out, out, dt: float = math.inf, u_lo=None) -> None:
        """The static operator's forces at displacement ``u`` [m] (+ remainder ``u_lo``, as the
        explicit step reads it), added to ``out`` [N]: elements (stiffness hourglass form for the
        viscous one, Prony recursion over the increment ``du`` and ``dt`` [s]), connector and
        multi-point springs and absorbing-face springs; no dashpots, no bulk viscosity."""
        model = self.model
        hg_mode = k_hex8.HOURGLASS_STIFFNESS if self.config.hourglass == "viscous" else self.hourglass_mode
        eval_hex8_forces(model, hg_mode, self.hourglass_coefficients(False), u, du, prony_in, self._empty_vec3d,
                         dt, 1.0, 0.0, 0.0, 0, prony_out, self._empty_vec2, self._empty_vec3d,
                         self._empty_vec6, out, node_u_lo=u_lo)
        eval_connector_forces(model, u, du, self._empty_vec2d, 0.0, 0, self._empty_vec3, self._empty_vec2d, out)
        self.eval_springs(u, du, self._empty_vec2d, self._empty_float, 0.0, 0, self._spring_force, self._empty_vec2d,
                          self._empty_float, out, u_lo)
        eval_absorbing_forces(model, u, du, self._empty_vec2d, 0.0, 0, self._empty_vec2d, out)

    def solve_static(self, state_in: State, state_out: State, control: Control, dt: float = math.inf,
                     tol: float = 1e-7, maxiter: int | None = None, method: str = "auto") -> dict:
        """Equilibrium at t_{n+1} = t_n + dt by matrix-free, Jacobi-preconditioned CG.

        ``dt`` [s] is the time increment of the viscoelastic (Prony) recursion: over it the strain
        varies linearly, so the step is implicit in time and unconditionally stable; ``dt = inf``
        gives the fully relaxed (long-term) equilibrium and leaves no Prony history. The system is
        linear (small strain), so one CG solve per increment is exact to ``tol`` (relative residual);
        at ``dt = inf`` the CG solution is then refined in mixed precision (:meth:`_refine_cg`).
        ``method``: ``"cg"`` (matrix-free on the device), ``"direct"`` (the same operator assembled
        on the host, :mod:`warptrack.static`, sparse LU: exact, for models up to a few 10⁵ DOFs;
        the factorisation is cached per Δt), ``"amg"`` (dt = inf only: the CG's vector algebra on
        the host in float64 with the smoothed-aggregation preconditioner of :meth:`amg_hierarchy`,
        :func:`warptrack.coupling.host_static_solve`; Warp's CG is slow on CPU devices, its dot
        products ~30 ms a call) or ``"auto"`` (:func:`auto_static_method`: on CPU devices direct up
        to :data:`DIRECT_MAX_DOFS`, AMG above it at dt = inf; CG otherwise). Velocities are zero in
        ``state_out``. Returns {iterations, residual, tolerance, method}.
        """
        import warp.optim.linear as wpl

        dt = float(dt)
        if method == "auto":
            method = auto_static_method(self.model, dt)
        if method not in ("cg", "direct", "amg"):
            raise ValueError(f"solve_static: method = {method!r} is not 'auto', 'cg', 'direct' or 'amg'")
        if method == "amg":
            if not math.isinf(dt):
                raise ValueError(f"solve_static: method = 'amg' solves the fully relaxed state only (dt = inf), "
                                 f"got dt = {dt:g} s; use 'cg' or 'direct'")
            from .coupling import host_static_solve

            return host_static_solve(self, state_in, state_out, control, tol=tol,
                                     maxiter=cg_iteration_cap(self.model.node_count, maxiter),
                                     preconditioner="amg", refine=True)
        model = self.model
        d = model.device
        N = model.node_count
        if self._static is None:
            self._static = dict(
                rhs=wp.zeros(N, dtype=wp.vec3, device=d),
                du=wp.zeros(N, dtype=wp.vec3, device=d),
                Ax=wp.zeros(N, dtype=wp.vec3, device=d),
            )
        s = self._static

        def internal(u, du, prony_in, prony_out, out, u_lo=None):
            self.static_forces(u, du, prony_in, prony_out, out, dt, u_lo)

        def matvec(x, y, z, alpha, beta):
            s["Ax"].zero_()
            internal(x, x, self._zero_prony, self._scratch_prony, s["Ax"])
            wp.launch(k_linalg.combine_operator, dim=N, inputs=[model.node_free, s["Ax"], y, float(alpha), float(beta)],
                      outputs=[z], device=d)

        # right-hand side: residual of the current state at the new time
        advance_time(model, state_in, 0.0 if math.isinf(dt) else dt, state_out)
        s["rhs"].zero_()
        # at u_in = float32 part + remainder: the solution is added to that (direct, refined CG)
        internal(state_in.node_u, self._zero_nodes, state_in.hex_prony, self._scratch_prony, s["rhs"],
                 u_lo=state_in.node_u_lo)
        self.node_f_ext.zero_()
        apply_nodal_loads(model, state_out.time, self.node_f_ext)
        wp.launch(k_linalg.add_external_forces, dim=N,
                  inputs=[model.node_mass, model.node_free, model.node_f_const, self.node_f_ext,
                          wp.vec3(*control.gravity)],
                  outputs=[s["rhs"]], device=d)
        refinements = None
        if method == "direct":
            x = self._direct_solve(s["rhs"].numpy().astype(np.float64).ravel(), dt).reshape(-1, 3)
            s["du"].assign(x)
            state_out.set_displacement(state_in.displacement() + x)  # float64 solution kept exact
            iters, resid, atol = 1, 0.0, 0.0
        else:
            iters, resid, atol = self._cg_solve(wpl, matvec, s, N, tol, maxiter)
            cg_resid = resid
            if math.isinf(dt):
                iters, resid, refinements = self._refine_cg(wpl, matvec, s, N, state_in, state_out, tol,
                                                            maxiter, iters)
            else:
                wp.launch(k_linalg.add_increment, dim=N, inputs=[state_in.node_u, state_in.node_u_lo, s["du"]],
                          outputs=[state_out.node_u, state_out.node_u_lo], device=d)
        # new state: u + du, Prony history updated over the increment
        state_out.node_v.zero_()
        if model.prony_history_count:
            s["Ax"].zero_()
            internal(state_out.node_u, s["du"], state_in.hex_prony, state_out.hex_prony, s["Ax"])
        self.node_f_ext.zero_()  # the explicit step expects cleared force buffers
        out = {"iterations": int(iters), "residual": float(resid), "tolerance": float(atol), "method": method}
        if refinements is not None:
            # "residual" is then the true residual of the float64 solution (the float32 force
            # evaluation's rounding bounds it from below, often above the tolerance); the CG's
            # own (recurrence) residual of the first solve, which met the tolerance, is "cg_residual"
            out["refinements"] = refinements
            out["cg_residual"] = float(cg_resid)
        return out

    def _internal_force_host(self, s, u, u_lo=None) -> np.ndarray:
        """Σ of the internal forces at displacement ``u`` (+ remainder ``u_lo`` if given, as the
        explicit step reads it), at rest, fully relaxed [N] (host copy, float64)."""
        s["Ax"].zero_()
        self.static_forces(u, self._zero_nodes, self._zero_prony, self._scratch_prony, s["Ax"], math.inf, u_lo)
        return s["Ax"].numpy().astype(np.float64)

    def _refine_cg(self, wpl, matvec, s, N, state_in, state_out, tol, maxiter, iters):
        """Mixed-precision iterative refinement of a fully relaxed (dt = inf) CG solve.

        The float32 CG's solution carries rounding noise of ~1e-7 of u, and the stiff, light rail
        cells turn that noise into nodal forces of the order of their own weight: released, such
        an "equilibrium" rings (1.1 g of CA mortar acceleration in the coarse full-width case
        against 0.39 g after the exact solve; benchmarks/NOTES.md §11). So u is kept in float64
        (float32 + remainder, as the explicit step reads it); the true residual is evaluated
        from it with the step's kernels, and the correction solved again by CG (to
        :data:`CG_REFINEMENT_TOL` of that residual), at most :data:`CG_REFINEMENTS` times, until
        the true residual is within ``tol`` of the right-hand side. Writes ``state_out.node_u``
        and ``node_u_lo``, leaves the total increment in ``s["du"]``; returns (CG iterations in
        all, true residual norm [N], refinement rounds; a non-finite residual, as a singular model
        gives, ends it and is reported as such). A round that does not halve the residual
        ends the refinement (the float32 force evaluation's own rounding is then the floor), and
        one that made it larger is taken back."""
        free = self.model.host["node_free"]
        rhs = s["rhs"].numpy().astype(np.float64)
        b_norm = float(np.linalg.norm(rhs))
        f_ext = rhs - self._internal_force_host(s, state_in.node_u, state_in.node_u_lo)
        u_in = state_in.displacement()

        def true_residual():
            return (f_ext + self._internal_force_host(s, state_out.node_u, state_out.node_u_lo)) * free

        def correction(r):
            s["rhs"].assign(r.astype(np.float32))
            it, _, _ = self._cg_solve(wpl, matvec, s, N, CG_REFINEMENT_TOL, maxiter)
            return s["du"].numpy().astype(np.float64), it

        u64, resid, rounds, more = refine_displacement(u_in + s["du"].numpy().astype(np.float64),
                                                       state_out.set_displacement, true_residual, correction,
                                                       tol * b_norm)
        s["du"].assign((u64 - u_in).astype(np.float32))
        return iters + more, resid, rounds

    def _free_stiffness(self, dt: float):
        """The host-assembled stiffness (:mod:`warptrack.static`) of the step dt [s] restricted to
        the free DOFs, and those DOFs' ids (3·node + axis). The viscous hourglass mode resists no
        static load, so its static stiffness is the stiffness mode's."""
        from .static import assemble_stiffness

        hg = "stiffness" if self.config.hourglass == "viscous" else self.config.hourglass
        K = assemble_stiffness(self.model, hg, dt)
        free = np.flatnonzero(self.model.host["node_free"].ravel() > 0)
        return K[free][:, free], free

    def _direct_solve(self, rhs: np.ndarray, dt: float) -> np.ndarray:
        from scipy.sparse.linalg import splu

        key = (dt, self.config.hourglass)
        cache = getattr(self, "_lu_cache", None)
        if cache is None or cache[0] != key:
            K, free = self._free_stiffness(dt)
            lu = splu(K.tocsc(), permc_spec="COLAMD")
            self._lu_cache = cache = (key, free, lu)
        _, free, lu = cache
        x = np.zeros_like(rhs)
        x[free] = lu.solve(rhs[free])
        return x

    def _cg_solve(self, wpl, matvec, s, N, tol, maxiter):
        d = self.model.device
        diag = self._jacobi_inverse()
        A = wpl.LinearOperator(shape=(N, N), dtype=wp.vec3, device=d, matvec=matvec)
        Minv = wpl.LinearOperator(
            shape=(N, N), dtype=wp.vec3, device=d,
            matvec=lambda x, y, z, alpha, beta: wp.launch(
                k_linalg.scale_combine, dim=N, inputs=[diag, x, y, float(alpha), float(beta)], outputs=[z], device=d
            ),
        )
        s["du"].zero_()
        return wpl.cg(A, s["rhs"], s["du"], tol=tol, maxiter=cg_iteration_cap(N, maxiter), M=Minv,
                      check_every=25, **cg_graph_option(wpl.cg, d.is_cuda))

    def amg_hierarchy(self):
        """The smoothed-aggregation hierarchy (:mod:`warptrack.amg`) of the fully relaxed
        (dt = inf) stiffness on the free DOFs, and those DOFs' ids (3·node + axis); built on the
        first call from :meth:`_free_stiffness` (as the direct solve), then cached."""
        key = self.config.hourglass
        cache = getattr(self, "_amg_cache", None)
        if cache is None or cache[0] != key:
            from .amg import build_hierarchy

            K, dofs = self._free_stiffness(math.inf)
            hierarchy = build_hierarchy(K, self.model.mesh.nodes, dofs)
            self._amg_cache = cache = (key, hierarchy, dofs)
        return cache[1], cache[2]

    def _jacobi_inverse(self) -> wp.array:
        """Inverse diagonal of the instantaneous stiffness (Jacobi preconditioner), cached."""
        if getattr(self, "_diag_inv", None) is not None:
            return self._diag_inv
        m = self.model
        geo = m.geometry
        mats = m.materials
        mat_of = m.mesh.hex_material
        lam = np.array([x.lame_lambda for x in mats])[mat_of]
        mu = np.array([x.shear_modulus for x in mats])[mat_of]
        b2 = geo.b ** 2  # [M, 8, 3]
        V = geo.volume[:, None, None]
        diag_e = V * ((lam + mu)[:, None, None] * b2 + mu[:, None, None] * b2.sum(axis=2, keepdims=True))
        if self.config.hourglass == "enhanced":
            diag_e += m.host["hex_hourglass_enhanced_diagonal"]
        else:
            k_hg = m.host["hex_hourglass_stiffness"]
            diag_e += (k_hg[:, None] * (geo.gamma ** 2).sum(axis=1))[:, :, None]
        diag = np.zeros((m.node_count, 3))
        np.add.at(diag, m.mesh.hexes, diag_e)
        con = m.host["connectors"]
        axis = m.host["connector_axis"]
        for (a, b, k, _), ax in zip(con, axis):
            mask = np.eye(3)[ax] if ax >= 0 else np.ones(3)
            diag[int(a)] += k * mask
            if b >= 0:
                diag[int(b)] += k * mask
        if spring_count(m.host["springs"]):
            G = spring_matrix(m.host["springs"], m.node_count)
            diag += (G.multiply(G).T @ m.host["springs"]["stiffness"]).reshape(-1, 3)
        fn = m.host["face_nodes"]
        if len(fn):
            ks = 0.25 * m.host["face_area"][:, None] * m.host["face_spring"].max(axis=1)[:, None]
            np.add.at(diag, fn, np.repeat(ks, 4, axis=1)[:, :, None] * np.ones(3))
        inv = np.where(diag > 0, 1.0 / np.maximum(diag, 1e-300), 0.0) * m.host["node_free"]
        self._diag_inv = wp.array(inv, dtype=wp.vec3, device=m.device)
        return self._diag_inv
