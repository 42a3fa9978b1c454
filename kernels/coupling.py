"""Device code of the vehicle–track coupling (warptrack/coupling.py): the vehicle's energy
accounting and the moving constant load. The wheel–rail contact itself (point or patch) is
``eval_wheel_contact`` in :mod:`warptrack.kernels.vehicle`."""

import warp as wp

from .launch_order import inputs_ready
from .vehicle import find_segment, rail_field, rail_weights, sample_uniform_table

wp.set_module_options({"enable_backward": False})

PI64 = wp.constant(wp.float64(3.141592653589793))

#: First contact-sample thread of :func:`vehicle_energy_terms`: the vehicle's DOF threads (10)
#: fill the first warp alone, so that the samples' searches do not diverge from them.
ENERGY_SAMPLE_OFFSET = wp.constant(32)


@wp.kernel
def vehicle_energy_terms(
    # Model:
    vehicle_inv_mass: wp.array(dtype=wp.float64),
    vehicle_stiffness: wp.array2d(dtype=wp.float64),
    vehicle_damping: wp.array2d(dtype=wp.float64),
    vehicle_gravity_force: wp.array(dtype=wp.float64),
    wheel_offset: wp.array(dtype=wp.float64),
    wheel_rail: wp.array(dtype=wp.int32),
    rail_top_x: wp.array(dtype=wp.float64),
    rail_top_node: wp.array(dtype=wp.int32),
    rail_top_start: wp.array(dtype=wp.int32),
    patch_length: wp.float64,
    irregularity_x0: wp.float64,
    irregularity_dx: wp.float64,
    irregularity_values: wp.array2d(dtype=wp.float64),
    # State in:
    node_u: wp.array(dtype=wp.vec3),
    node_v: wp.array(dtype=wp.vec3),
    node_v_next: wp.array(dtype=wp.vec3),
    vehicle_q_in: wp.array(dtype=wp.float64),
    vehicle_v_in: wp.array(dtype=wp.float64),
    vehicle_x_in: wp.array(dtype=wp.float64),
    vehicle_v_next: wp.array(dtype=wp.float64),
    # Control:
    vehicle_speed: wp.array(dtype=wp.float64),
    dt: wp.float64,
    # Scratch out:
    dof_terms: wp.array2d(dtype=wp.float64),
    contact_samples: wp.array2d(dtype=wp.float64),
):
    """The terms of :func:`accumulate_vehicle_energy`, one thread each (launch with dim
    ``ENERGY_SAMPLE_OFFSET`` + 4·contacts), so that the rail-top searches of the contacts run side
    by side instead of one after another in a single thread (benchmarks/NOTES.md §9).

    Threads 0–9, DOF i: ``dof_terms[i]`` = (½ m v_n², ½ q_i (Kq)_i, (C v_{n−1/2})_i v_n Δt,
    f_g,i v_n Δt), v_n the mean of the half-step velocities; threads 10 to
    ``ENERGY_SAMPLE_OFFSET`` − 1 idle, so that the DOF threads have a warp of their own. Threads
    ``ENERGY_SAMPLE_OFFSET`` + 4c + k, contact c: ``contact_samples[c, k]`` = the rail-top surface
    s = u_z + r [m] at x_c + VΔt/2 (k = 0) and at x_c − VΔt/2 (k = 1) at u_n, and the rail-top
    velocity [m/s] at x_c from v_{n−1/2} (k = 2) and v_{n+1/2} (k = 3). The four samples of a
    contact share a warp and run the same search code side by side (at x_c ± VΔt/2 or x_c; they
    may differ only in loop trip counts), branching only for the field they read, so the warp
    runs one search chain, not four one after another (§33)."""
    inputs_ready()  # programmatic launch: nothing is read before this
    t = wp.tid()
    n = vehicle_q_in.shape[0]
    if t < ENERGY_SAMPLE_OFFSET:
        if t < n:
            i = t
            vm = wp.float64(0.5) * (vehicle_v_in[i] + vehicle_v_next[i])
            kq = wp.float64(0.0)
            cv = wp.float64(0.0)
            for j in range(n):
                kq += vehicle_stiffness[i, j] * vehicle_q_in[j]
                cv += vehicle_damping[i, j] * vehicle_v_in[j]
            dof_terms[i, 0] = wp.float64(0.5) * vm * vm / vehicle_inv_mass[i]
            dof_terms[i, 1] = wp.float64(0.5) * vehicle_q_in[i] * kq
            dof_terms[i, 2] = cv * vm * dt
            dof_terms[i, 3] = vehicle_gravity_force[i] * vm * dt
        return
    c = (t - ENERGY_SAMPLE_OFFSET) // 4
    k = (t - ENERGY_SAMPLE_OFFSET) - 4 * c
    half = wp.float64(0.5) * vehicle_speed[0] * dt
    xc = vehicle_x_in[0] - wheel_offset[c]
    rail = wheel_rail[c]
    lo = rail_top_start[rail]
    hi = rail_top_start[rail + 1]
    x = xc
    if k == 0:
        x = xc + half
    elif k == 1:
        x = xc - half
    # the weights (one search), then the field of sample k
    seg, w, a, b, seg_a, seg_b = rail_weights(rail_top_x, lo, hi, x, patch_length)
    value = wp.float64(0.0)
    if k < 2:
        value = sample_uniform_table(irregularity_values, rail, irregularity_x0, irregularity_dx, x) + rail_field(
            rail_top_x, rail_top_node, node_u, seg, w, a, b, seg_a, seg_b, patch_length)
    elif k == 2:
        value = rail_field(rail_top_x, rail_top_node, node_v, seg, w, a, b, seg_a, seg_b, patch_length)
    else:
        value = rail_field(rail_top_x, rail_top_node, node_v_next, seg, w, a, b, seg_a, seg_b, patch_length)
    contact_samples[c, k] = value


