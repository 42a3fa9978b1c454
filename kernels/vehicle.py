"""Vehicle–track coupling on the device: Hertz wheel–rail contact and the 10-DOF vehicle update.

Coordinates: x along the track (direction of travel +x), z up; the rail-top displacement is the z
component of ``node_u``. Vehicle DOFs (see :mod:`warptrack.vehicle`) are z-up heaves [m] and
nose-up pitches [rad], measured from the configuration in which every wheel just touches the
undeformed, smooth rail with zero force (so gravity appears as a load and the static state has
compressed springs and contacts).

Contact compression (positive = wheel pressed into the rail):

    δ = (u_z,rail + r) − z_wheel            (z up; r = irregularity height, positive up)

which is Zhai's ΔZ = Z_w − Z_r − η written in his z-down coordinates (Z = −z, η = −r).
Hertz: q = (δ/G)^(3/2) for δ > 0, else 0 (contact loss). The wheel gets +q (up) on its heave DOF;
the rail gets −q in z plus the tangential force μ·q·t (t a unit vector), distributed to the
rail-top nodes with the weights used to interpolate u_z, which is the consistent (virtual-work)
load: for a point contact (patch length h = 0) the two nodes bracketing the wheel with the linear
weights (the hexahedron's shape functions along its top edge); for a contact patch (h > 0 [m])
those shape functions averaged over [x − h/2, x + h/2].

Time integration (central difference, velocities at half steps, damping on the lagged velocity):

    f_n       = f_gravity − K q_n − C v_{n−1/2} + Σ_c q_c e_{dof(c)}
    v_{n+1/2} = v_{n−1/2} + Δt · f_n / m
    q_{n+1}   = q_n + Δt · v_{n+1/2}
    x_{n+1}   = x_n + Δt · speed
"""

import warp as wp

from .launch_order import inputs_ready

wp.set_module_options({"enable_backward": False})

VEHICLE_DOF_COUNT = wp.constant(10)
HERTZ_EXPONENT = wp.constant(wp.float64(1.5))


@wp.func
def hertz_force(delta: wp.float64, hertz_g: wp.float64):
    """Hertz normal force [N] for compression ``delta`` [m], constant ``hertz_g`` [m/N^(2/3)]."""
    if delta <= wp.float64(0.0):
        return wp.float64(0.0)
    return wp.pow(delta / hertz_g, HERTZ_EXPONENT)


@wp.func
def sample_uniform_table(
    values: wp.array2d(dtype=wp.float64), row: int, x0: wp.float64, dx: wp.float64, x: wp.float64
):
    """Linear interpolation in row ``row`` of a table sampled at ``x0 + i·dx``; held constant
    beyond its ends."""
    n = values.shape[1]
    s = (x - x0) / dx
    if s <= wp.float64(0.0):
        return values[row, 0]
    if s >= wp.float64(n - 1):
        return values[row, n - 1]
    i = int(wp.floor(s))
    if i > n - 2:
        i = n - 2
    w = s - wp.float64(i)
    return (wp.float64(1.0) - w) * values[row, i] + w * values[row, i + 1]


@wp.func
def find_segment(xs: wp.array(dtype=wp.float64), lo: int, hi: int, x: wp.float64):
    """Index i in [lo, hi−2] with xs[i] <= x < xs[i+1] (xs sorted ascending on [lo, hi)),
    or −1 when x lies outside [xs[lo], xs[hi−1]]."""
    if hi - lo < 2:
        return -1
    if x < xs[lo] or x > xs[hi - 1]:
        return -1
    a = lo
    b = hi - 1
    while b - a > 1:
        m = (a + b) // 2
        if xs[m] <= x:
            a = m
        else:
            b = m
    return a


@wp.func
def walk_segment(xs: wp.array(dtype=wp.float64), start: int, hi: int, x: wp.float64):
    """:func:`find_segment` of x [m] on [lo, hi) when a segment ``start`` with xs[start] <= x is
    known (x <= xs[hi−1]): the largest i in [start, hi−2] with xs[i] <= x, found by walking up
    from ``start`` (the binary search returns the same index). A contact patch spans one or two
    segments, so this is one or two loads where the search is a chain of log2(hi − lo)."""
    i = start
    while i + 2 < hi and xs[i + 1] <= x:
        i += 1
    return i


