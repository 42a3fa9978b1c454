"""Absorbing (quiet) boundary: Lysmer–Kuhlemeyer dashpots, optionally with springs.

Each boundary face with outward unit normal n and area A spreads to its four nodes the traction

    t = −ρ V_p (v·n) n − ρ V_s (v − (v·n) n) − k_n (w·n) n − k_t (w − (w·n) n),

w = u − u_ref, so a plane P or S wave leaving the body at normal incidence is absorbed exactly
(Lysmer & Kuhlemeyer, J. Eng. Mech. Div. 95 (1969) 859–877). This is what ABAQUS's infinite
elements do in a dynamic step. The optional springs (k_n, k_t [Pa/m], default 0) make it the
viscous-spring boundary; u_ref [m] is the state the springs hold (the preloaded one).
"""

import warp as wp

from .launch_order import inputs_ready

wp.set_module_options({"enable_backward": False})


@wp.kernel
def eval_absorbing_force(
    # Model:
    face_nodes: wp.array2d(dtype=wp.int32),
    face_normal: wp.array(dtype=wp.vec3),
    face_area: wp.array(dtype=float),
    face_impedance: wp.array(dtype=wp.vec2),
    face_spring: wp.array(dtype=wp.vec2),
    node_u_ref: wp.array(dtype=wp.vec3),
    # State in:
    node_u: wp.array(dtype=wp.vec3),
    node_v: wp.array(dtype=wp.vec3),
    face_energy_in: wp.array(dtype=wp.vec2d),
    face_damper_in: wp.array(dtype=wp.vec3),
    # Step scalars:
    dt: float,
    damping_on: int,
    # State out:
    face_energy_out: wp.array(dtype=wp.vec2d),
    face_damper_out: wp.array(dtype=wp.vec3),
    node_f: wp.array(dtype=wp.vec3),
):
    """Dashpot (and spring) forces of one face, a quarter to each node [N]; ``face_energy`` =
    (stored spring energy at u_n, accumulated dashpot dissipation) [J]. The dashpot force of
    each corner (``face_damper``, 4 per face) works on v_n = (v_{n−1/2} + v_{n+1/2})/2: half of
    its work is booked in its step, half in the next."""
    inputs_ready()  # programmatic launch: nothing is read before this
    k = wp.tid()
    n = face_normal[k]
    quarter = 0.25 * face_area[k]
    imp = face_impedance[k] * float(damping_on)
    spr = face_spring[k]
    diss = float(0.0)
    stored = float(0.0)
    for j in range(4):
        i = face_nodes[k, j]
        v = node_v[i]
        w = node_u[i] - node_u_ref[i]
        vn = wp.dot(v, n) * n
        wn = wp.dot(w, n) * n
        fd = -quarter * (imp[0] * vn + imp[1] * (v - vn))
        fs = -quarter * (spr[0] * wn + spr[1] * (w - wn))
        wp.atomic_add(node_f, i, fd + fs)
        if face_energy_out.shape[0] > 0:
            diss -= 0.5 * wp.dot(fd + face_damper_in[4 * k + j], v) * dt
            face_damper_out[4 * k + j] = fd
        stored -= 0.5 * wp.dot(fs, w)
    if face_energy_out.shape[0] > 0:
        face_energy_out[k] = wp.vec2d(wp.float64(stored), face_energy_in[k][1] + wp.float64(diss))
