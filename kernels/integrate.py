"""Central-difference time integration of the nodes, with fixed DOFs and energy accounting.

    v_{n+1/2} = v_{n-1/2} + Δt a_n,    u_{n+1} = u_n + Δt v_{n+1/2},
    a_n = (f_n + f_const + m g − α m v_{n-1/2}) / m

where f_n [N] is the sum of internal (negative), connector, boundary and external forces (the
element forces gathered from the per-corner buffer through the node → corner incidence list), f_const a
constant nodal force (Model.node_f_const; empty when the model has none, and then not read), g gravity
[m/s²] and α a mass-proportional damping rate [1/s] (dynamic relaxation). A DOF with free mask 0
keeps zero velocity and its current displacement.

Displacements are float32 with a float32 remainder per component (compensated summation): the
update u + Δt v is formed in float64 from (u, remainder) and split again into the nearest
float32 and what it leaves out. Without it a node under a static settlement of millimetres
cannot move by less than one float32 ulp (~5e-10 m at 5 mm) per step: at Δt ≈ 1.5 µs any
velocity below ~3e-4 m/s stalls, the force keeps working while the position stands still, and
the energy balance drifts (the far field of a preloaded subgrade lives exactly there). The
element kernel adds the remainders to its corner differences; the other force kernels read the
float32 displacement alone.
"""

import warp as wp

from .launch_order import inputs_ready

wp.set_module_options({"enable_backward": False})


@wp.func
def store_node(
    i: int, m: float, free: wp.vec3, v: wp.vec3, a: wp.vec3, u: wp.vec3, u_lo: wp.vec3, f_ext: wp.vec3,
    f_damp: wp.vec3, dt: float, node_work_in: wp.array(dtype=wp.vec3d), node_u_out: wp.array(dtype=wp.vec3),
    node_u_lo_out: wp.array(dtype=wp.vec3), node_v_out: wp.array(dtype=wp.vec3),
    node_work_out: wp.array(dtype=wp.vec3d),
):
    """The central-difference update of node i from its acceleration a [m/s²] (both integrators):
    v_{n+1/2} (fixed DOFs zeroed by ``free``), u_{n+1} formed in float64 from (u, u_lo) and split
    again into float32 and remainder, and, when ``node_work_out`` is not empty, the work account
    (external work on f_ext, mass-damping dissipation on f_damp [N], kinetic energy at v_n)."""
    v_new = wp.cw_mul(v + dt * a, free)
    node_v_out[i] = v_new
    u_hi = wp.vec3d(u) + wp.vec3d(u_lo) + wp.float64(dt) * wp.vec3d(v_new)
    u_new = wp.vec3(u_hi)
    node_u_out[i] = u_new
    node_u_lo_out[i] = wp.vec3(u_hi - wp.vec3d(u_new))
    if node_work_out.shape[0] > 0:
        v_mid = 0.5 * (v + v_new)
        w = node_work_in[i]
        node_work_out[i] = wp.vec3d(
            w[0] + wp.float64(wp.dot(f_ext, v_mid) * dt),
            w[1] - wp.float64(wp.dot(f_damp, v_mid) * dt),
            wp.float64(0.5 * m * wp.dot(v_mid, v_mid)),
        )


def integrate_nodes_kernel(incidence: int):
    """The node integrator for a model's incidence layout, specialised at compile time.

    ``incidence`` = K > 0: the padded layout (Model.node_hex_slots, K its first dimension, the
    largest number of corners at a node). Its gather loop has that fixed length, so it is
    unrolled and every slot and force load can be issued at once; it also reads the free mask as
    one byte (Model.node_free_code) and neither reads nor clears a force buffer passed empty.
    Measured faster on the structured block. ``incidence`` = 0: the CSR layout
    (Model.node_hex_start / node_hex_slot, the track's meshes), a loop over each node's range,
    the vec3 free mask and both force buffers read, as before those byte cuts, which made the
    track's whole step slower (benchmarks/NOTES.md §34). Made on first use and cached, one Warp
    module each."""
    kernel = _INTEGRATORS.get(int(incidence))
    if kernel is None:
        kernel = _INTEGRATORS[int(incidence)] = _make_integrate_nodes(int(incidence))
    return kernel


_INTEGRATORS = {}


