"""Assumed-strain ("enhanced") hourglass resultants of the one-point hexahedron (device code).

The per-element stiffness is precomputed on the host (``warptrack/hourglass.py``, which documents
the formulation: Belytschko & Bindeman 1993, Puso 2000) as seven 3 × 3 blocks K_αβ [N/m] of the
12 × 12 matrix in the generalized hourglass coordinates q_α = Σ_I γ_αI u_I [m]:
slots 0..6 = K_00, K_11, K_22, K_01, K_02, K_12, K_33 (K_βα = K_αβᵀ; the ξηζ mode 3 is uncoupled).
"""

import warp as wp

wp.set_module_options({"enable_backward": False})


@wp.func
def enhanced_resultants(
    class_hourglass_enhanced: wp.array2d(dtype=wp.mat33),
    c: int,
    q0: wp.vec3,
    q1: wp.vec3,
    q2: wp.vec3,
    q3: wp.vec3,
):
    """Hourglass resultants Q_α = Σ_β K_αβ q_β [N] of element class ``c`` and the stored energy ½ q·Q [J]."""
    k00 = class_hourglass_enhanced[c, 0]
    k11 = class_hourglass_enhanced[c, 1]
    k22 = class_hourglass_enhanced[c, 2]
    k01 = class_hourglass_enhanced[c, 3]
    k02 = class_hourglass_enhanced[c, 4]
    k12 = class_hourglass_enhanced[c, 5]
    k33 = class_hourglass_enhanced[c, 6]
    Q0 = k00 * q0 + k01 * q1 + k02 * q2
    # K_βα q = q Kαβ (row vector times matrix): no transposes formed
    Q1 = q0 * k01 + k11 * q1 + k12 * q2
    Q2 = q0 * k02 + q1 * k12 + k22 * q2
    Q3 = k33 * q3
    energy = 0.5 * (wp.dot(q0, Q0) + wp.dot(q1, Q1) + wp.dot(q2, Q2) + wp.dot(q3, Q3))
    return Q0, Q1, Q2, Q3, energy


@wp.func
def enhanced_mean_diagonal(class_hourglass_enhanced: wp.array2d(dtype=wp.mat33), c: int):
    """Mean diagonal entry of the 12 × 12 assumed-strain stiffness [N/m] of class ``c``: the arm
    stiffness used to account the energy of relaxing hourglass resultants (an approximation)."""
    t = (wp.trace(class_hourglass_enhanced[c, 0]) + wp.trace(class_hourglass_enhanced[c, 1])
         + wp.trace(class_hourglass_enhanced[c, 2]) + wp.trace(class_hourglass_enhanced[c, 6]))
    return t / 12.0