@wp.func
def hat_integral(xa: wp.float64, xb: wp.float64, s0: wp.float64, s1: wp.float64):
    """(∫ N_a, ∫ N_b) [m] over [s0, s1] ⊂ [xa, xb] [m] of the linear hats N_a = (xb − s)/L and
    N_b = (s − xa)/L."""
    L = xb - xa
    ib = (wp.float64(0.5) * (s1 * s1 - s0 * s0) - xa * (s1 - s0)) / L
    return (s1 - s0) - ib, ib


@wp.func
def point_weight(rail_top_x: wp.array(dtype=wp.float64), lo: int, hi: int, x: wp.float64):
    """(seg, w) of the linear interpolation at x [m] on the line [lo, hi): the value there is
    (1 − w)·f[seg] + w·f[seg+1]; seg = −1 (and w = 0) beyond the line's ends."""
    seg = find_segment(rail_top_x, lo, hi, x)
    w = wp.float64(0.0)
    if seg >= 0:
        w = (x - rail_top_x[seg]) / (rail_top_x[seg + 1] - rail_top_x[seg])
    return seg, w


@wp.func
def patch_span(rail_top_x: wp.array(dtype=wp.float64), lo: int, hi: int, x: wp.float64,
               patch_length: wp.float64):
    """(a, b, seg_a, seg_b): the patch [x − h/2, x + h/2] (h = ``patch_length`` [m] > 0)
    clipped to the line [lo, hi) as [a, b] [m], and the segments seg_a … seg_b it covers
    (seg_b < seg_a when it misses the line)."""
    a = wp.max(x - wp.float64(0.5) * patch_length, rail_top_x[lo])
    b = wp.min(x + wp.float64(0.5) * patch_length, rail_top_x[hi - 1])
    seg_a = find_segment(rail_top_x, lo, hi, a)
    if b > a and seg_a >= 0:
        return a, b, seg_a, walk_segment(rail_top_x, seg_a, hi, b)
    return a, b, 0, -1


@wp.func
def segment_hat_integral(rail_top_x: wp.array(dtype=wp.float64), i: int, a: wp.float64,
                         b: wp.float64):
    """(∫ N_i, ∫ N_{i+1}) [m] of segment i's two hats over its part of [a, b] [m]; (0, 0) when
    they do not overlap."""
    s0 = wp.max(a, rail_top_x[i])
    s1 = wp.min(b, rail_top_x[i + 1])
    if s1 > s0:
        return hat_integral(rail_top_x[i], rail_top_x[i + 1], s0, s1)
    return wp.float64(0.0), wp.float64(0.0)


@wp.func
def span_height(rail_top_x: wp.array(dtype=wp.float64), rail_top_node: wp.array(dtype=wp.int32),
                node_u: wp.array(dtype=wp.vec3), a: wp.float64, b: wp.float64, seg_a: int, seg_b: int,
                patch_length: wp.float64):
    """Mean rail-top u_z over the patch span (a, b, seg_a, seg_b) of :func:`patch_span`."""
    z = wp.float64(0.0)
    for i in range(seg_a, seg_b + 1):
        ia, ib = segment_hat_integral(rail_top_x, i, a, b)
        z += (ia * wp.float64(node_u[rail_top_node[i]][2])
              + ib * wp.float64(node_u[rail_top_node[i + 1]][2])) / patch_length
    return z


@wp.func
def point_height(rail_top_node: wp.array(dtype=wp.int32), node_u: wp.array(dtype=wp.vec3), seg: int,
                 w: wp.float64):
    """Rail-top u_z interpolated with the weights (seg, w) of :func:`point_weight` (0 for seg < 0)."""
    z = wp.float64(0.0)
    if seg >= 0:
        z = ((wp.float64(1.0) - w) * wp.float64(node_u[rail_top_node[seg]][2])
             + w * wp.float64(node_u[rail_top_node[seg + 1]][2]))
    return z