def _make_integrate_nodes(K: int):
    PADDED = K > 0

    @wp.kernel(enable_backward=False, module="unique")
    def integrate_nodes(
        # Model:
        node_mass: wp.array(dtype=float),
        node_free: wp.array(dtype=wp.vec3),
        node_free_code: wp.array(dtype=wp.uint8),
        node_f_const: wp.array(dtype=wp.vec3),
        node_hex_slots: wp.array2d(dtype=wp.int32),
        node_hex_start: wp.array(dtype=wp.int32),
        node_hex_slot: wp.array(dtype=wp.int32),
        hex_force: wp.array(dtype=wp.vec3),
        # State in:
        node_u: wp.array(dtype=wp.vec3),
        node_u_lo: wp.array(dtype=wp.vec3),
        node_v: wp.array(dtype=wp.vec3),
        node_work_in: wp.array(dtype=wp.vec3d),
        time_in: wp.array(dtype=wp.float64),
        # Control / step scalars:
        gravity: wp.vec3,
        mass_damping: float,
        dt: float,
        node_start: int,
        # Scratch (consumed: read, then cleared for the next step's accumulation):
        node_f: wp.array(dtype=wp.vec3),
        node_f_ext: wp.array(dtype=wp.vec3),
        # State out:
        node_u_out: wp.array(dtype=wp.vec3),
        node_u_lo_out: wp.array(dtype=wp.vec3),
        node_v_out: wp.array(dtype=wp.vec3),
        node_work_out: wp.array(dtype=wp.vec3d),
        time_out: wp.array(dtype=wp.float64),
    ):
        """Advance one node. ``node_work`` holds (external work, mass-damping dissipation)
        accumulated over the run [J] and the kinetic energy ½ m v_n² at v_n = (v_{n-1/2} +
        v_{n+1/2})/2 [J]. The force buffers are zeroed after use (saves two memsets per step);
        in the padded variant an empty one (nothing in the model adds to it) is skipped. The
        padded variant reads ``node_free_code`` (bit d set: DOF d free) and ``node_hex_slots[k, i]``
        (the k-th corner entry of node i in ``hex_force``, −1: none), the CSR variant
        ``node_free`` and ``node_hex_slot[node_hex_start[i]:node_hex_start[i + 1]]``; each leaves
        the other's arrays unread. Node 0's thread advances time. A launch takes the nodes
        ``node_start`` … ``node_start`` + dim − 1."""
        inputs_ready()  # programmatic launch: nothing is read before this
        i = node_start + wp.tid()
        if i == 0:
            time_out[0] = time_in[0] + wp.float64(dt)
        if wp.static(PADDED):
            # every load first: none waits on the gather below
            m = node_mass[i]
            code = int(node_free_code[i])
            v = node_v[i]
            u = node_u[i]
            u_lo = node_u_lo[i]
            f_ext = wp.vec3(0.0)
            if node_f_const.shape[0] > 0:  # empty: the model has no constant forces
                f_ext = node_f_const[i]
            if node_f_ext.shape[0] > 0:
                f_ext = node_f_ext[i] + f_ext
                node_f_ext[i] = wp.vec3(0.0)
            f = wp.vec3(0.0)
            if node_f.shape[0] > 0:
                f = node_f[i]
                node_f[i] = wp.vec3(0.0)
            if hex_force.shape[0] > 0:  # element forces per corner, gathered in a fixed order
                for k in range(wp.static(K)):
                    s = node_hex_slots[k, i]
                    if s >= 0:
                        f += hex_force[s]
            free = wp.vec3(float(code & 1), float((code >> 1) & 1), float((code >> 2) & 1))
            f_ext = f_ext + m * gravity
            f_damp = -mass_damping * m * v
            a = (f + f_ext + f_damp) / m
            store_node(i, m, free, v, a, u, u_lo, f_ext, f_damp, dt, node_work_in,
                       node_u_out, node_u_lo_out, node_v_out, node_work_out)
        else:
            m = node_mass[i]
            free = node_free[i]
            v = node_v[i]
            f_ext = node_f_ext[i]
            if node_f_const.shape[0] > 0:
                f_ext = f_ext + node_f_const[i]
            f_ext = f_ext + m * gravity
            f_damp = -mass_damping * m * v
            f = node_f[i]
            if hex_force.shape[0] > 0:  # element forces per corner, gathered in a fixed order
                for k in range(node_hex_start[i], node_hex_start[i + 1]):
                    f += hex_force[node_hex_slot[k]]
            a = (f + f_ext + f_damp) / m
            node_f[i] = wp.vec3(0.0)
            node_f_ext[i] = wp.vec3(0.0)
            store_node(i, m, free, v, a, node_u[i], node_u_lo[i], f_ext, f_damp, dt, node_work_in,
                       node_u_out, node_u_lo_out, node_v_out, node_work_out)

    return integrate_nodes


@wp.kernel
def advance_time(time_in: wp.array(dtype=wp.float64), dt: float, time_out: wp.array(dtype=wp.float64)):
    """Simulated time [s] kept on the device so a captured step loop needs no host input."""
    inputs_ready()  # programmatic launch: nothing is read before this
    time_out[0] = time_in[0] + wp.float64(dt)


@wp.kernel
def apply_nodal_loads(
    # Model:
    load_node: wp.array(dtype=wp.int32),
    load_force: wp.array(dtype=wp.vec3),
    load_amplitude: wp.array(dtype=wp.int32),
    amplitude_start: wp.array(dtype=wp.int32),
    amplitude_count: wp.array(dtype=wp.int32),
    amplitude_time: wp.array(dtype=float),
    amplitude_value: wp.array(dtype=float),
    # State in:
    time: wp.array(dtype=wp.float64),
    # State out:
    node_f_ext: wp.array(dtype=wp.vec3),
):
    """Add load k's force [N] × its piecewise-linear amplitude at the current time to its node.
    Before the first and after the last point the amplitude holds its end value."""
    inputs_ready()  # programmatic launch: nothing is read before this
    k = wp.tid()
    amp = float(1.0)
    a = load_amplitude[k]
    if a >= 0:
        t = float(time[0])
        s = amplitude_start[a]
        c = amplitude_count[a]
        amp = amplitude_value[s + c - 1]
        if t <= amplitude_time[s]:
            amp = amplitude_value[s]
        else:
            for j in range(c - 1):
                t0 = amplitude_time[s + j]
                t1 = amplitude_time[s + j + 1]
                if t >= t0 and t < t1:
                    w = (t - t0) / (t1 - t0)
                    amp = (1.0 - w) * amplitude_value[s + j] + w * amplitude_value[s + j + 1]
    wp.atomic_add(node_f_ext, load_node[k], amp * load_force[k])


@wp.kernel
def mask_vectors(node_free: wp.array(dtype=wp.vec3), x: wp.array(dtype=wp.vec3)):
    """Zero the fixed components of a nodal vector field (static solves)."""
    inputs_ready()  # programmatic launch: nothing is read before this
    i = wp.tid()
    x[i] = wp.cw_mul(x[i], node_free[i])
