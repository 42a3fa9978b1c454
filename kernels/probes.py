"""Probe recording on the device: one row of a history buffer per call, no host round trip.

The row index lives in a device counter (``record_count``), so a captured graph of steps and
records replays correctly; rows past the buffer's end are dropped (the host sizes the buffer).
"""

import warp as wp

from .hex8 import vec6
from .launch_order import inputs_ready

wp.set_module_options({"enable_backward": False})


@wp.kernel
def record_probes(
    # Model:
    probe_node: wp.array(dtype=wp.int32),
    probe_node_dof: wp.array(dtype=wp.int32),
    probe_hex_start: wp.array(dtype=wp.int32),
    probe_hex: wp.array(dtype=wp.int32),
    probe_hex_weight: wp.array(dtype=wp.float64),
    probe_hex_component: wp.array(dtype=wp.int32),
    probe_connector: wp.array(dtype=wp.int32),
    probe_spring: wp.array(dtype=wp.int32),
    # State in:
    time: wp.array(dtype=wp.float64),
    node_u: wp.array(dtype=wp.vec3),
    node_v: wp.array(dtype=wp.vec3),
    hex_stress: wp.array(dtype=vec6),
    connector_force: wp.array(dtype=wp.vec3),
    spring_force: wp.array(dtype=float),
    extra: wp.array(dtype=wp.float64),
    record_count: wp.array(dtype=wp.int32),
    # State out:
    history: wp.array2d(dtype=wp.float64),
):
    """One column per thread (launch with dim = the number of columns written: those below, the
    ``extra`` values included; :class:`warptrack.runner.Recorder` passes none): time,
    node displacements (dof), node velocities (dof), element stress components, connector forces
    (z), multi-point spring forces, then the ``extra`` values (vehicle quantities). The columns are
    independent loads, so they run side by side rather than as one thread's chain.

    Stress probe k is the weighted sum Σ w σ_e[component k] over its elements
    ``probe_hex[probe_hex_start[k]:probe_hex_start[k + 1]]`` (one element of weight 1: that
    element's value; several: e.g. a recovered point value), summed in float64 in that order."""
    inputs_ready()  # programmatic launch: nothing is read before this
    c = wp.tid()
    row = record_count[0]
    if row >= history.shape[0]:
        return
    n_node = probe_node.shape[0]
    n_stress = probe_hex_component.shape[0]
    n_con = probe_connector.shape[0]
    k = c - 1  # index within the column's group, shifted below
    value = wp.float64(0.0)
    if c == 0:
        value = time[0]
    elif k < n_node:
        value = wp.float64(node_u[probe_node[k]][probe_node_dof[k]])
    elif k < 2 * n_node:
        k = k - n_node
        value = wp.float64(node_v[probe_node[k]][probe_node_dof[k]])
    elif k < 2 * n_node + n_stress:
        k = k - 2 * n_node
        for j in range(probe_hex_start[k], probe_hex_start[k + 1]):
            value += probe_hex_weight[j] * wp.float64(hex_stress[probe_hex[j]][probe_hex_component[k]])
    elif k < 2 * n_node + n_stress + n_con:
        value = wp.float64(connector_force[probe_connector[k - 2 * n_node - n_stress]][2])
    elif k < 2 * n_node + n_stress + n_con + probe_spring.shape[0]:
        value = wp.float64(spring_force[probe_spring[k - 2 * n_node - n_stress - n_con]])
    else:
        e = k - 2 * n_node - n_stress - n_con - probe_spring.shape[0]
        if e >= extra.shape[0]:
            return
        value = extra[e]
    history[row, c] = value


@wp.kernel
def advance_counter(record_count: wp.array(dtype=wp.int32)):
    inputs_ready()  # programmatic launch: nothing is read before this
    record_count[0] = record_count[0] + 1


@wp.kernel
def check_finite(node_u: wp.array(dtype=wp.vec3), bad_node: wp.array(dtype=wp.int32)):
    """Store the index of a node with a non-finite displacement (any one) in ``bad_node[0]``."""
    inputs_ready()  # programmatic launch: nothing is read before this
    i = wp.tid()
    u = node_u[i]
    if not (wp.isfinite(u[0]) and wp.isfinite(u[1]) and wp.isfinite(u[2])):
        bad_node[0] = i


@wp.kernel
def record_values(
    # State in:
    values: wp.array(dtype=wp.float64),
    column: int,
    record_count: wp.array(dtype=wp.int32),
    # State out:
    history: wp.array2d(dtype=wp.float64),
):
    """Copy ``values`` into the current row of ``history`` from ``column`` on (one thread each)."""
    inputs_ready()  # programmatic launch: nothing is read before this
    k = wp.tid()
    row = record_count[0]
    if row < history.shape[0]:
        history[row, column + k] = values[k]


@wp.kernel
def update_envelope(
    # Model:
    envelope_hex: wp.array(dtype=wp.int32),
    # State in:
    hex_stress: wp.array(dtype=vec6),
    record_count: wp.array(dtype=wp.int32),
    # State out:
    envelope_ref: wp.array(dtype=float),
    envelope: wp.array(dtype=float),
):
    """Running maximum of the compressive change −(σ_zz − σ_zz,ref) per element [Pa]; the first
    record sets the reference (the preloaded state)."""
    inputs_ready()  # programmatic launch: nothing is read before this
    k = wp.tid()
    s = hex_stress[envelope_hex[k]][2]
    if record_count[0] == 0:
        envelope_ref[k] = s
        envelope[k] = 0.0
    else:
        envelope[k] = wp.max(envelope[k], -(s - envelope_ref[k]))
