"""One-point (centroid) 8-node hexahedron: small-strain stress, Prony history, bulk viscosity and
Flanagan–Belytschko hourglass control, accumulated into nodal forces.

Geometry is precomputed on the host (small strain keeps it fixed): the mean gradient vectors
b_I = (1/V)∫∂N_I/∂x dV [1/m], the hourglass moments y_α = Σ_I h_αI x_I [m] and the volume V [m³].
The hourglass vectors γ_αI = h_αI − y_α·b_I [-] (h_α the ±1 base vectors, HEX_HOURGLASS_BASE)
are not stored: with G = Σ_I u_I ⊗ b_I,

    ε = sym G,    q_α = Σ_I γ_αI u_I = Σ_I h_αI u_I − G y_α,
    f_I^int = V σ b_I + Σ_α Q_α γ_αI = (V σ − Σ_α Q_α ⊗ y_α) b_I + Σ_α h_αI Q_α,

so a corner costs its b_I and signed sums (taken in pairs, HOURGLASS_PAIRS) instead of four
loaded γ values (benchmarks/NOTES.md §35).

Q_α [N] is the hourglass resultant of mode α: Q_α = k_hg q_α (stiffness form), Q_α = c_hg q̇_α
(viscous form) or Q_α = Σ_β K_αβ q_β (enhanced: assumed-strain physical stabilisation,
K from the element's geometry and material, no coefficient; ``warptrack/hourglass.py``).
References: Flanagan & Belytschko, IJNME 17 (1981) 679–706; Belytschko, Liu & Moran, *Nonlinear
Finite Elements*, §8.4; Belytschko & Bindeman, CMAME 105 (1993) 225–260; Puso, IJNME 49 (2000)
1029–1064.
"""

import warp as wp

from .hourglass import enhanced_mean_diagonal, enhanced_resultants
from .launch_order import inputs_ready

wp.set_module_options({"enable_backward": False})

vec6 = wp.types.vector(length=6, dtype=wp.float32)

HOURGLASS_STIFFNESS = wp.constant(0)
HOURGLASS_VISCOUS = wp.constant(1)
HOURGLASS_ENHANCED = wp.constant(2)
HOURGLASS_NONE = wp.constant(3)

RELAX_ALL = wp.constant(0)
RELAX_DEVIATORIC = wp.constant(1)

#: Flanagan–Belytschko hourglass base vectors h_α = (ξη, ηζ, ζξ, ξηζ) at the C3D8 corners, row I
#: = corner I (the host's warptrack.mesh.HEX_HOURGLASS_BASE, transposed; a test checks they agree).
HEX_HOURGLASS_SIGNS = (
    (1.0, 1.0, 1.0, -1.0),
    (-1.0, 1.0, -1.0, 1.0),
    (1.0, -1.0, -1.0, -1.0),
    (-1.0, -1.0, 1.0, 1.0),
    (1.0, -1.0, -1.0, 1.0),
    (-1.0, -1.0, 1.0, -1.0),
    (1.0, 1.0, 1.0, 1.0),
    (-1.0, 1.0, -1.0, -1.0),
)
#: The table in pairs (the kernels' form), row I = (h_0I, [h_1I = h_0I], h_2I, [h_3I = h_2I])
#: with [·] 1 or 0: a corner adds ±u_I to one of the two sums S = Σ_{h_0=h_1} h_0 u, T = Σ_{h_0≠h_1} h_0 u
#: (q_0 = S + T, q_1 = S − T) and to one of U, V (q_2 = U + V, q_3 = U − V): 6 additions instead
#: of 12; its hourglass force is h_0I (Q_0 ± Q_1) + h_2I (Q_2 ± Q_3), two vector additions
#: instead of four. The selects on the table's constants fold away in the unrolled loops.
HOURGLASS_PAIRS = wp.constant(wp.types.matrix(shape=(8, 4), dtype=wp.float32)(
    *[x for h in HEX_HOURGLASS_SIGNS for x in (h[0], float(h[1] == h[0]), h[2], float(h[3] == h[2]))]))

#: below this Δt/τ the Prony factor (τ/Δt)(1 − e^(−Δt/τ)) is evaluated by its Taylor series
PRONY_SERIES_LIMIT = wp.constant(1.0e-3)


@wp.func
def sym_to_vec6(s: wp.mat33) -> vec6:
    """Symmetric tensor -> (xx, yy, zz, yz, xz, xy)."""
    return vec6(s[0, 0], s[1, 1], s[2, 2], s[1, 2], s[0, 2], s[0, 1])