@wp.kernel
def accumulate_vehicle_energy(
    # Scratch in (vehicle_energy_terms):
    dof_terms: wp.array2d(dtype=wp.float64),
    contact_samples: wp.array2d(dtype=wp.float64),
    # State in:
    vehicle_energy_in: wp.array(dtype=wp.float64),
    wheel_force: wp.array(dtype=wp.float64),
    wheel_delta: wp.array(dtype=wp.float64),
    # Control:
    dt: wp.float64,
    # State out:
    vehicle_energy_out: wp.array(dtype=wp.float64),
    wheel_force_out: wp.array(dtype=wp.float64),
    wheel_delta_out: wp.array(dtype=wp.float64),
):
    """Vehicle energies at t_n (launch with dim 1, after :func:`vehicle_energy_terms`): kinetic
    ½ Σ m v_n², suspension strain ½ qᵀKq, Hertz (2/5)·q·δ; and the increments over the step of
    the damper dissipation (C v_{n−1/2})·v_n Δt, gravity work f_g·v_n Δt and the contact work
    Σ q_c ṡ_c Δt, s_c = rail-top height under contact c (u_z interpolated + r): ṡ Δt =
    [s(x_c + VΔt/2) − s(x_c − VΔt/2)] at u_n (the point moving along the surface) + the weighted
    rail-top velocity v_n Δt (the surface moving). The terms are summed in a fixed order.
    Copies the contact forces of this step into the output state."""
    inputs_ready()  # programmatic launch: nothing is read before this
    kinetic = wp.float64(0.0)
    strain = wp.float64(0.0)
    damp = wp.float64(0.0)
    grav = wp.float64(0.0)
    for i in range(dof_terms.shape[0]):
        kinetic += dof_terms[i, 0]
        strain += dof_terms[i, 1]
        damp += dof_terms[i, 2]
        grav += dof_terms[i, 3]
    hertz = wp.float64(0.0)
    irr = wp.float64(0.0)
    for c in range(wheel_force.shape[0]):
        q = wheel_force[c]
        d = wheel_delta[c]
        wheel_force_out[c] = q
        wheel_delta_out[c] = d
        if q > wp.float64(0.0):
            hertz += wp.float64(0.4) * q * d
            # the rail under the contact moving (v_n = mean of the half steps, as the track's
            # integrator counts the same load's work), plus the contact point moving along it
            v_rail = wp.float64(0.5) * (contact_samples[c, 2] + contact_samples[c, 3])
            irr += q * (contact_samples[c, 0] - contact_samples[c, 1] + v_rail * dt)
    vehicle_energy_out[0] = kinetic
    vehicle_energy_out[1] = strain
    vehicle_energy_out[2] = hertz
    vehicle_energy_out[3] = vehicle_energy_in[3] + damp
    vehicle_energy_out[4] = vehicle_energy_in[4] + grav
    vehicle_energy_out[5] = vehicle_energy_in[5] + irr


@wp.func
def moving_load_position(x0: wp.float64, speed: wp.float64, ramp: wp.float64, t: wp.float64):
    """Load position [m] at time t [s]: speed rising as (1 − cos(πt/T))/2 over the ramp time T,
    then constant (T = 0: constant speed from t = 0)."""
    if ramp <= wp.float64(0.0):
        return x0 + speed * t
    if t < ramp:
        return x0 + wp.float64(0.5) * speed * (t - ramp / PI64 * wp.sin(PI64 * t / ramp))
    return x0 + speed * (t - wp.float64(0.5) * ramp)


@wp.kernel
def apply_moving_load(
    # Model:
    line_x: wp.array(dtype=wp.float64),
    line_node: wp.array(dtype=wp.int32),
    line_start: wp.array(dtype=wp.int32),
    line_force: wp.array(dtype=wp.vec3),
    x0: wp.float64,
    speed: wp.float64,
    ramp: wp.float64,
    # State in:
    time: wp.array(dtype=wp.float64),
    # State out:
    node_f_ext: wp.array(dtype=wp.vec3),
):
    """The load share ``line_force[l]`` [N] of line l at the moving position, split on the two
    bracketing nodes with linear weights (nothing beyond the line's ends). One thread per line."""
    inputs_ready()  # programmatic launch: nothing is read before this
    l = wp.tid()
    x = moving_load_position(x0, speed, ramp, time[0])
    lo = line_start[l]
    hi = line_start[l + 1]
    seg = find_segment(line_x, lo, hi, x)
    if seg >= 0:
        w = float((x - line_x[seg]) / (line_x[seg + 1] - line_x[seg]))
        f = line_force[l]
        wp.atomic_add(node_f_ext, int(line_node[seg]), (1.0 - w) * f)
        wp.atomic_add(node_f_ext, int(line_node[seg + 1]), w * f)