@wp.func
def rail_weights(rail_top_x: wp.array(dtype=wp.float64), lo: int, hi: int, x: wp.float64,
                 patch_length: wp.float64):
    """The weights of the rail-top interpolant at x [m] on the line [lo, hi), one search:
    (seg, w, a, b, seg_a, seg_b), with (seg, w) of :func:`point_weight` for a point contact
    (``patch_length`` h <= 0; the span then empty) or the span (a, b, seg_a, seg_b) of
    :func:`patch_span` for a patch (h > 0 [m]; seg then −1). For :func:`rail_field`."""
    if patch_length <= wp.float64(0.0):
        seg, w = point_weight(rail_top_x, lo, hi, x)
        return seg, w, wp.float64(0.0), wp.float64(0.0), int(0), int(-1)
    a, b, seg_a, seg_b = patch_span(rail_top_x, lo, hi, x, patch_length)
    return int(-1), wp.float64(0.0), a, b, seg_a, seg_b


@wp.func
def rail_field(rail_top_x: wp.array(dtype=wp.float64), rail_top_node: wp.array(dtype=wp.int32),
               field: wp.array(dtype=wp.vec3), seg: int, w: wp.float64, a: wp.float64, b: wp.float64,
               seg_a: int, seg_b: int, patch_length: wp.float64):
    """Rail-top z of ``field`` (displacement [m] or velocity [m/s]) with the weights of
    :func:`rail_weights`: (seg, w) for a point contact (``patch_length`` h <= 0), the span
    (a, b, seg_a, seg_b) for a patch (h > 0 [m]). The value is the linear
    interpolation at the searched x, or its mean over [x − h/2, x + h/2] (the part beyond the line
    counts as a rigid rail, 0); 0 beyond the line's ends."""
    if patch_length <= wp.float64(0.0):
        return point_height(rail_top_node, field, seg, w)
    return span_height(rail_top_x, rail_top_node, field, a, b, seg_a, seg_b, patch_length)


@wp.func
def add_span_load(rail_top_x: wp.array(dtype=wp.float64), rail_top_node: wp.array(dtype=wp.int32),
                  a: wp.float64, b: wp.float64, seg_a: int, seg_b: int, patch_length: wp.float64,
                  f: wp.vec3, node_f: wp.array(dtype=wp.vec3)):
    """Add the load ``f`` [N] spread over the patch span (a, b, seg_a, seg_b) with the weights
    w_i = (1/h)∫_patch N_i (h = ``patch_length`` [m])."""
    for i in range(seg_a, seg_b + 1):
        ia, ib = segment_hat_integral(rail_top_x, i, a, b)
        wp.atomic_add(node_f, int(rail_top_node[i]), float(ia / patch_length) * f)
        wp.atomic_add(node_f, int(rail_top_node[i + 1]), float(ib / patch_length) * f)


@wp.func
def add_point_load(rail_top_node: wp.array(dtype=wp.int32), seg: int, w64: wp.float64, f: wp.vec3,
                   node_f: wp.array(dtype=wp.vec3)):
    """Add the load ``f`` [N] on the two nodes of segment ``seg`` with the linear weights of
    :func:`point_weight` (nothing for seg < 0)."""
    if seg >= 0:
        w = float(w64)
        wp.atomic_add(node_f, int(rail_top_node[seg]), (1.0 - w) * f)
        wp.atomic_add(node_f, int(rail_top_node[seg + 1]), w * f)


