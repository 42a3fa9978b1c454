"""Linear spring–dashpot connectors between two nodes, or a node and the ground.

A connector acts along one global axis (0, 1, 2) or along all three (axis −1):

    F = k (u_b − u_a − δ0) + c (v_b − v_a)     (ground: u_b = v_b = 0)

and pulls node a by +F, node b by −F [N]. ``connector_node_b`` = −1 ties node a to the ground.
"""

import warp as wp

from .launch_order import inputs_ready

wp.set_module_options({"enable_backward": False})


@wp.func
def axis_mask(axis: int) -> wp.vec3:
    if axis == 0:
        return wp.vec3(1.0, 0.0, 0.0)
    if axis == 1:
        return wp.vec3(0.0, 1.0, 0.0)
    if axis == 2:
        return wp.vec3(0.0, 0.0, 1.0)
    return wp.vec3(1.0, 1.0, 1.0)


@wp.kernel
def eval_connector_force(
    # Model:
    connector_node_a: wp.array(dtype=wp.int32),
    connector_node_b: wp.array(dtype=wp.int32),
    connector_axis: wp.array(dtype=wp.int32),
    connector_stiffness: wp.array(dtype=float),
    connector_damping: wp.array(dtype=float),
    # State in:
    node_u: wp.array(dtype=wp.vec3),
    node_v: wp.array(dtype=wp.vec3),
    connector_energy_in: wp.array(dtype=wp.vec2d),
    connector_dv_in: wp.array(dtype=wp.vec3),
    # Step scalars:
    dt: float,
    damping_on: int,
    # State out:
    connector_force_out: wp.array(dtype=wp.vec3),
    connector_energy_out: wp.array(dtype=wp.vec2d),
    connector_dv_out: wp.array(dtype=wp.vec3),
    node_f: wp.array(dtype=wp.vec3),
):
    """Connector force [N] (b relative to a, tension positive) into ``connector_force_out``;
    ``connector_energy`` = (stored spring energy at u_n, accumulated dashpot dissipation) [J].
    The dashpot force of step n, c·Δv_{n−1/2}, works on Δv_n = (Δv_{n−1/2} + Δv_{n+1/2})/2 (as
    the integrator counts work): half is booked now, half at the next step from the relative
    velocity kept in ``connector_dv``."""
    inputs_ready()  # programmatic launch: nothing is read before this
    k = wp.tid()
    a = connector_node_a[k]
    b = connector_node_b[k]
    mask = axis_mask(connector_axis[k])
    du = -node_u[a]
    dv = -node_v[a]
    if b >= 0:
        du += node_u[b]
        dv += node_v[b]
    du = wp.cw_mul(du, mask)
    dv = wp.cw_mul(dv, mask)
    c = connector_damping[k] * float(damping_on)
    fk = connector_stiffness[k] * du
    f = fk + c * dv
    wp.atomic_add(node_f, a, f)
    if b >= 0:
        wp.atomic_sub(node_f, b, f)
    if connector_force_out.shape[0] > 0:
        connector_force_out[k] = f
    if connector_energy_out.shape[0] > 0:
        d = connector_energy_in[k][1] + wp.float64(0.5 * c * wp.dot(dv + connector_dv_in[k], dv) * dt)
        connector_dv_out[k] = dv
        connector_energy_out[k] = wp.vec2d(wp.float64(0.5 * wp.dot(fk, du)), d)
