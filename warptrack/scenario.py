"""The paper's scenario: a CRTS I track model, the 10-DOF vehicle at speed over a random
irregularity, probes at the 4th fastener of the middle slab, and the post-processing of the
histories into the maxima of Table 8.

Conventions of the outputs (all train-induced, relative to the track under self-weight, as a
field measurement sees them; downward displacement and compressive stress positive):

- ``rail_displacement_mm``, ``slab_displacement_mm``, ``ca_mortar_displacement_mm``,
  ``base_displacement_mm``: max of −Δu_z at the rail foot, slab top, CA mortar top and base top
  under the probe fastener [mm]. The rail is measured at its foot (where field displacement
  transducers sit): the rail-top node directly under the wheel also carries the local
  indentation of a concentrated nodal load on a solid, which grows without bound as the rail
  mesh is refined (about +1.5 % per halving of the rail cells, docs/static_convergence_cpu.json)
  and which the Hertz spring already represents.
- ``rail_head_displacement_mm``: the same at the rail-top centreline node (includes that
  mesh-dependent indentation; for comparison with models that report the rail top) [mm].
- ``ca_mortar_compression_mm``: max of Δu_z(bottom) − Δu_z(top) of the CA mortar there [mm].
- ``ca_mortar_stress_kPa``: max of −Δσ_zz of the CA mortar at mid-depth under the fastener, at
  that fixed point (the recovered value of :func:`~warptrack.track.probes.point_stress_weights`)
  [kPa].
- ``ca_mortar_element_stress_kPa``: the same of the CA mortar element under the fastener (its
  one-point value, at its centroid, which moves with the mesh) [kPa].
- ``ca_mortar_acceleration_g``: max |a_z| of the CA mortar top [g], a = dv/dt at the record
  interval, low-pass filtered at :data:`ACCELERATION_CUTOFF_HZ` (zero phase).
- ``fastener_force_kN``: max vertical force of the probe fastener (sum over its node pairs) [kN].
- ``wheel_rail_force_kN``: max wheel–rail contact force over all wheels [kN] (total, not relative).
- ``car_body_acceleration_m_s2``: max |car-body vertical acceleration| [m/s²] (same filter).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np

from .case import Case, CaseError
from .model import Control
from .runner import ProbeSet
from .solver import ExplicitSolver, SolverConfig, static_solve_residual

#: accelerations are filtered at this frequency [Hz]: above the ~100 Hz the irregularity band
#: excites at 350 km/h and the fastener-passing frequency (≤ 155 Hz), below the mesh's cut-off.
ACCELERATION_CUTOFF_HZ = 500.0
GRAVITY = 9.81
#: the leading wheelset starts this far before the probe fastener [m] (the static deflection
#: under a wheel decays over ~1/β ≈ 0.8 m, so the probe starts unloaded)
START_BEFORE_PROBE = 4.0
#: the run ends when the last wheelset of the window is this far past the probe [m]
END_AFTER_PROBE = 3.0
#: the leading wheelset stays at least this far before the model's far end [m]
END_MARGIN = 1.0
#: the probe is this fastener (1-based) of the middle slab (the paper's instrumented fastener)
PROBE_FASTENER = 4

SUMMARY_KEYS = ("rail_displacement_mm", "slab_displacement_mm", "ca_mortar_displacement_mm",
                "ca_mortar_compression_mm", "ca_mortar_stress_kPa", "ca_mortar_acceleration_g",
                "base_displacement_mm", "fastener_force_kN", "wheel_rail_force_kN",
                "car_body_acceleration_m_s2", "rail_head_displacement_mm", "ca_mortar_element_stress_kPa")


@dataclass
class Scenario:
    """A built case: model, solver, vehicle coupling, probes and the run's length."""

    case: Case
    model: object
    info: object
    solver: ExplicitSolver
    control: Control
    vehicle: object
    probe: object
    profile: object
    probes: ProbeSet
    extras: list
    x_lead_start: float
    x_lead_end: float
    dt: float
    steps: int
    vehicle_params: object = None
    build_s: float = 0.0


