"""A run case: the scenario's inputs, read from TOML and command-line overrides at the boundary.

The TOML file and ``--set section.key=value`` use unit-suffixed names (``speed_kmh``,
``fastener_stiffness_kN_per_mm``); :func:`case_from_dict` converts them once to the SI fields of
:class:`Case`. Unknown keys and out-of-range values raise :class:`CaseError` naming the key and the
allowed range.
"""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import asdict, dataclass, field, fields

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib


class CaseError(ValueError):
    """An invalid case: unknown key or a value outside its allowed range."""


class ResumeError(ValueError):
    """A checkpoint that cannot be resumed (another case, another layout, a damaged file): the run
    it belongs to can only be run again (``--overwrite``)."""


@dataclass(frozen=True, kw_only=True)
class Case:
    """Inputs of one vehicle–track run (SI units).

    Attributes:
        preset: mesh preset of the track model: "coarse", "paper" or "fine".
        model_width: "half" (one rail, symmetry plane at the track centre line) or "full".
        speed: train speed [m/s], in (0, 150].
        temperature: CA mortar temperature [°C], in [−20, 40] (the creep data's range).
        fastener_stiffness: vertical stiffness per fastener [N/m], > 0.
        fastener_damping: damping per fastener [N·s/m], ≥ 0.
        fastener_model: "distributed" (default: the rail pad and base plate footprints,
            ``TrackOptions.fastener_model``) or "point" (node pairs under the rail centre line).
        tie_penalty: stiffness of the base–subgrade tie springs over the axial stiffness of the
            base cell above each tied node [-], in [0.1, 1e4] (``TrackOptions.tie_penalty``;
            the presets' subgrade has its own grid under the base).
        irregularity_class: US FRA vertical profile class 1–6, or 0 for a smooth rail.
        seed: random seed of the irregularity sample.
        slabs: number of slabs of the model, ≥ 3 (odd, so that a middle slab exists).
        window: what the run covers: "bogie" (the leading wheelset starts 4 m before the probe
            fastener, the run ends when the leading bogie is 3 m past it) or "full" (until the last
            wheelset is 3 m past it: all four wheelsets and the car-body response).
        duration: simulated time of the dynamic run [s] (0: given by ``window``).
        hourglass: hourglass control of the solver ("enhanced" by default: the assumed-strain
            mode is within 1 % in bending with 2 elements through the depth, where the stiffness
            form is 7 % off, for 12–20 % more time per step — issue 3, tests/test_hourglass.py;
            "stiffness" is what ABAQUS/Explicit's C3D8R default, relax stiffness, corresponds to).
        safety_factor: fraction of the stable time step, in (0, 1].
        force_assembly: "gather" (default: element forces summed per node in a fixed order,
            bit-reproducible on every device) or "atomic" (atomic additions: fewer bytes per step,
            GPU results vary in the last float32 bits run to run); ``SolverConfig.force_assembly``.
        streams: CUDA streams of a step, 1 to 4 (default 4: the node forces on two streams
            beside the two element groups; 2: the node forces on one stream beside the element
            kernels; 3: also the Prony elements apart; the same numbers as 1 up to the order of
            float32 atomic additions); ``SolverConfig.streams``.
        short_spring_entries: springs (and touched nodes) of at most this many entries run one
            thread each, the rest one 32-lane block each (default 8; 0: all on blocks; a speed setting);
            ``SolverConfig.short_spring_entries``.
        cpu_threads: host threads of a CPU step's force kernels, 1 to ``solver.CPU_THREADS_MAX``
            (default 1; the same numbers whatever the count); ``SolverConfig.cpu_threads``.
        element_block_dim: CUDA threads per block of the element-force kernels, a multiple of 32
            in [32, 1024] (default ``solver.ELEMENT_BLOCK_DIM``, 128; the same numbers whatever
            the size: a speed setting); ``SolverConfig.element_block_dim``.
        programmatic_launch: on an sm_90+ GPU with ``cuda_graph``, let each kernel of the captured
            steps start while the one before it finishes (default true; the same numbers: only the
            launches overlap), where a step runs on one stream (no side stream gets work:
            ``solver.streams = 1``; the track's models have node forces, so with more streams it is
            not applied: measured slower there);
            ``SolverConfig.programmatic_launch``.
        preload_method: how the gravity preload's static solves are done: "auto" (default: on a
            CPU the direct sparse LU for a viscoelastic (Prony) model up to
            ``solver.DIRECT_MAX_DOFS`` DOFs, else the host CG, AMG-preconditioned from
            ``coupling.AMG_MIN_DOFS`` DOFs; on a GPU the device CG, refined in mixed precision),
            "cg" (the device's float32 CG), "host" (CG with float64 vector algebra on the host,
            the operator on the device, Jacobi preconditioner), "amg" (the same CG with a
            smoothed-aggregation multigrid preconditioner, ``warptrack.amg``) or "direct" (sparse
            LU on the host, exact; memory grows fast with the model).
        device: Warp device ("cpu", "cuda", "cuda:0").
        record_every: history sampling interval in steps, ≥ 1.
        checkpoint_every: checkpoint interval [s] of wall time, ≥ 0 (0: no checkpoints).
        snapshot_every: mesh snapshot interval in steps for USD/VTK export, ≥ 0 (0: none); a
            multiple of ``record_every`` is used.
        usd: write a USD stage of the snapshots at the end (``snapshots.usd``).
        cuda_graph: on CUDA devices, capture the steps of one record interval (and the probe
            record) as a CUDA graph and replay it (no per-kernel launch cost); no effect on CPU.
        usd_scale: displacement magnification of the USD stage [-], > 0.
        geometry: track dimensions that differ from :class:`TrackGeometry`'s defaults, by field
            name, in SI ([m]; ``fasteners_per_slab`` a count). At the boundary the keys are
            ``geometry.<field>_m`` (``geometry.body_thickness_m = 6.0``) and
            ``geometry.fasteners_per_slab``; the geometry's own checks name the key and range.
        mesh: fields of the :class:`MeshPreset` that differ from the named ``preset`` (the mesh of
            a "twice as deep" model keeps its element size with more cells: ``mesh.body_cells_z``;
            lengths ``mesh.<field>_m`` [m]).
    """

    preset: str = "coarse"
    model_width: str = "half"
    speed: float = 300.0 / 3.6
    temperature: float = 20.0
    fastener_stiffness: float = 50e6
    fastener_damping: float = 7.5e4
    fastener_model: str = "distributed"
    tie_penalty: float = 100.0
    irregularity_class: int = 6
    seed: int = 1
    slabs: int = 21
    window: str = "bogie"
    duration: float = 0.0
    hourglass: str = "enhanced"
    safety_factor: float = 0.9
    force_assembly: str = "gather"
    streams: int = 4
    short_spring_entries: int = 8
    cpu_threads: int = 1
    element_block_dim: int = 128  # solver.ELEMENT_BLOCK_DIM (tests/test_core.py checks they agree)
    programmatic_launch: bool = True
    preload_method: str = "auto"
    device: str = "cpu"
    record_every: int = 10
    checkpoint_every: float = 60.0
    snapshot_every: int = 0
    usd: bool = False
    usd_scale: float = 1000.0
    cuda_graph: bool = True
    geometry: dict = field(default_factory=dict)
    mesh: dict = field(default_factory=dict)

    def __post_init__(self):
        # the allowed values come from the modules that define them (imported here: loading a
        # case file should not need them at import time)
        from .solver import (CPU_THREADS_MAX, FORCE_ASSEMBLY_MODES, HOURGLASS_MODES, SHORT_SPRING_ENTRIES_MAX,
                             STREAM_COUNTS)
        from .track.mesh import PRESETS
        from .track.model import FASTENER_MODELS

        def bad(key, value, allowed):
            raise CaseError(f"{key} = {value!r} is outside the allowed range {allowed}")

        def one_of(key, value, options):
            if value not in options:
                bad(key, value, " | ".join(str(o) for o in options))

        one_of("track.preset", self.preset, tuple(PRESETS))
        one_of("track.model_width", self.model_width, ("half", "full"))
        if not (0 < self.speed <= 150.0) or not math.isfinite(self.speed):
            bad("vehicle.speed_kmh", self.speed * 3.6, "(0, 540] km/h")
        if not (-20.0 <= self.temperature <= 40.0):
            bad("track.temperature_C", self.temperature, "[-20, 40] degC")
        if not (self.fastener_stiffness > 0) or not math.isfinite(self.fastener_stiffness):
            bad("track.fastener_stiffness_kN_per_mm", self.fastener_stiffness / 1e6, "> 0 kN/mm")
        if not (math.isfinite(self.fastener_damping) and self.fastener_damping >= 0):
            bad("track.fastener_damping_kN_s_per_m", self.fastener_damping / 1e3, "finite, >= 0 kN*s/m")
        one_of("track.fastener_model", self.fastener_model, FASTENER_MODELS)
        if not (math.isfinite(self.tie_penalty) and 0.1 <= self.tie_penalty <= 1e4):
            bad("track.tie_penalty", self.tie_penalty, "[0.1, 1e4]")
        if self.irregularity_class not in range(0, 7):
            bad("irregularity.class", self.irregularity_class, "0 (smooth) or 1..6")
        if self.seed < 0:
            bad("irregularity.seed", self.seed, "integers >= 0")
        if self.slabs < 3 or self.slabs % 2 == 0:
            bad("track.slabs", self.slabs, "odd integers >= 3")
        one_of("run.window", self.window, ("bogie", "full"))
        if not (math.isfinite(self.duration) and self.duration >= 0):
            bad("run.duration_s", self.duration, "finite, >= 0 s (0: the window's own length)")
        one_of("solver.hourglass", self.hourglass, tuple(m for m in HOURGLASS_MODES if m != "none"))
        if not (0 < self.safety_factor <= 1):
            bad("solver.safety_factor", self.safety_factor, "(0, 1]")
        one_of("run.preload_method", self.preload_method, ("auto", "cg", "host", "amg", "direct"))
        one_of("solver.force_assembly", self.force_assembly, FORCE_ASSEMBLY_MODES)
        one_of("solver.streams", self.streams, STREAM_COUNTS)
        if self.short_spring_entries not in range(0, SHORT_SPRING_ENTRIES_MAX + 1):
            bad("solver.short_spring_entries", self.short_spring_entries, f"integers 0..{SHORT_SPRING_ENTRIES_MAX}")
        if self.cpu_threads not in range(1, CPU_THREADS_MAX + 1):
            bad("solver.cpu_threads", self.cpu_threads, f"integers 1..{CPU_THREADS_MAX}")
        if self.element_block_dim not in range(32, 1025, 32):
            bad("solver.element_block_dim", self.element_block_dim, "32, 64, …, 1024 (multiples of 32)")
        if self.record_every < 1:
            bad("run.record_every", self.record_every, ">= 1")
        if not (math.isfinite(self.checkpoint_every) and self.checkpoint_every >= 0):
            bad("run.checkpoint_every_s", self.checkpoint_every, "finite, >= 0 s (0: no checkpoints)")
        if self.snapshot_every < 0:
            bad("run.snapshot_every", self.snapshot_every, ">= 0 steps")
        if not (math.isfinite(self.usd_scale) and self.usd_scale > 0):
            bad("run.usd_scale", self.usd_scale, "finite, > 0")
        self.track_geometry()  # the geometry's and the mesh's checks, with boundary names
        self.mesh_preset()

    def track_geometry(self):
        """The :class:`TrackGeometry` of this case (slab count and any ``geometry`` overrides)."""
        try:
            return GEOMETRY.cls(slab_count=self.slabs, **self.geometry)
        except (TypeError, ValueError) as exc:
            GEOMETRY.reraise(exc, {"slab_count": "track.slabs"})

    def mesh_preset(self):
        """The :class:`MeshPreset`: the named ``preset`` with any ``mesh`` overrides."""
        import dataclasses

        from .track.mesh import PRESETS

        try:
            base = PRESETS[self.preset]
            return dataclasses.replace(base, **self.mesh) if self.mesh else base
        except (TypeError, ValueError) as exc:
            MESH.reraise(exc)

    def to_toml_dict(self) -> dict:
        """The case with boundary (unit-suffixed) names, as written to ``case.toml``."""
        out: dict[str, dict] = {}
        for section, key, field_name, to_user, _ in _KEYS:
            out.setdefault(section, {})[key] = to_user(getattr(self, field_name))
        if self.geometry:
            out["geometry"] = GEOMETRY.to_user(self.geometry)
        if self.mesh:
            out["mesh"] = MESH.to_user(self.mesh)
        return out


