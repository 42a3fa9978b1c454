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

The tiled kernels (launch with ``wp.launch_tiled``, one block per spring or per touched
node): lane l of a block takes entries l, l + B, l + 2B, … (B = ``wp.block_dim()``) and the block
sums its lanes with ``wp.tile_sum``. A spring's 30 or 60 entries are then loaded side by side
instead of one after another in one thread, whose chain of dependent loads was what the loop
cost on a GPU (benchmarks/NOTES.md §14). On the CPU a block has one lane, which sums every entry
in order, as a one-thread-per-spring loop does; on CUDA the tree sum's order is fixed by the
block, so results are reproducible run to run there too.

A spring or touched node of few entries (the base–subgrade tie: 2 to 5 entries; the node it
holds: 3) would leave most of a block's 32 lanes idle, so :func:`eval_short_spring_force` and
:func:`scatter_short_spring_force` take those one thread each; which ones is the host's launch
plan (``spring_ids`` / ``touched_ids``, warptrack/solver.py ``SpringPlan``).
"""

import warp as wp

from .launch_order import inputs_ready

#: Lanes per block of the tiled kernels: a warp. A fastener's spring has 30 (full width) to 60
#: entries, a touched node 6 or 12 (paper preset), so one warp loads them in one or two rounds. It
#: is also the module's compiled block size (the tiles' shape), so that a launch does not compile
#: again; the one-thread kernels launch with it too (32 springs or nodes per block).
SPRING_BLOCK_DIM = 32

wp.set_module_options({"enable_backward": False, "block_dim": SPRING_BLOCK_DIM})


@wp.func
def spring_rows(
    s: int,
    lane: int,
    lanes: int,
    spring_start: wp.array(dtype=wp.int32),
    spring_node: wp.array(dtype=wp.int32),
    spring_coeff: wp.array(dtype=wp.vec3),
    spring_coeff_sum: wp.array(dtype=wp.vec3),
    node_u: wp.array(dtype=wp.vec3),
    node_u_lo: wp.array(dtype=wp.vec3),
    node_v: wp.array(dtype=wp.vec3),
):
    """This lane's share (entries lane, lane + lanes, …) of spring s's Σ g·(u − u_0) [m] and
    Σ g·v [m/s], in entry order, and the spring's S·u_0 [m] (every lane's the same: the caller
    adds it once); module docstring: d relative to the first node n_0, ``node_u_lo`` the
    displacement's float32 remainder or empty."""
    with_lo = node_u_lo.shape[0] > 0
    n0 = spring_node[spring_start[s]]
    u_0 = node_u[n0]
    lo_0 = wp.vec3(0.0)
    if with_lo:
        lo_0 = node_u_lo[n0]
    d = float(0.0)
    r = float(0.0)
    for e in range(spring_start[s] + lane, spring_start[s + 1], lanes):
        g = spring_coeff[e]
        n = spring_node[e]
        du = node_u[n] - u_0
        if with_lo:
            du += node_u_lo[n] - lo_0
        d += wp.dot(g, du)
        r += wp.dot(g, node_v[n])
    return wp.vec3(d, r, wp.dot(spring_coeff_sum[s], u_0 + lo_0))


@wp.func
def spring_write(
    s: int,
    d: float,
    r: float,
    spring_stiffness: wp.array(dtype=float),
    spring_damping: wp.array(dtype=float),
    spring_energy_in: wp.array(dtype=wp.vec2d),
    spring_rate_in: wp.array(dtype=float),
    dt: float,
    damping_on: int,
    spring_force_out: wp.array(dtype=float),
    spring_energy_out: wp.array(dtype=wp.vec2d),
    spring_rate_out: wp.array(dtype=float),
):
    """Spring s's force F = k d + c ḋ [N or N·m] from its d [m] and ḋ = r [m/s], and its energy
    (stored at u_n, accumulated dashpot dissipation) [J]. The dashpot force c ḋ_{n−1/2} works on
    Δd_n = (ḋ_{n−1/2} + ḋ_{n+1/2}) Δt / 2, so half is booked now and half at the next step from the
    rate kept in ``spring_rate`` (as for the two-node connectors)."""
    c = spring_damping[s] * float(damping_on)
    fk = spring_stiffness[s] * d
    spring_force_out[s] = fk + c * r
    if spring_energy_out.shape[0] > 0:
        diss = spring_energy_in[s][1] + wp.float64(0.5 * c * r * (r + spring_rate_in[s]) * dt)
        spring_rate_out[s] = r
        spring_energy_out[s] = wp.vec2d(wp.float64(0.5 * fk * d), diss)


