"""Multi-point springs: a spring–dashpot on a linear combination of nodal displacements.

Spring s measures one generalised relative displacement

    d_s = Σ_e g_e · u_{n_e}     over its entries e = spring_start[s] … spring_start[s+1]−1

(g_e [-] or [1/m] a vec3 per entry; a fastener's vertical row, for example, has the slab
footprint's weights on +z and the rail foot's on −z, and its roll row the linear pressure
distributions that carry a moment). Its force and energy:

    F_s = k_s d_s + c_s ḋ_s     [N or N·m],    E_s = ½ k_s d_s²     [J]

and each entry's node receives −F_s g_e (the work-conjugate distribution). The force is written
per spring by :func:`eval_spring_force` and gathered per node, in a fixed order, by
:func:`scatter_spring_force`, so the result does not depend on thread scheduling.
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.kernel
def eval_spring_force(
    # Model:
    spring_start: wp.array(dtype=wp.int32),
    spring_node: wp.array(dtype=wp.int32),
    spring_coeff: wp.array(dtype=wp.vec3),
    spring_stiffness: wp.array(dtype=float),
    spring_damping: wp.array(dtype=float),
    # State in:
    node_u: wp.array(dtype=wp.vec3),
    node_v: wp.array(dtype=wp.vec3),
    spring_energy_in: wp.array(dtype=wp.vec2d),
    spring_rate_in: wp.array(dtype=float),
    # Step scalars:
    dt: float,
    damping_on: int,
    # State out:
    spring_force_out: wp.array(dtype=float),
    spring_energy_out: wp.array(dtype=wp.vec2d),
    spring_rate_out: wp.array(dtype=float),
):
    """Force F_s [N or N·m] of one spring into ``spring_force_out``; ``spring_energy`` = (stored
    energy at u_n, accumulated dashpot dissipation) [J]. The dashpot force c ḋ_{n−1/2} works on
    Δd_n = (ḋ_{n−1/2} + ḋ_{n+1/2}) Δt / 2, so half is booked now and half at the next step from the
    rate kept in ``spring_rate`` (as for the two-node connectors)."""
    s = wp.tid()
    d = float(0.0)
    r = float(0.0)
    for e in range(spring_start[s], spring_start[s + 1]):
        g = spring_coeff[e]
        n = spring_node[e]
        d += wp.dot(g, node_u[n])
        r += wp.dot(g, node_v[n])
    c = spring_damping[s] * float(damping_on)
    fk = spring_stiffness[s] * d
    spring_force_out[s] = fk + c * r
    if spring_energy_out.shape[0] > 0:
        diss = spring_energy_in[s][1] + wp.float64(0.5 * c * r * (r + spring_rate_in[s]) * dt)
        spring_rate_out[s] = r
        spring_energy_out[s] = wp.vec2d(wp.float64(0.5 * fk * d), diss)


@wp.kernel
def scatter_spring_force(
    # Model:
    spring_touched_node: wp.array(dtype=wp.int32),
    spring_touched_start: wp.array(dtype=wp.int32),
    spring_touched_entry: wp.array(dtype=wp.int32),
    spring_entry_row: wp.array(dtype=wp.int32),
    spring_coeff: wp.array(dtype=wp.vec3),
    # State in:
    spring_force: wp.array(dtype=float),
    # State out:
    node_f: wp.array(dtype=wp.vec3),
):
    """Add −Σ F_s g_e over the entries e on one node to ``node_f`` [N]. Each thread owns one node
    that a spring touches, and sums its entries in a fixed order (no atomics)."""
    t = wp.tid()
    f = wp.vec3(0.0)
    for k in range(spring_touched_start[t], spring_touched_start[t + 1]):
        e = spring_touched_entry[k]
        f -= spring_force[spring_entry_row[e]] * spring_coeff[e]
    n = spring_touched_node[t]
    node_f[n] = node_f[n] + f