@wp.func
def vec6_to_sym(v: vec6) -> wp.mat33:
    return wp.mat33(v[0], v[5], v[4], v[5], v[1], v[3], v[4], v[3], v[2])


@wp.func
def isotropic_stress(eps: wp.mat33, lam: float, mu: float) -> wp.mat33:
    """σ = λ tr(ε) I + 2 μ ε [Pa]."""
    return lam * wp.trace(eps) * wp.identity(n=3, dtype=float) + 2.0 * mu * eps


@wp.func
def deviator(s: wp.mat33) -> wp.mat33:
    return s - (wp.trace(s) / 3.0) * wp.identity(n=3, dtype=float)


@wp.func
def compliance_energy(h: wp.mat33, g_mu: float, g_bulk: float) -> float:
    """h : C⁻¹ : h for an isotropic C with shear modulus g_mu and bulk modulus g_bulk [Pa·(unit)²]."""
    s = deviator(h)
    tr = wp.trace(h)
    return wp.ddot(s, s) / (2.0 * g_mu) + tr * tr / (9.0 * g_bulk)


@wp.func
def prony_factor(x: float) -> float:
    """(1 − e^(−x)) / x, with x = Δt/τ."""
    if x < PRONY_SERIES_LIMIT:
        return 1.0 - 0.5 * x + x * x / 6.0
    return (1.0 - wp.exp(-x)) / x


@wp.func
def add_pairs(hp: wp.vec4, x: wp.vec3, s01: wp.vec3, t01: wp.vec3, s23: wp.vec3, t23: wp.vec3):
    """The pair sums (HOURGLASS_PAIRS) with corner row ``hp`` of value ``x`` added."""
    x01 = hp[0] * x
    x23 = hp[2] * x
    return (wp.where(hp[1] > 0.0, s01 + x01, s01), wp.where(hp[1] > 0.0, t01, t01 + x01),
            wp.where(hp[3] > 0.0, s23 + x23, s23), wp.where(hp[3] > 0.0, t23, t23 + x23))


def hex8_force_kernel(prony: bool, hourglass: int, energy: bool, consecutive: bool, *, gather: bool,
                      remainder: bool, packed: bool):
    """The element-force kernel specialised at compile time (``wp.static``) for one element group
    and step kind: ``prony`` (the group's material has Prony terms), ``hourglass`` (a
    HOURGLASS_* mode) and ``energy`` (energies, dissipation and the bulk-viscosity pressure are
    accounted); ``consecutive``: the group's ids are consecutive, and the kernel numbers its
    elements from ``hex_first`` instead of reading ``hex_ids`` (one dependent load less; a
    branch on the list's length instead made the Prony variant take 168 registers, not 128);
    ``gather``: the corner forces are written to ``hex_force_out`` (else added, negated,
    atomically to ``node_f``); ``remainder``: ``node_u_lo`` holds the displacement's remainder
    (else it is not read); ``packed``: u, its remainder and v are read from the rows of
    ``node_kinematics`` (3, N), one address computation per corner instead of three (Warp indexes
    each array with its own runtime stride and negative-index wrap). The kernel does not check
    the arrays against these keys: the caller derives them from the arrays
    (``warptrack.solver.eval_hex8_forces``). As runtime branches, ``gather`` and ``remainder``
    kept both paths' code and registers (the enhanced Prony variant took 145 registers instead
    of 128; benchmarks/NOTES.md §35).
    A variant carries only the arithmetic and the live values its case needs, so it
    uses fewer registers (more threads in flight) than one kernel with every branch
    (benchmarks/NOTES.md §9; capping them spills and was slower, §34). Variants are made on
    first use and cached; each is its own Warp module (compiled once, then loaded from the
    kernel cache)."""
    key = (bool(prony), int(hourglass), bool(energy), bool(consecutive), bool(gather), bool(remainder),
           bool(packed))
    kernel = _VARIANTS.get(key)
    if kernel is None:
        kernel = _VARIANTS[key] = _make_hex8_force_kernel(*key)
    return kernel


_VARIANTS = {}


