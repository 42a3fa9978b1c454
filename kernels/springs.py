"""Multi-point springs: a spring–dashpot on a linear combination of nodal displacements.

Spring s measures one generalised relative displacement

    d_s = Σ_e g_e · u_{n_e}     over its entries e = spring_start[s] … spring_start[s+1]−1

(g_e [-] or [1/m] a vec3 per entry; a fastener's vertical row, for example, has the slab
footprint's weights on +z and the rail foot's on −z, and its roll row the linear pressure
distributions that carry a moment). Its force and energy:

    F_s = k_s d_s + c_s ḋ_s     [N or N·m],    E_s = ½ k_s d_s²     [J]

and each entry's node receives −F_s g_e (the work-conjugate distribution).

Precision: d_s is formed as Σ_e g_e · (u_{n_e} − u_{n_0}) + S_s · u_{n_0}, relative to the
spring's first node n_0, with each displacement's float32 remainder (State.node_u_lo) added and
S_s = Σ_e g_e (``spring_coeff_sum``, summed in float64 on the host: 0 up to rounding for every
spring between nodes, g itself for a spring to ground). The float32 difference of nearby values
is exact, so a translation stretches no spring even though the coefficients are rounded to
float32, and a stiff spring (the base–subgrade tie, ~1e12 N/m) does not turn the rounding of a
millimetre settlement (~1e-11 m) into tens of newtons. The force is written
per spring by :func:`eval_spring_force` and gathered per node, in a fixed order, by
:func:`scatter_spring_force`, so the result does not depend on thread scheduling.

Both kernels are tiled (launch with ``wp.launch_tiled``, one block per spring or per touched
node): lane l of a block takes entries l, l + B, l + 2B, … (B = ``wp.block_dim()``) and the block
sums its lanes with ``wp.tile_sum``. A spring's 30 or 60 entries are then loaded side by side
instead of one after another in one thread, whose chain of dependent loads was what the loop
cost on a GPU (benchmarks/NOTES.md §14). On the CPU a block has one lane, which sums every entry
in order, as a one-thread-per-spring loop does; on CUDA the tree sum's order is fixed by the
block, so results are reproducible run to run there too.
"""

import warp as wp

#: Lanes per block of both kernels: a warp. A fastener's spring has 30 (full width) to 60 entries,
#: a touched node 6 or 12 (paper preset), so one warp loads them in one or two rounds. It is also
#: the module's compiled block size (the tiles' shape), so that a launch does not compile again.
SPRING_BLOCK_DIM = 32

wp.set_module_options({"enable_backward": False, "block_dim": SPRING_BLOCK_DIM})


@wp.kernel
def eval_spring_force(
    # Model:
    spring_start: wp.array(dtype=wp.int32),
    spring_node: wp.array(dtype=wp.int32),
    spring_coeff: wp.array(dtype=wp.vec3),
    spring_coeff_sum: wp.array(dtype=wp.vec3),
    spring_stiffness: wp.array(dtype=float),
    spring_damping: wp.array(dtype=float),
    # State in:
    node_u: wp.array(dtype=wp.vec3),
    node_u_lo: wp.array(dtype=wp.vec3),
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
    rate kept in ``spring_rate`` (as for the two-node connectors). ``node_u_lo``: the
    displacement's float32 remainder, or empty (module docstring: d relative to the first node).
    Tiled: one block per spring, its lane 0 writes."""
    s, lane = wp.tid()
    with_lo = node_u_lo.shape[0] > 0
    n0 = spring_node[spring_start[s]]
    u_0 = node_u[n0]
    lo_0 = wp.vec3(0.0)
    if with_lo:
        lo_0 = node_u_lo[n0]
    d = float(0.0)
    r = float(0.0)
    for e in range(spring_start[s] + lane, spring_start[s + 1], wp.block_dim()):
        g = spring_coeff[e]
        n = spring_node[e]
        du = node_u[n] - u_0
        if with_lo:
            du += node_u_lo[n] - lo_0
        d += wp.dot(g, du)
        r += wp.dot(g, node_v[n])
    d = wp.tile_sum(wp.tile(d))[0] + wp.dot(spring_coeff_sum[s], u_0 + lo_0)
    r = wp.tile_sum(wp.tile(r))[0]
    if lane != 0:
        return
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
    """Add −Σ F_s g_e over the entries e on one node to ``node_f`` [N]. Each block owns one node
    that a spring touches, its lanes take the node's entries and their sum has a fixed order (no
    atomics); lane 0 writes."""
    t, lane = wp.tid()
    f = wp.vec3(0.0)
    for k in range(spring_touched_start[t] + lane, spring_touched_start[t + 1], wp.block_dim()):
        e = spring_touched_entry[k]
        f -= spring_force[spring_entry_row[e]] * spring_coeff[e]
    f = wp.tile_sum(wp.tile(f, preserve_type=True))[0]
    if lane == 0:
        n = spring_touched_node[t]
        node_f[n] = node_f[n] + f