#: Case keys (dotted) that change how a run computes, not what: where it runs, on how many host
#: threads, streams, the element kernels' block size, the force assembly and the springs' launch
#: plan (bit-identical on a CPU,
#: round-off on a GPU), and what it writes besides its results (checkpoints, CUDA graphs,
#: snapshots). A resume may change them, and a mesh convergence may compare runs that differ in them.
RESULT_NEUTRAL_KEYS = frozenset({
    "run.device", "run.checkpoint_every_s", "run.cuda_graph", "run.snapshot_every", "run.usd", "run.usd_scale",
    "solver.force_assembly", "solver.streams", "solver.short_spring_entries", "solver.cpu_threads",
    "solver.element_block_dim", "solver.programmatic_launch",
})


def case_differences(a: "Case", b: "Case", ignore=RESULT_NEUTRAL_KEYS) -> list[str]:
    """The dotted keys (``section.key``, boundary units) whose values differ between cases ``a``
    and ``b``, sorted, leaving out ``ignore``."""
    def flat(case):
        return {f"{section}.{key}": v for section, keys in case.to_toml_dict().items() for key, v in keys.items()}

    fa, fb = flat(a), flat(b)
    return sorted(k for k in fa.keys() | fb.keys() if k not in ignore and fa.get(k) != fb.get(k))