def _make_hex8_force_kernel(PRONY: bool, HOURGLASS: int, ENERGY: bool, CONSECUTIVE: bool = False,
                            GATHER: bool = True, REMAINDER: bool = True, PACKED: bool = False):
    RATES = PRONY or HOURGLASS == HOURGLASS_VISCOUS  # the hourglass rates are needed
    RELAX_HG = PRONY and (HOURGLASS == HOURGLASS_STIFFNESS or HOURGLASS == HOURGLASS_ENHANCED)
    STIFFNESS = HOURGLASS == HOURGLASS_STIFFNESS
    VISCOUS = HOURGLASS == HOURGLASS_VISCOUS
    ENHANCED = HOURGLASS == HOURGLASS_ENHANCED

    @wp.kernel(enable_backward=False, module="unique")
    def eval_hex8_force(
        hex_ids: wp.array(dtype=wp.int32),
        hex_first: int,
        # Model:
        hex_nodes: wp.array2d(dtype=wp.int32),
        hex_class: wp.array(dtype=wp.int32),
        hex_prony_offset: wp.array(dtype=wp.int32),
        class_b: wp.array2d(dtype=wp.vec3),
        class_hourglass_x: wp.array2d(dtype=wp.vec3),
        class_volume: wp.array(dtype=float),
        class_length: wp.array(dtype=float),
        class_material: wp.array(dtype=wp.int32),
        class_hourglass: wp.array(dtype=float),
        class_hourglass_enhanced: wp.array2d(dtype=wp.mat33),
        material_lambda: wp.array(dtype=float),
        material_mu: wp.array(dtype=float),
        material_density: wp.array(dtype=float),
        material_wave_speed: wp.array(dtype=float),
        material_prony_start: wp.array(dtype=wp.int32),
        material_prony_count: wp.array(dtype=wp.int32),
        material_relax: wp.array(dtype=wp.int32),
        prony_g: wp.array(dtype=float),
        prony_tau: wp.array(dtype=float),
        prony_stride: int,
        # State in:
        node_u: wp.array(dtype=wp.vec3),
        node_u_lo: wp.array(dtype=wp.vec3),
        node_v: wp.array(dtype=wp.vec3),
        node_kinematics: wp.array2d(dtype=wp.vec3),
        hex_prony_in: wp.array(dtype=vec6),
        hex_dissipation_in: wp.array(dtype=wp.vec3d),
        hex_bulk_pressure_in: wp.array(dtype=float),
        # Control / step scalars:
        dt: float,
        increment_scale: float,
        bulk_linear: float,
        bulk_quadratic: float,
        dynamic: int,
        # State out:
        hex_prony_out: wp.array(dtype=vec6),
        hex_energy_out: wp.array(dtype=wp.vec2),
        hex_dissipation_out: wp.array(dtype=wp.vec3d),
        hex_bulk_pressure_out: wp.array(dtype=float),
        hex_stress_out: wp.array(dtype=vec6),
        hex_force_out: wp.array2d(dtype=wp.vec3),
        node_f: wp.array(dtype=wp.vec3),
    ):
        """Internal force of hexahedron ``hex_ids[tid]`` (``hex_first`` + tid in a CONSECUTIVE
        variant, where ``hex_ids`` is not read) [N]: its negation, the reaction on the nodes, is
        written per element corner to ``hex_force_out`` (8, M: corner-major, so that
        neighbouring threads write neighbouring entries) in a GATHER variant (the integrator
        gathers it per node: deterministic, no atomics), otherwise added atomically to ``node_f``.

        ``node_u_lo`` is the displacement's float32 remainder (State.node_u_lo; REMAINDER) or
        empty (not read). In a PACKED variant ``node_kinematics`` rows 0, 1, 2 are ``node_u``,
        ``node_u_lo`` and ``node_v`` (State.packed_kinematics) and are read instead.
        ``node_v`` is the velocity v_{n-1/2} [m/s] in a dynamic step (the strain increment is
        ``increment_scale`` = Δt times its strain rate); in a quasi-static step it holds the
        displacement increment [m] and ``increment_scale`` is 1, ``dynamic`` 0 (no rate terms).
        ``dt`` [s] is the time increment of the Prony recursion. With ENERGY:
        ``hex_energy_out`` = (stored strain energy, stored hourglass energy) [J];
        ``hex_bulk_pressure`` = the bulk-viscosity pressure of the step [Pa] (its work is counted
        half in this step and half in the next, on v_n; not kept if the array is empty);
        ``hex_dissipation_out`` += (bulk viscosity, Prony, viscous hourglass) dissipation [J].
        """
        inputs_ready()  # programmatic launch: nothing is read before this
        e = int(0)
        if wp.static(CONSECUTIVE):  # the ids are hex_first, hex_first + 1, …: no list to read
            e = hex_first + wp.tid()
        else:
            e = hex_ids[wp.tid()]
        c = hex_class[e]  # elements of identical geometry and material share one class
        mat = class_material[c]
        lam = material_lambda[mat]
        mu = material_mu[mat]
        vol = class_volume[c]

        grad_u = wp.mat33(0.0)
        grad_v = wp.mat33(0.0)
        div_v = wp.vec3(0.0)  # the diagonal of grad_v, when the rest is not needed
        # pair sums of h_αI u_I (HOURGLASS_PAIRS): q_0 = S + T, q_1 = S − T, q_2 = U + V, q_3 = U − V
        s01 = wp.vec3(0.0)
        t01 = wp.vec3(0.0)
        s23 = wp.vec3(0.0)
        t23 = wp.vec3(0.0)
        sd01 = wp.vec3(0.0)  # and of h_αI v_I
        td01 = wp.vec3(0.0)
        sd23 = wp.vec3(0.0)
        td23 = wp.vec3(0.0)
        # displacements relative to corner 0 (Σ b_a = Σ γ_a = 0: a rigid translation drops out):
        # the float32 difference of nearby values is exact, and with the integrator's remainders it
        # resolves the deformation of a small stiff cell riding on a millimetre settlement, where
        # Σ u_a ⊗ b_a of the absolute values would round the translation into stress noise
        n0 = hex_nodes[e, 0]
        u_0 = wp.vec3(0.0)
        lo_0 = wp.vec3(0.0)
        if wp.static(PACKED):
            u_0 = node_kinematics[0, n0]
            if wp.static(REMAINDER):
                lo_0 = node_kinematics[1, n0]
        else:
            u_0 = node_u[n0]
            if wp.static(REMAINDER):
                lo_0 = node_u_lo[n0]
        for a in range(8):
            n = hex_nodes[e, a]
            v = wp.vec3(0.0)
            if wp.static(PACKED):
                v = node_kinematics[2, n]
            else:
                v = node_v[n]
            b = class_b[c, a]
            hp = HOURGLASS_PAIRS[a]  # compile-time constants in the unrolled loop
            if a > 0:  # a constant: corner 0's relative displacement is zero and adds nothing
                u = wp.vec3(0.0)
                if wp.static(PACKED):
                    u = node_kinematics[0, n] - u_0
                    if wp.static(REMAINDER):
                        u += node_kinematics[1, n] - lo_0
                else:
                    u = node_u[n] - u_0
                    if wp.static(REMAINDER):
                        u += node_u_lo[n] - lo_0
                grad_u += wp.outer(u, b)
                s01, t01, s23, t23 = add_pairs(hp, u, s01, t01, s23, t23)
            if wp.static(RATES):
                grad_v += wp.outer(v, b)
                sd01, td01, sd23, td23 = add_pairs(hp, v, sd01, td01, sd23, td23)
            else:
                div_v += wp.cw_mul(v, b)
        # q_α = Σ h_αI u_I − G y_α (the linear part of the field removed: γ_α ⟂ every linear field)
        y0 = class_hourglass_x[c, 0]
        y1 = class_hourglass_x[c, 1]
        y2 = class_hourglass_x[c, 2]
        y3 = class_hourglass_x[c, 3]
        q0 = (s01 + t01) - grad_u * y0
        q1 = (s01 - t01) - grad_u * y1
        q2 = (s23 + t23) - grad_u * y2
        q3 = (s23 - t23) - grad_u * y3
        qd0 = wp.vec3(0.0)
        qd1 = wp.vec3(0.0)
        qd2 = wp.vec3(0.0)
        qd3 = wp.vec3(0.0)
        if wp.static(RATES):
            qd0 = (sd01 + td01) - grad_v * y0
            qd1 = (sd01 - td01) - grad_v * y1
            qd2 = (sd23 + td23) - grad_v * y2
            qd3 = (sd23 - td23) - grad_v * y3

        eps = 0.5 * (grad_u + wp.transpose(grad_u))
        evol = div_v[0] + div_v[1] + div_v[2]  # volumetric strain rate [1/s] (or increment, static)
        if wp.static(RATES):
            evol = wp.trace(grad_v)
        sigma0 = isotropic_stress(eps, lam, mu)
        energy_strain = float(0.0)
        diss_prony = float(0.0)
        sigma = sigma0
        count = int(0)
        if wp.static(PRONY):
            rate = 0.5 * (grad_v + wp.transpose(grad_v))  # strain rate [1/s] (or increment, static)
            count = material_prony_count[mat]
            start = material_prony_start[mat]
            relax = material_relax[mat]
            bulk = lam + 2.0 * mu / 3.0
            dsig0 = isotropic_stress(rate * increment_scale, lam, mu)
            if relax == RELAX_DEVIATORIC:
                dsig0 = deviator(dsig0)
            gsum = float(0.0)
            hsum = wp.mat33(0.0)
            p = hex_prony_offset[e]
            for i in range(count):
                gi = prony_g[start + i]
                x = dt / prony_tau[start + i]
                slot = i * prony_stride + p
                h = wp.exp(-x) * vec6_to_sym(hex_prony_in[slot]) + gi * prony_factor(x) * dsig0
                hex_prony_out[slot] = sym_to_vec6(h)
                hsum += h
                gsum += gi
                if wp.static(ENERGY):
                    if gi > 0.0:
                        w = compliance_energy(h, gi * mu, gi * bulk)
                        energy_strain += 0.5 * w * vol
                        diss_prony += w * vol * dt / prony_tau[start + i]
            if relax == RELAX_DEVIATORIC:
                sigma = (sigma0 - deviator(sigma0)) + (1.0 - gsum) * deviator(sigma0) + hsum
                if wp.static(ENERGY):
                    energy_strain += 0.5 * wp.ddot(sigma0 - deviator(sigma0), eps) * vol
                    energy_strain += 0.5 * (1.0 - gsum) * wp.ddot(deviator(sigma0), eps) * vol
            else:
                sigma = (1.0 - gsum) * sigma0 + hsum
                if wp.static(ENERGY):
                    energy_strain += 0.5 * (1.0 - gsum) * wp.ddot(sigma0, eps) * vol
        elif wp.static(ENERGY):
            energy_strain = 0.5 * wp.ddot(sigma0, eps) * vol

        # bulk viscosity (ABAQUS/Explicit form): linear always, quadratic only in compression
        diss_bulk = float(0.0)
        if dynamic != 0:
            rho = material_density[mat]
            cd = material_wave_speed[mat]
            le = class_length[c]
            pbv = bulk_linear * rho * cd * le * evol
            if evol < 0.0:
                pbv -= rho * (bulk_quadratic * le * evol) * (bulk_quadratic * le * evol)
            sigma += pbv * wp.identity(n=3, dtype=float)
            # the work of step n's viscous force is counted on v_n = (v_{n-1/2} + v_{n+1/2})/2, as
            # the integrator counts work: half now (on v_{n-1/2}), half at the next step (the
            # pressure is kept). A one-sided count p(v_{n-1/2})·v_{n-1/2} books energy that a mode
            # near the highest frequency (v flipping sign each step) never gives up.
            if wp.static(ENERGY):
                if hex_bulk_pressure_out.shape[0] > 0:
                    diss_bulk = 0.5 * (pbv + hex_bulk_pressure_in[e]) * evol * vol * dt
                    hex_bulk_pressure_out[e] = pbv

        # hourglass resultants
        Q0 = wp.vec3(0.0)
        Q1 = wp.vec3(0.0)
        Q2 = wp.vec3(0.0)
        Q3 = wp.vec3(0.0)
        energy_hg = float(0.0)
        diss_hg = float(0.0)
        khg = class_hourglass[c]
        if wp.static(STIFFNESS):
            Q0 = khg * q0
            Q1 = khg * q1
            Q2 = khg * q2
            Q3 = khg * q3
            if wp.static(ENERGY):
                energy_hg = 0.5 * khg * (wp.dot(q0, q0) + wp.dot(q1, q1) + wp.dot(q2, q2) + wp.dot(q3, q3))
        if wp.static(VISCOUS):
            if dynamic != 0:
                Q0 = khg * qd0
                Q1 = khg * qd1
                Q2 = khg * qd2
                Q3 = khg * qd3
                if wp.static(ENERGY):
                    diss_hg = khg * (wp.dot(qd0, qd0) + wp.dot(qd1, qd1) + wp.dot(qd2, qd2) + wp.dot(qd3, qd3)) * dt
        if wp.static(ENHANCED):
            # assumed-strain (physical) stiffness K_αβ from geometry and material, see kernels/hourglass.py
            Q0, Q1, Q2, Q3, energy_hg = enhanced_resultants(class_hourglass_enhanced, c, q0, q1, q2, q3)

        # a Prony material relaxes its hourglass resultants like its stress: the same recursion on
        # the increments dQ = K dq, kept in the element's history slots after its stress terms
        if wp.static(RELAX_HG):
            start = material_prony_start[mat]
            p = hex_prony_offset[e]
            dQ0 = khg * (increment_scale * qd0)
            dQ1 = khg * (increment_scale * qd1)
            dQ2 = khg * (increment_scale * qd2)
            dQ3 = khg * (increment_scale * qd3)
            k_arm = khg  # arm stiffness for the energy account (exact for the stiffness form)
            if wp.static(ENHANCED):
                dQ0, dQ1, dQ2, dQ3, unused = enhanced_resultants(
                    class_hourglass_enhanced, c, increment_scale * qd0, increment_scale * qd1,
                    increment_scale * qd2, increment_scale * qd3)
                k_arm = enhanced_mean_diagonal(class_hourglass_enhanced, c)
            gsum_hg = float(0.0)
            H0 = wp.vec3(0.0)
            H1 = wp.vec3(0.0)
            H2 = wp.vec3(0.0)
            H3 = wp.vec3(0.0)
            arm_energy = float(0.0)
            arm_diss = float(0.0)
            for i in range(count):
                gi = prony_g[start + i]
                x = dt / prony_tau[start + i]
                decay = wp.exp(-x)
                fac = gi * prony_factor(x)
                slot_a = (count + 2 * i) * prony_stride + p
                slot_b = slot_a + prony_stride
                ha = hex_prony_in[slot_a]
                hb = hex_prony_in[slot_b]
                h0 = decay * wp.vec3(ha[0], ha[1], ha[2]) + fac * dQ0
                h1 = decay * wp.vec3(ha[3], ha[4], ha[5]) + fac * dQ1
                h2 = decay * wp.vec3(hb[0], hb[1], hb[2]) + fac * dQ2
                h3 = decay * wp.vec3(hb[3], hb[4], hb[5]) + fac * dQ3
                hex_prony_out[slot_a] = vec6(h0[0], h0[1], h0[2], h1[0], h1[1], h1[2])
                hex_prony_out[slot_b] = vec6(h2[0], h2[1], h2[2], h3[0], h3[1], h3[2])
                H0 += h0
                H1 += h1
                H2 += h2
                H3 += h3
                gsum_hg += gi
                if wp.static(ENERGY):
                    if gi > 0.0:
                        w = (wp.dot(h0, h0) + wp.dot(h1, h1) + wp.dot(h2, h2) + wp.dot(h3, h3)) / (gi * k_arm)
                        arm_energy += 0.5 * w
                        arm_diss += w * dt / prony_tau[start + i]
            Q0 = (1.0 - gsum_hg) * Q0 + H0
            Q1 = (1.0 - gsum_hg) * Q1 + H1
            Q2 = (1.0 - gsum_hg) * Q2 + H2
            Q3 = (1.0 - gsum_hg) * Q3 + H3
            if wp.static(ENERGY):
                energy_hg = (1.0 - gsum_hg) * energy_hg + arm_energy
                diss_hg += arm_diss

        # −f_I = (Σ_α Q_α ⊗ y_α − V σ) b_I − Σ_α h_αI Q_α: the element's reaction on its nodes,
        # formed negated (the sign folds into the table's constants instead of 24 negations)
        P = (wp.outer(Q0, y0) + wp.outer(Q1, y1) + wp.outer(Q2, y2) + wp.outer(Q3, y3)) - vol * sigma
        A01 = Q0 + Q1
        B01 = Q0 - Q1
        A23 = Q2 + Q3
        B23 = Q2 - Q3
        for a in range(8):
            hp = HOURGLASS_PAIRS[a]
            f = P * class_b[c, a] - (hp[0] * wp.where(hp[1] > 0.0, A01, B01) + hp[2] * wp.where(hp[3] > 0.0, A23, B23))
            if wp.static(GATHER):
                hex_force_out[a, e] = f  # summed per node by the integrator (no atomics)
            else:
                wp.atomic_add(node_f, hex_nodes[e, a], f)

        if wp.static(ENERGY):
            hex_energy_out[e] = wp.vec2(energy_strain, energy_hg)
            hex_dissipation_out[e] = hex_dissipation_in[e] + wp.vec3d(
                wp.float64(diss_bulk), wp.float64(diss_prony), wp.float64(diss_hg)
            )
        if hex_stress_out.shape[0] > 0:
            hex_stress_out[e] = sym_to_vec6(sigma)

    return eval_hex8_force