def _slabs_for(geometry, x_last: float, rail_start: float) -> int:
    """Smallest odd slab count that keeps a wheelset starting at x_last [m] on the model (the
    probe slab is the middle one, so every extra pair of slabs moves the start by one slab pitch)."""
    pitch = geometry.slab_length + geometry.slab_gap
    pairs = math.ceil((rail_start - x_last) / pitch)
    return geometry.slab_count + 2 * pairs


def check_duration(case: Case, geometry) -> None:
    """Refuse a ``run.duration_s`` that carries the leading wheelset off the model's far end
    (beyond it the wheel would meet a rigid rail and the end of the irregularity sample), naming
    the longest duration this case allows and the slab count a longer one needs."""
    if case.duration <= 0:
        return
    x_probe = float(geometry.fastener_x[(case.slabs + 1) // 2 - 1, PROBE_FASTENER - 1])
    x_end = x_probe - START_BEFORE_PROBE + case.speed * case.duration
    x_max = geometry.length - END_MARGIN
    if x_end > x_max:
        longest = (x_max - x_probe + START_BEFORE_PROBE) / case.speed
        slabs = geometry.slab_count + 2 * math.ceil((x_end - x_max) / geometry.slab_pitch)
        raise CaseError(
            f"run.duration_s = {case.duration!r} is outside the allowed range [0, {longest:.4f}] s for this "
            f"case: the leading wheelset would run to x = {x_end:.2f} m, past the model's far end "
            f"({geometry.length:.2f} m less {END_MARGIN} m); use a shorter run or more slabs "
            f"(track.slabs >= {slabs})")


def build_scenario(case: Case) -> Scenario:
    """Build the track model, attach the vehicle, define the probes and the run length."""
    import time

    from .coupling import RailTopLine, VehicleCoupling
    from .irregularity import FraPsd, Profile
    from .track.geometry import TrackGeometry
    from .track.materials import track_materials
    from .track.model import TrackOptions, build_track_model
    from .track.probes import ca_mortar_profile, paper_probe
    from .vehicle import VehicleParams, wheel_offsets

    t0 = time.perf_counter()
    geometry = case.track_geometry()
    check_duration(case, geometry)  # before the build: it costs nothing, the build may cost minutes
    materials = track_materials(case.temperature)
    options = TrackOptions(half_model=case.model_width == "half",
                           fastener_vertical_stiffness=case.fastener_stiffness,
                           fastener_vertical_damping=case.fastener_damping,
                           fastener_model=case.fastener_model, tie_penalty=case.tie_penalty)
    model, info = build_track_model(geometry, materials, case.mesh_preset(), case.device, options)
    params = VehicleParams(form="half" if case.model_width == "half" else "full")
    rails = [RailTopLine(x=np.asarray(r.x, float), node=np.asarray(r.nodes)) for r in info.rails]
    offsets = wheel_offsets(params)
    probe_slab = (case.slabs + 1) // 2
    probe = paper_probe(model, info, slab=probe_slab, fastener=PROBE_FASTENER)
    # wheelsets behind the model's first end meet a rigid rail (no load on the track)
    last = float(offsets.max()) if case.window == "full" else 2.0 * params.half_wheelbase
    x_lead_start = probe.x - START_BEFORE_PROBE
    x_lead_end = min(probe.x + last + END_AFTER_PROBE, geometry.length - END_MARGIN)
    if case.duration > 0:
        x_lead_end = x_lead_start + case.speed * case.duration
    rail_start = min(float(np.min(r.x)) for r in rails)
    x_last = x_lead_start - float(offsets.max())
    if x_last < rail_start and x_lead_end - float(offsets.max()) > rail_start:
        warnings.warn(
            f"the last wheelset starts {rail_start - x_last:.2f} m before the model's first rail node and "
            f"rolls onto the rail end during the run: beyond the model it meets a rigid rail at u = 0 while "
            f"the rail end has settled under self-weight, so it lands on a step (an impact that is not in the "
            f"track). Use more slabs (track.slabs >= {_slabs_for(geometry, x_last, rail_start)}) or a shorter run.",
            stacklevel=2)
    if case.irregularity_class == 0:
        profiles = None
    else:
        length = geometry.length + 2 * 60.0
        profile = Profile.random(FraPsd(track_class=case.irregularity_class), length=length, dx=0.05,
                                 seed=case.seed, x0=-60.0)
        profiles = [profile] * len(rails)  # the same vertical profile under both rails
    # contact averaged over one rail element: removes the element-passing artefact of a point
    # contact on a solid rail (tests/test_vehicle_track.py)
    patch = float(np.median(np.diff(rails[0].x)))
    vehicle = VehicleCoupling.attach(model, params, rails, profiles, speed=0.0, x_lead=x_lead_start,
                                     patch_length=patch)
    solver = ExplicitSolver(model, SolverConfig(hourglass=case.hourglass, safety_factor=case.safety_factor,
                                                 force_assembly=case.force_assembly, streams=case.streams,
                                                 short_spring_entries=case.short_spring_entries,
                                                 cpu_threads=case.cpu_threads,
                                                 element_block_dim=case.element_block_dim,
                                                 programmatic_launch=case.programmatic_launch))
    control = Control(gravity=(0.0, 0.0, -GRAVITY))

    profile = ca_mortar_profile(model, info, slab=probe_slab)
    probes = ProbeSet()
    for name, node in [("rail", probe.rail_top_node), ("rail_foot", probe.rail_foot_node),
                       ("slab", probe.slab_top_node),
                       ("ca_top", probe.ca_top_node), ("ca_bottom", probe.ca_bottom_node),
                       ("base", probe.base_top_node)]:
        probes.add_node(name, node, 2)
    probes.add_stress_sum("ca_mortar", probe.ca_point_elements, probe.ca_point_weights, 2)
    probes.add_stress("ca_mortar_element", probe.ca_element, 2)
    for i, c in enumerate(np.atleast_1d(probe.vertical_connectors)):
        probes.add_connector(f"fastener_{i}", int(c))
    for i, c in enumerate(np.atleast_1d(probe.vertical_springs)):
        probes.add_spring(f"fastener_spring_{i}", int(c))
    for label, top, pe, pw in zip(profile.labels, profile.top_nodes, profile.point_elements,
                                  profile.point_weights):
        key = label.replace(" ", "_")
        probes.add_node(f"profile_{key}", int(top), 2)
        probes.add_stress_sum(f"profile_{key}", pe, pw, 2)
    contacts = vehicle.system.contact_count
    extras = [
        ([f"wheel_force_{k}" for k in range(contacts)], lambda s: s.extensions["vehicle"].wheel_force),
        (["car_body_z", "car_body_pitch"], lambda s: s.extensions["vehicle"].q),
        (["car_body_vz", "car_body_vpitch"], lambda s: s.extensions["vehicle"].v),
    ]
    dt = solver.stable_dt()
    steps = int(math.ceil((x_lead_end - x_lead_start) / case.speed / dt))
    return Scenario(case=case, model=model, info=info, solver=solver, control=control, vehicle=vehicle,
                    probe=probe, profile=profile, probes=probes, extras=extras, x_lead_start=x_lead_start,
                    x_lead_end=x_lead_end, dt=dt, steps=steps, vehicle_params=params,
                    build_s=time.perf_counter() - t0)


def preload(sc: Scenario, state) -> dict:
    """Gravity preload of track and standing vehicle (static equilibrium), then set the speed.

    The wheelsets start with the vertical velocity v·r'(x) of the profile under them, so that at
    t = 0 they already follow the rail top instead of striking its slope (no start-up shock)."""
    veh = sc.vehicle
    info = veh.preload(sc.solver, state, sc.control, static_method=sc.case.preload_method,
                       on_solve=check_preload_solve)
    veh.set_speed(sc.case.speed)
    x = veh.wheel_x()
    h = 0.01
    slope = (veh.irregularity_at(x + h) - veh.irregularity_at(x - h)) / (2 * h)
    vs = state.extensions["vehicle"]
    v = vs.v.numpy()
    dof = np.asarray(veh.system.wheel_dof)
    for d in np.unique(dof):  # a wheelset on two rails follows the mean of their slopes
        v[d] = sc.case.speed * float(np.mean(slope[dof == d]))
    vs.v.assign(v)
    return info


def check_preload_solve(label: str, rep: dict) -> None:
    """Refuse a preload static solve that did not converge (called after each solve, so the
    preload stops at the first failure): a CG that stopped at its iteration cap
    (:func:`~warptrack.solver.cg_iteration_cap`) or on a non-finite residual leaves the track out
    of equilibrium, and the dynamic run would start with a spurious transient.

    ``label`` names the solve (``"self-weight"``, ``"wheel loads, round k"``); the report ``rep``
    has ``residual`` and ``tolerance`` [N]; it is judged by
    :func:`~warptrack.solver.static_solve_residual` (a refined CG by its own residual). A direct
    solve reports 0 and 0."""
    reached = static_solve_residual(rep)
    if math.isfinite(reached) and reached <= float(rep["tolerance"]):
        return
    raise ValueError(
        f"preload: static solve of the {label} ({rep.get('method', '?')}) did not converge: "
        f"residual {reached:.3g} N after {rep['iterations']} iterations, tolerance "
        f"{float(rep['tolerance']):.3g} N; try run.preload_method = 'direct' (exact, if the model fits "
        f"in memory) or 'amg'")


def restore_preload(sc: Scenario, u_reference: np.ndarray) -> None:
    """What :func:`preload` sets besides the state, for a resume whose checkpoint state is already
    preloaded: the self-weight field ``u_reference`` [m] ([node_count, 3], the displacements the
    maxima are measured from) and the running speed."""
    u_reference = np.asarray(u_reference, dtype=np.float64)
    if u_reference.shape != (sc.model.node_count, 3):
        raise ValueError(f"checkpoint preload: reference displacement of shape {u_reference.shape}, this model has "
                         f"{sc.model.node_count} nodes; rerun without --resume")
    sc.vehicle.node_u_reference = u_reference
    sc.vehicle.set_speed(sc.case.speed)


def lowpass_derivative(t: np.ndarray, y: np.ndarray, cutoff_hz: float = ACCELERATION_CUTOFF_HZ) -> np.ndarray:
    """dy/dt by central differences, low-pass filtered (4th-order Butterworth, zero phase)."""
    from scipy.signal import butter, filtfilt

    if len(t) < 16:
        return np.gradient(y, t) if len(t) > 1 else np.zeros_like(y)
    a = np.gradient(y, t)
    fs = 1.0 / np.median(np.diff(t))
    if cutoff_hz < 0.45 * fs:
        b, c = butter(4, cutoff_hz / (0.5 * fs))
        a = filtfilt(b, c, a)
    return a


def summarize(sc: Scenario, columns: list[str], rows: np.ndarray, u_ref: np.ndarray) -> dict:
    """The maxima of Table 8 and Figures 10–19 from the recorded histories."""
    col = {c: i for i, c in enumerate(columns)}
    t = rows[:, col["time"]] if len(rows) else np.zeros(0)
    p = sc.probe

    def du(name, node):
        return rows[:, col[f"u:{name}"]] - u_ref[node, 2]

    out = {}
    if len(rows) == 0:
        return {k: math.nan for k in SUMMARY_KEYS}
    out["rail_displacement_mm"] = 1e3 * float(np.max(-du("rail_foot", p.rail_foot_node)))
    out["rail_head_displacement_mm"] = 1e3 * float(np.max(-du("rail", p.rail_top_node)))
    out["slab_displacement_mm"] = 1e3 * float(np.max(-du("slab", p.slab_top_node)))
    out["ca_mortar_displacement_mm"] = 1e3 * float(np.max(-du("ca_top", p.ca_top_node)))
    out["base_displacement_mm"] = 1e3 * float(np.max(-du("base", p.base_top_node)))
    out["ca_mortar_compression_mm"] = 1e3 * float(np.max(du("ca_bottom", p.ca_bottom_node) - du("ca_top", p.ca_top_node)))
    for key, name in (("ca_mortar_stress_kPa", "s:ca_mortar"), ("ca_mortar_element_stress_kPa", "s:ca_mortar_element")):
        s = rows[:, col[name]]
        out[key] = 1e-3 * float(np.max(-(s - s[0])))
    a_ca = lowpass_derivative(t, rows[:, col["v:ca_top"]])
    out["ca_mortar_acceleration_g"] = float(np.max(np.abs(a_ca)) / GRAVITY)
    fcols = [c for c in columns if c.startswith("f:fastener_")]
    # connector force = k(u_slab − u_rail) + c Δv, and the distributed fastener's vertical spring
    # force k(ū_slab − ū_rail) + c Δv̄: positive when the rail is pressed down
    f_fast = np.sum([rows[:, col[c]] for c in fcols], axis=0)
    out["fastener_force_kN"] = 1e-3 * float(np.max(f_fast - f_fast[0]))
    wcols = [c for c in columns if c.startswith("wheel_force_")]
    out["wheel_rail_force_kN"] = 1e-3 * float(np.max(rows[:, [col[c] for c in wcols]]))
    a_cb = lowpass_derivative(t, rows[:, col["car_body_vz"]])
    out["car_body_acceleration_m_s2"] = float(np.max(np.abs(a_cb)))
    # Figure 18: CA mortar displacement and stress from the slab centre to the slab end
    prof = sc.profile
    disp, stress = [], []
    for label, top in zip(prof.labels, prof.top_nodes):
        key = label.replace(" ", "_")
        disp.append(1e3 * float(np.max(-(rows[:, col[f"u:profile_{key}"]] - u_ref[top, 2]))))
        s = rows[:, col[f"s:profile_{key}"]]
        stress.append(1e-3 * float(np.max(-(s - s[0]))))
    out["ca_mortar_profile"] = {"labels": list(prof.labels),
                                "x_from_centre_m": [float(v) for v in prof.distance_from_centre],
                                "displacement_mm": disp, "stress_kPa": stress}
    return out


#: display sizes of the vehicle's bodies in USD stages (half extents [m]; not used in the model)
VEHICLE_BODY_HALF_EXTENTS = {"car_body": (12.5, 1.6, 1.5), "bogie_front": (1.6, 1.2, 0.3),
                             "bogie_rear": (1.6, 1.2, 0.3)}
VEHICLE_BODY_HEIGHTS = {"car_body": 2.2, "bogie": 0.45}  # above the wheel centres [m], display only


def vehicle_bodies(sc: Scenario, q: np.ndarray, x_lead: np.ndarray):
    """Rigid-body tracks of the vehicle at the snapshot times: car body, two bogies and four
    wheelsets; origin = travel along x at display heights above the rail top, displacement = the
    DOFs' heave, pitch = −β (the USD convention turns +x towards −z for a positive angle; the
    vehicle's β is nose-up positive)."""
    from .io.snapshots import RigidBodyTracks

    params = sc.vehicle_params
    lv, lb, R = params.half_bogie_distance, params.half_wheelbase, params.wheel_radius
    y = float(sc.info.rails[-1].y) if sc.case.model_width == "half" else 0.0
    z_wheel = float(sc.info.geometry.z_rail_top) + R
    names = ["car_body", "bogie_front", "bogie_rear", "wheelset_1", "wheelset_2", "wheelset_3", "wheelset_4"]
    dx = np.array([lv + lb, lb, 2 * lv + lb, 0.0, 2 * lb, 2 * lv, 2 * lv + 2 * lb])
    dz = np.array([VEHICLE_BODY_HEIGHTS["car_body"], VEHICLE_BODY_HEIGHTS["bogie"], VEHICLE_BODY_HEIGHTS["bogie"],
                   0, 0, 0, 0])
    heave = q[:, [0, 2, 4, 6, 7, 8, 9]]
    pitch = np.zeros_like(heave)
    pitch[:, :3] = -q[:, [1, 3, 5]]
    K = len(x_lead)
    origin = np.zeros((K, 7, 3))
    origin[:, :, 0] = x_lead[:, None] - dx[None, :]
    origin[:, :, 1] = y
    origin[:, :, 2] = z_wheel + dz[None, :]
    disp = np.zeros((K, 7, 3))
    disp[:, :, 2] = heave
    return RigidBodyTracks(names=names, origin=origin, displacement=disp, pitch=pitch)