@wp.kernel
def eval_spring_force(
    # Launch plan:
    spring_ids: wp.array(dtype=wp.int32),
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
    """Force F_s [N or N·m] of spring ``spring_ids[b]`` into ``spring_force_out`` and its energy
    (:func:`spring_write`). ``node_u_lo``: the displacement's float32 remainder, or empty.
    Tiled: one block per spring, its lanes share the entries, lane 0 writes."""
    inputs_ready()  # programmatic launch: nothing is read before this
    b, lane = wp.tid()
    s = spring_ids[b]
    dr = spring_rows(s, lane, wp.block_dim(), spring_start, spring_node, spring_coeff, spring_coeff_sum, node_u,
                     node_u_lo, node_v)
    d = wp.tile_sum(wp.tile(dr[0]))[0] + dr[2]
    r = wp.tile_sum(wp.tile(dr[1]))[0]
    if lane == 0:
        spring_write(s, d, r, spring_stiffness, spring_damping, spring_energy_in, spring_rate_in, dt,
                     damping_on, spring_force_out, spring_energy_out, spring_rate_out)


@wp.kernel
def eval_short_spring_force(
    # Launch plan:
    spring_ids: wp.array(dtype=wp.int32),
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
    """As :func:`eval_spring_force`, one thread per spring (for springs of few entries, the
    base–subgrade ties: a block of 32 lanes would leave most idle). It sums the entries in the
    order one lane of the tiled kernel does, so on the CPU the two give the same bits."""
    inputs_ready()  # programmatic launch: nothing is read before this
    s = spring_ids[wp.tid()]
    dr = spring_rows(s, 0, 1, spring_start, spring_node, spring_coeff, spring_coeff_sum, node_u, node_u_lo, node_v)
    spring_write(s, dr[0] + dr[2], dr[1], spring_stiffness, spring_damping,
                 spring_energy_in, spring_rate_in, dt, damping_on, spring_force_out, spring_energy_out,
                 spring_rate_out)


@wp.func
def touched_force(
    t: int,
    lane: int,
    lanes: int,
    spring_touched_start: wp.array(dtype=wp.int32),
    spring_touched_entry: wp.array(dtype=wp.int32),
    spring_entry_row: wp.array(dtype=wp.int32),
    spring_coeff: wp.array(dtype=wp.vec3),
    spring_force: wp.array(dtype=float),
):
    """This lane's share of −Σ F_s g_e [N] over the entries on touched node t, in entry order."""
    f = wp.vec3(0.0)
    for k in range(spring_touched_start[t] + lane, spring_touched_start[t + 1], lanes):
        e = spring_touched_entry[k]
        f -= spring_force[spring_entry_row[e]] * spring_coeff[e]
    return f


@wp.kernel
def scatter_spring_force(
    # Launch plan:
    touched_ids: wp.array(dtype=wp.int32),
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
    """Add −Σ F_s g_e over the entries e on touched node ``touched_ids[b]`` to ``node_f`` [N].
    Each block owns one node, its lanes take the node's entries and their sum has a fixed order;
    lane 0 adds it with an atomic (the only add to that node in this launch, so the same number
    as a plain add; the atomic lets the absorbing faces add to the buffer from another stream)."""
    inputs_ready()  # programmatic launch: nothing is read before this
    b, lane = wp.tid()
    t = touched_ids[b]
    f = touched_force(t, lane, wp.block_dim(), spring_touched_start, spring_touched_entry, spring_entry_row,
                      spring_coeff, spring_force)
    f = wp.tile_sum(wp.tile(f, preserve_type=True))[0]
    if lane == 0:
        wp.atomic_add(node_f, spring_touched_node[t], f)


@wp.kernel
def scatter_short_spring_force(
    # Launch plan:
    touched_ids: wp.array(dtype=wp.int32),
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
    """As :func:`scatter_spring_force`, one thread per touched node (nodes of few entries)."""
    inputs_ready()  # programmatic launch: nothing is read before this
    t = touched_ids[wp.tid()]
    f = touched_force(t, 0, 1, spring_touched_start, spring_touched_entry, spring_entry_row, spring_coeff,
                      spring_force)
    wp.atomic_add(node_f, spring_touched_node[t], f)