def _ident(x):
    return x


def _kind(description):
    def mark(fn):
        fn.kind = description
        return fn
    return mark


@_kind("a number")
def _float(v) -> float:
    """A real number from a case value: int or float (a bool is not a number here) [as given]."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ValueError(v)
    return float(v)


@_kind("an integer")
def _int(v) -> int:
    """An integer from a case value: an int, or a float with no fractional part (no truncation)."""
    if isinstance(v, bool):
        raise ValueError(v)
    if isinstance(v, int):
        return v
    if isinstance(v, float) and v.is_integer():
        return int(v)
    raise ValueError(v)


@_kind("true or false")
def _bool(v) -> bool:
    if not isinstance(v, bool):
        raise ValueError(v)
    return v


@_kind("a string")
def _str(v) -> str:
    if not isinstance(v, str):
        raise ValueError(v)
    return v


def _converted(to_si):
    """A strict number (:func:`_float`) converted by ``to_si`` (e.g. kN/mm -> N/m)."""
    return _kind(_float.kind)(lambda v: to_si(_float(v)))


def _not_valid(name: str, value, convert) -> "CaseError":
    """The error for a ``value`` that ``convert`` (one of the converters above) refused."""
    return CaseError(f"{name} = {value!r} is not a valid value (expected {convert.kind})")


# (section, key, Case field, SI -> user, user -> SI)
_KEYS = [
    ("track", "preset", "preset", _ident, _str),
    ("track", "model_width", "model_width", _ident, _str),
    ("track", "temperature_C", "temperature", _ident, _float),
    ("track", "fastener_stiffness_kN_per_mm", "fastener_stiffness", lambda v: v / 1e6, _converted(lambda v: v * 1e6)),
    ("track", "fastener_damping_kN_s_per_m", "fastener_damping", lambda v: v / 1e3, _converted(lambda v: v * 1e3)),
    ("track", "fastener_model", "fastener_model", _ident, _str),
    ("track", "tie_penalty", "tie_penalty", _ident, _float),
    ("track", "slabs", "slabs", _ident, _int),
    ("vehicle", "speed_kmh", "speed", lambda v: v * 3.6, _converted(lambda v: v / 3.6)),
    ("irregularity", "class", "irregularity_class", _ident, _int),
    ("irregularity", "seed", "seed", _ident, _int),
    ("run", "window", "window", _ident, _str),
    ("run", "duration_s", "duration", _ident, _float),
    ("run", "device", "device", _ident, _str),
    ("run", "record_every", "record_every", _ident, _int),
    ("run", "checkpoint_every_s", "checkpoint_every", _ident, _float),
    ("run", "snapshot_every", "snapshot_every", _ident, _int),
    ("run", "usd", "usd", _ident, _bool),
    ("run", "usd_scale", "usd_scale", _ident, _float),
    ("run", "cuda_graph", "cuda_graph", _ident, _bool),
    ("run", "preload_method", "preload_method", _ident, _str),
    ("solver", "hourglass", "hourglass", _ident, _str),
    ("solver", "safety_factor", "safety_factor", _ident, _float),
    ("solver", "force_assembly", "force_assembly", _ident, _str),
    ("solver", "streams", "streams", _ident, _int),
    ("solver", "short_spring_entries", "short_spring_entries", _ident, _int),
    ("solver", "cpu_threads", "cpu_threads", _ident, _int),
    ("solver", "element_block_dim", "element_block_dim", _ident, _int),
    ("solver", "programmatic_launch", "programmatic_launch", _ident, _bool),
]


class _Overrides:
    """A case section that overrides fields of a dataclass (``geometry`` → TrackGeometry, ``mesh``
    → MeshPreset): lengths carry the unit suffix ``_m`` at the boundary, counts and ratios not."""

    def __init__(self, section: str, cls, exclude: tuple, unitless: tuple):
        self.section, self.cls = section, cls
        self.types = {}
        for f in fields(cls):
            if f.name in exclude:
                continue
            self.types[f.name] = _int if f.type in ("int", int) else _float
        self.unitless = {n for n in self.types if self.types[n] is _int or n in unitless}
        self.keys = {self.key(n): n for n in self.types}

    def key(self, name: str) -> str:
        return f"{self.section}.{name}" if name in self.unitless else f"{self.section}.{name}_m"

    def parse(self, flat: dict) -> dict:
        out = {}
        for key, name in self.keys.items():
            if key in flat:
                try:
                    out[name] = self.types[name](flat[key])
                except (TypeError, ValueError):
                    raise _not_valid(key, flat[key], self.types[name]) from None
        return out

    def to_user(self, values: dict) -> dict:
        return {self.key(k).split(".", 1)[1]: v for k, v in sorted(values.items())}

    def reraise(self, exc: Exception, renames: dict | None = None):
        """Re-raise a dataclass check (``Cls.name = value is outside range``) with boundary names."""
        msg = str(exc)
        m = re.match(r"\w+\.(\w+) = (.*) is outside (?:the allowed range )?(.*)", msg)
        if m is None:
            raise CaseError(f"{self.section}: {msg}") from None
        name, value, allowed = m.groups()
        key = (renames or {}).get(name) or self.key(name)
        raise CaseError(f"{key} = {value} is outside the allowed range {allowed}") from None


def _sections():
    from .track.geometry import TrackGeometry
    from .track.mesh import MeshPreset

    return (_Overrides("geometry", TrackGeometry, exclude=("slab_count",), unitless=()),
            _Overrides("mesh", MeshPreset, exclude=("name",), unitless=("boss_core_fraction", "subgrade_grading", "lateral_grading")))


GEOMETRY, MESH = _sections()


KNOWN_KEYS = {f"{s}.{k}" for s, k, *_ in _KEYS} | set(GEOMETRY.keys) | set(MESH.keys)
SECTIONS = sorted({k.split(".", 1)[0] for k in KNOWN_KEYS})


def _parse_value(text: str):
    """A --set value: TOML syntax if it parses (numbers, booleans, quoted strings), else a string."""
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _unknown_key_message(key: str) -> str:
    """The error for a key no case has: the nearest known keys, then the known keys of its section
    (or the sections, when the section itself is unknown)."""
    section = key.split(".", 1)[0]
    in_section = sorted(k for k in KNOWN_KEYS if k.split(".", 1)[0] == section)
    by_name = {}  # the key's name after its section, matched against every section's names
    for known in sorted(KNOWN_KEYS):
        by_name.setdefault(known.split(".", 1)[1], []).append(known)
    names = difflib.get_close_matches(key.split(".", 1)[-1], sorted(by_name), n=2, cutoff=0.6)
    near = difflib.get_close_matches(key, sorted(KNOWN_KEYS), n=2, cutoff=0.72)  # a misspelt whole key
    near += [known for name in names for known in by_name[name] if known not in near]
    near = near[:3]
    hint = f"did you mean {' or '.join(near)}? " if near else ""
    if in_section:
        return f"unknown key '{key}' ({hint}known keys of [{section}]: {', '.join(in_section)})"
    return f"unknown key '{key}' ({hint}no section [{section}]; the sections are {', '.join(SECTIONS)})"


def case_from_dict(data: dict, overrides: dict | None = None) -> Case:
    """Build a Case from a TOML-like nested dict plus ``{"section.key": value}`` overrides."""
    flat: dict[str, object] = {}
    for section, table in data.items():
        if not isinstance(table, dict):
            raise CaseError(f"unknown key '{section}' (top-level entries are sections: "
                            f"{', '.join(SECTIONS)})")
        for key, value in table.items():
            flat[f"{section}.{key}"] = value
    flat.update(overrides or {})
    unknown = sorted(set(flat) - KNOWN_KEYS)
    if unknown:
        raise CaseError(_unknown_key_message(unknown[0]))
    kwargs = {}
    for sec in (GEOMETRY, MESH):
        values = sec.parse(flat)
        if values:
            kwargs[sec.section] = values
    for section, key, field_name, _, to_si in _KEYS:
        name = f"{section}.{key}"
        if name in flat:
            try:
                kwargs[field_name] = to_si(flat[name])
            except (TypeError, ValueError):
                raise _not_valid(name, flat[name], to_si) from None
    return Case(**kwargs)


def load_case(path=None, overrides: dict | None = None) -> Case:
    """Read a case TOML file (or the defaults when ``path`` is None) with overrides."""
    data = {}
    if path is not None:
        with open(path, "rb") as f:
            try:
                data = tomllib.load(f)
            except tomllib.TOMLDecodeError as exc:
                raise CaseError(f"case file {path}: not valid TOML ({exc})") from None
    return case_from_dict(data, overrides)


def parse_set_options(items: list[str]) -> dict:
    """``["vehicle.speed_kmh=250", ...]`` -> {"vehicle.speed_kmh": 250}."""
    out = {}
    for item in items or []:
        if "=" not in item:
            raise CaseError(f"--set {item!r}: expected section.key=value")
        k, v = item.split("=", 1)
        out[k.strip()] = _parse_value(v.strip())
    return out


def dump_toml(data: dict) -> str:
    """Minimal TOML writer for the resolved case (sections of scalars)."""
    lines = []
    for section, table in data.items():
        lines.append(f"[{section}]")
        for k, v in table.items():
            if isinstance(v, str):
                lines.append(f'{k} = "{v}"')
            elif isinstance(v, bool):
                lines.append(f"{k} = {'true' if v else 'false'}")
            else:
                lines.append(f"{k} = {v!r}")
        lines.append("")
    return "\n".join(lines)


def case_fields() -> list[str]:
    return [f.name for f in fields(Case)]


def as_dict(case: Case) -> dict:
    return asdict(case)