@wp.kernel
def eval_wheel_contact(
    # Model:
    rail_top_x: wp.array(dtype=wp.float64),
    rail_top_node: wp.array(dtype=wp.int32),
    rail_top_start: wp.array(dtype=wp.int32),
    wheel_offset: wp.array(dtype=wp.float64),
    wheel_dof: wp.array(dtype=wp.int32),
    wheel_rail: wp.array(dtype=wp.int32),
    hertz_g: wp.float64,
    friction: wp.float64,
    tangent_dir: wp.vec3,
    patch_length: wp.float64,
    irregularity_x0: wp.float64,
    irregularity_dx: wp.float64,
    irregularity_values: wp.array2d(dtype=wp.float64),
    # State in:
    node_u: wp.array(dtype=wp.vec3),
    vehicle_q: wp.array(dtype=wp.float64),
    vehicle_x: wp.array(dtype=wp.float64),
    # State out:
    wheel_force: wp.array(dtype=wp.float64),
    wheel_delta: wp.array(dtype=wp.float64),
    node_f: wp.array(dtype=wp.vec3),
):
    """One wheel–rail contact: compression, Hertz force, and its reaction on the rail.

    ``rail_top_x`` [m] is sorted ascending within each rail r, on the index range
    ``rail_top_start[r] … rail_top_start[r+1]−1``; ``rail_top_node`` gives the mesh node of each
    entry. ``patch_length`` h [m] <= 0: point contact, the rail height linearly interpolated
    between the two bracketing nodes and the load split on them with the same weights; h > 0:
    the height averaged over the contact patch [x − h/2, x + h/2] of the piecewise-linear
    rail-top interpolant and the load spread with the same weights w_i = (1/h)∫_patch N_i
    (consistent: Σ w_i = 1 on the line, the load's resultant and moment are kept). A wheel (or
    the part of a patch) beyond its rail's node span meets a rigid rail (u_z = 0) and loads no
    node. The irregularity is taken at the contact point (the patch centre).
    Writes ``wheel_force[c]`` [N] (≥ 0) and ``wheel_delta[c]`` [m] (< 0 when separated); adds the
    rail load [N] (−q in z plus μ·q·``tangent_dir``) to ``node_f``.
    """
    inputs_ready()  # programmatic launch: nothing is read before this
    c = wp.tid()
    rail = wheel_rail[c]
    xw = vehicle_x[0] - wheel_offset[c]
    lo = rail_top_start[rail]
    hi = rail_top_start[rail + 1]
    # one search for the height and the load (they use the same weights)
    seg, w, a, b, seg_a, seg_b = rail_weights(rail_top_x, lo, hi, xw, patch_length)
    z_rail = rail_field(rail_top_x, rail_top_node, node_u, seg, w, a, b, seg_a, seg_b, patch_length)
    r = sample_uniform_table(irregularity_values, rail, irregularity_x0, irregularity_dx, xw)
    delta = z_rail + r - vehicle_q[wheel_dof[c]]
    q = hertz_force(delta, hertz_g)
    wheel_force[c] = q
    wheel_delta[c] = delta
    if q > wp.float64(0.0):
        qf = float(q)
        f = float(friction) * qf * tangent_dir + wp.vec3(0.0, 0.0, -qf)
        if patch_length <= wp.float64(0.0):
            add_point_load(rail_top_node, seg, w, f, node_f)
        else:
            add_span_load(rail_top_x, rail_top_node, a, b, seg_a, seg_b, patch_length, f, node_f)


@wp.kernel
def advance_vehicle(
    # Model:
    vehicle_inv_mass: wp.array(dtype=wp.float64),
    vehicle_stiffness: wp.array2d(dtype=wp.float64),
    vehicle_damping: wp.array2d(dtype=wp.float64),
    vehicle_gravity_force: wp.array(dtype=wp.float64),
    wheel_dof: wp.array(dtype=wp.int32),
    # State in:
    vehicle_q_in: wp.array(dtype=wp.float64),
    vehicle_v_in: wp.array(dtype=wp.float64),
    vehicle_x_in: wp.array(dtype=wp.float64),
    wheel_force: wp.array(dtype=wp.float64),
    # Control:
    vehicle_speed: wp.array(dtype=wp.float64),
    dt: wp.float64,
    # State out:
    vehicle_q_out: wp.array(dtype=wp.float64),
    vehicle_v_out: wp.array(dtype=wp.float64),
    vehicle_x_out: wp.array(dtype=wp.float64),
):
    """Central-difference step of vehicle DOF i = tid (launch with dim 10, one thread per DOF;
    a single thread would run the 10 × 10 products one after another). The outputs must not
    alias the inputs (another thread reads q and v while this one writes its own)."""
    inputs_ready()  # programmatic launch: nothing is read before this
    i = wp.tid()
    fi = vehicle_gravity_force[i]
    for j in range(VEHICLE_DOF_COUNT):
        fi -= vehicle_stiffness[i, j] * vehicle_q_in[j] + vehicle_damping[i, j] * vehicle_v_in[j]
    for c in range(wheel_force.shape[0]):
        if wheel_dof[c] == i:
            fi = fi + wheel_force[c]
    vi = vehicle_v_in[i] + dt * vehicle_inv_mass[i] * fi
    vehicle_v_out[i] = vi
    vehicle_q_out[i] = vehicle_q_in[i] + dt * vi
    if i == 0:
        vehicle_x_out[0] = vehicle_x_in[0] + dt * vehicle_speed[0]
