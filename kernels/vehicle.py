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
the rail gets −q in z plus the tangential force μ·q·t (t a unit vector), distributed to the two
rail-top nodes bracketing the wheel with the linear weights used to interpolate u_z (the
hexahedron's shape functions along its top edge), which is the consistent (virtual-work) load.

Time integration (central difference, velocities at half steps, damping on the lagged velocity):

    f_n       = f_gravity − K q_n − C v_{n−1/2} + Σ_c q_c e_{dof(c)}
    v_{n+1/2} = v_{n−1/2} + Δt · f_n / m
    q_{n+1}   = q_n + Δt · v_{n+1/2}
    x_{n+1}   = x_n + Δt · speed
"""

import warp as wp

wp.set_module_options({"enable_backward": False})

VEHICLE_DOF_COUNT = wp.constant(10)
HERTZ_EXPONENT = wp.constant(wp.float64(1.5))

vec10d = wp.types.vector(length=10, dtype=wp.float64)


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
    entry. A wheel outside its rail's node span meets a rigid rail (u_z = 0) and loads no node.
    Writes ``wheel_force[c]`` [N] (≥ 0) and ``wheel_delta[c]`` [m] (< 0 when separated); adds the
    rail load [N] to ``node_f``.
    """
    c = wp.tid()
    rail = wheel_rail[c]
    xw = vehicle_x[0] - wheel_offset[c]
    lo = rail_top_start[rail]
    hi = rail_top_start[rail + 1]
    seg = find_segment(rail_top_x, lo, hi, xw)

    z_rail = wp.float64(0.0)
    w_b = wp.float64(0.0)
    if seg >= 0:
        xa = rail_top_x[seg]
        xb = rail_top_x[seg + 1]
        w_b = (xw - xa) / (xb - xa)
        ua = wp.float64(node_u[rail_top_node[seg]][2])
        ub = wp.float64(node_u[rail_top_node[seg + 1]][2])
        z_rail = (wp.float64(1.0) - w_b) * ua + w_b * ub

    r = sample_uniform_table(irregularity_values, rail, irregularity_x0, irregularity_dx, xw)
    delta = z_rail + r - vehicle_q[wheel_dof[c]]
    q = hertz_force(delta, hertz_g)
    wheel_force[c] = q
    wheel_delta[c] = delta

    if seg >= 0 and q > wp.float64(0.0):
        qf = float(q)
        f = float(friction) * qf * tangent_dir + wp.vec3(0.0, 0.0, -qf)
        w_bf = float(w_b)
        wp.atomic_add(node_f, int(rail_top_node[seg]), (1.0 - w_bf) * f)
        wp.atomic_add(node_f, int(rail_top_node[seg + 1]), w_bf * f)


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
    """Central-difference step of the 10 vehicle DOFs (launch with dim 1). The outputs may alias
    the inputs: everything is read before anything is written."""
    q = vec10d()
    v = vec10d()
    for i in range(VEHICLE_DOF_COUNT):
        q[i] = vehicle_q_in[i]
        v[i] = vehicle_v_in[i]

    f = vec10d()
    for i in range(VEHICLE_DOF_COUNT):
        fi = vehicle_gravity_force[i]
        for j in range(VEHICLE_DOF_COUNT):
            fi -= vehicle_stiffness[i, j] * q[j] + vehicle_damping[i, j] * v[j]
        f[i] = fi
    for c in range(wheel_force.shape[0]):
        d = wheel_dof[c]
        f[d] = f[d] + wheel_force[c]

    for i in range(VEHICLE_DOF_COUNT):
        vi = v[i] + dt * vehicle_inv_mass[i] * f[i]
        vehicle_v_out[i] = vi
        vehicle_q_out[i] = q[i] + dt * vi
    vehicle_x_out[0] = vehicle_x_in[0] + dt * vehicle_speed[0]
