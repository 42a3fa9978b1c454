"""Parametric studies: a base case and axes swept over it, read from TOML.

A study file (the shipped ones live in ``warptrack/studies/*.toml``; ``warptrack study list``)::

    name = "temperature"
    description = "CA mortar temperature at 300 km/h"
    reproduces = ["Figure 12", "Figure 13"]   # which figures / trends of the paper
    trends = ["temperature"]                  # ids of data/paper_trends.toml to compare with

    [base]                                    # any case keys (sections or dotted keys)
    vehicle.speed_kmh = 300.0

    [[axes]]                                  # keys of one [[axes]] table are zipped ...
    "track.temperature_C" = [-20.0, 0.0, 20.0, 40.0]

    [[axes]]                                  # ... and the [[axes]] tables are combined as a product
    "vehicle.speed_kmh" = [200.0, 350.0]

    [[figures]]                               # plots of the report (write_report)
    kind = "maxima"                           # maxima | growth | profile | plan
    x = "track.temperature_C"
    quantities = ["slab_displacement_mm", "ca_mortar_stress_kPa"]

Values are in the case file's units (the unit-suffixed key names of :mod:`warptrack.case`). A case
is the base, then the command line's overrides (``--preset``, ``--device``, ``--set``), then one
combination of the axes. Each case has a stable id (:func:`case_id`) computed from its values.

The report of a finished sweep (:func:`write_report`): ``results.csv`` (one row per case: case id,
status, the swept keys, every maximum), PNG plots in the paper's figure styles, and ``trends.md``
comparing each of the paper's section 3 trends (``data/paper_trends.toml``) with ours.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from .case import KNOWN_KEYS, Case, CaseError, case_from_dict

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib

STUDY_DIR = Path(__file__).resolve().parent / "studies"
"""Folder of the shipped study files (package data)."""

PAPER_TRENDS_FILE = Path(__file__).resolve().parent / "data" / "paper_trends.toml"
"""The paper's section 3 trends (copied from its text, with the source in the file)."""

MAXIMA_KEYS = (
    "rail_displacement_mm",
    "slab_displacement_mm",
    "ca_mortar_displacement_mm",
    "ca_mortar_compression_mm",
    "ca_mortar_stress_kPa",
    "ca_mortar_acceleration_g",
    "base_displacement_mm",
    "fastener_force_kN",
    "wheel_rail_force_kN",
    "car_body_acceleration_m_s2",
)
"""Maxima of a run's summary.json (the runner's contract), the columns of a study table."""

FIGURE_KINDS = ("maxima", "growth", "profile", "plan")

ID_EXCLUDED_KEYS = frozenset({"run.device", "run.checkpoint_every_s", "run.cuda_graph", "solver.cpu_threads"})
"""Case keys that do not enter a case id: where a case runs, how often it checkpoints, whether
its steps are replayed from a CUDA graph and how many host threads a CPU step uses do not change
what it computes (beyond round-off between devices), so a sweep can be resumed elsewhere."""

_TOP_KEYS = {"name", "description", "reproduces", "trends", "base", "axes", "figures"}
_FIGURE_KEYS = {"kind", "x", "series", "quantities", "title", "file"}


class StudyError(ValueError):
    """An invalid study file: unknown key, unequal zipped axes, a case outside its allowed range."""


@dataclass(frozen=True)
class StudyCase:
    """One case of a study.

    Attributes:
        case_id: stable id, the case's folder name under ``DIR/cases/``.
        values: the swept keys and their values in this case (study units), in axis order.
        case: the resolved case.
    """

    case_id: str
    values: dict
    case: Case


@dataclass(frozen=True, kw_only=True)
class Study:
    """A parametric study (see the module docstring for the file format).

    Attributes:
        name: short name (``warptrack study show NAME``).
        description: one or two lines.
        reproduces: the paper's figures / trends this study reproduces.
        base: flat ``{"section.key": value}`` case keys common to all cases.
        axes: one dict per ``[[axes]]`` table, ``{"section.key": [values...]}``; zipped within a
            table, product across tables.
        trends: ids of the paper's trends (``data/paper_trends.toml``) to compare with.
        figures: figure specifications (dicts with kind, x, series, quantities, title, file).
        source: the file the study was read from, if any.
    """

    name: str
    description: str = ""
    reproduces: tuple = ()
    base: dict = field(default_factory=dict)
    axes: tuple = ()
    trends: tuple = ()
    figures: tuple = ()
    source: Path | None = None

    @property
    def swept_keys(self) -> list[str]:
        """The swept keys in axis order."""
        return [k for axis in self.axes for k in axis]

    @property
    def case_count(self) -> int:
        return math.prod(len(next(iter(axis.values()))) for axis in self.axes) if self.axes else 1

    def combinations(self) -> list[dict]:
        """Every combination of the axes, ``[{key: value}, ...]`` (product of zipped tables)."""
        per_axis = [[dict(zip(axis, row)) for row in zip(*axis.values())] for axis in self.axes]
        out = []
        for combo in itertools.product(*per_axis):
            values = {}
            for part in combo:
                values.update(part)
            out.append(values)
        return out

    def cases(self, overrides: dict | None = None) -> list[StudyCase]:
        """The resolved cases: base, then ``overrides`` (``{"section.key": value}``), then the axes.

        Raises :class:`StudyError` when an override names a swept key, a case is invalid, or two
        combinations give the same case.
        """
        overrides = dict(overrides or {})
        clash = sorted(set(overrides) & set(self.swept_keys))
        if clash:
            raise StudyError(f"--set {clash[0]}: the key is swept by study '{self.name}'")
        out, seen = [], {}
        for values in self.combinations():
            flat = {**self.base, **overrides, **values}
            try:
                case = case_from_dict({}, flat)
            except CaseError as exc:
                raise StudyError(f"study '{self.name}', case {values}: {exc}") from None
            cid = case_id(case)
            if cid in seen:
                raise StudyError(f"study '{self.name}': cases {seen[cid]} and {values} are the same case")
            seen[cid] = values
            out.append(StudyCase(case_id=cid, values=values, case=case))
        return out


def _flatten(table: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in table.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, name + "."))
        else:
            out[name] = v
    return out


def _check_key(study: str, where: str, key: str) -> None:
    if key not in KNOWN_KEYS:
        raise StudyError(f"study '{study}', {where}: unknown case key '{key}' "
                         f"(known keys: {', '.join(sorted(KNOWN_KEYS))})")


def study_from_dict(data: dict, source: Path | None = None) -> Study:
    """Build and check a :class:`Study` from a parsed TOML document."""
    name = data.get("name") or (source.stem if source else None)
    if not name:
        raise StudyError("a study needs a name")
    unknown = sorted(set(data) - _TOP_KEYS)
    if unknown:
        raise StudyError(f"study '{name}': unknown entry '{unknown[0]}' (known: {', '.join(sorted(_TOP_KEYS))})")
    base = _flatten(data.get("base", {}))
    for key in base:
        _check_key(name, "[base]", key)
    axes, swept = [], set()
    for i, table in enumerate(data.get("axes", [])):
        axis = _flatten(table)
        if not axis:
            raise StudyError(f"study '{name}', axes[{i}]: empty axis table")
        lengths = set()
        for key, values in axis.items():
            _check_key(name, f"axes[{i}]", key)
            if key in swept:
                raise StudyError(f"study '{name}', axes[{i}]: '{key}' is swept by two axis tables")
            swept.add(key)
            if not isinstance(values, list) or not values:
                raise StudyError(f"study '{name}', axes[{i}].{key}: expected a non-empty list of values")
            lengths.add(len(values))
        if len(lengths) > 1:
            raise StudyError(f"study '{name}', axes[{i}]: zipped keys need lists of one length, got "
                             + ", ".join(f"{k}: {len(v)}" for k, v in axis.items()))
        axes.append(axis)
    figures = []
    for i, fig in enumerate(data.get("figures", [])):
        bad = sorted(set(fig) - _FIGURE_KEYS)
        if bad:
            raise StudyError(f"study '{name}', figures[{i}]: unknown entry '{bad[0]}'")
        kind = fig.get("kind", "maxima")
        if kind not in FIGURE_KINDS:
            raise StudyError(f"study '{name}', figures[{i}].kind = {kind!r}: allowed {' | '.join(FIGURE_KINDS)}")
        if kind in ("maxima", "growth"):
            if fig.get("x") not in swept:
                raise StudyError(f"study '{name}', figures[{i}].x = {fig.get('x')!r}: must be a swept key")
            if fig.get("series") is not None and fig["series"] not in swept:
                raise StudyError(f"study '{name}', figures[{i}].series = {fig['series']!r}: must be a swept key")
            for q in fig.get("quantities", MAXIMA_KEYS):
                if q not in MAXIMA_KEYS:
                    raise StudyError(f"study '{name}', figures[{i}]: unknown quantity '{q}' "
                                     f"(known: {', '.join(MAXIMA_KEYS)})")
        figures.append(dict(fig, kind=kind))
    known_trends = {t["id"] for t in load_paper_trends()}
    for t in data.get("trends", []):
        if t not in known_trends:
            raise StudyError(f"study '{name}': unknown paper trend '{t}' (known: {', '.join(sorted(known_trends))})")
    reproduces = data.get("reproduces", ())
    if isinstance(reproduces, str):
        reproduces = (reproduces,)
    return Study(name=name, description=data.get("description", ""), reproduces=tuple(reproduces),
                 base=base, axes=tuple(axes), trends=tuple(data.get("trends", ())), figures=tuple(figures),
                 source=source)


def load_study(path_or_name) -> Study:
    """A study from a TOML file path, or a shipped study by name (:func:`list_studies`)."""
    path = Path(path_or_name)
    if not path.exists():
        shipped = STUDY_DIR / f"{path_or_name}.toml"
        if str(path_or_name).endswith(".toml") or not shipped.exists():
            names = ", ".join(s.name for s in list_studies())
            raise StudyError(f"no study file '{path_or_name}' and no shipped study of that name (shipped: {names})")
        path = shipped
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as exc:
        raise StudyError(f"{path}: {exc}") from None
    return study_from_dict(data, source=path)


def list_studies() -> list[Study]:
    """The shipped studies, by file name."""
    return [load_study(p) for p in sorted(STUDY_DIR.glob("*.toml"))]


def load_paper_trends() -> list[dict]:
    """The ``[[trend]]`` tables of ``data/paper_trends.toml``."""
    with open(PAPER_TRENDS_FILE, "rb") as f:
        return tomllib.load(f)["trend"]


def _fmt(v: float) -> str:
    return f"{v:g}"


def case_id(case: Case) -> str:
    """A stable id of a case from its values: readable main values plus a hash of all the others.

    ``coarse_v300_T20_k50_<10 hex digits>``: preset, speed [km/h], CA mortar temperature [°C] and
    fastener stiffness [kN/mm], then the first digits of the SHA-1 of every case key (user units,
    sorted, JSON) except :data:`ID_EXCLUDED_KEYS`. Two studies sharing an output folder share the
    cases they have in common.
    """
    flat = {k: v for k, v in _flatten(case.to_toml_dict()).items() if k not in ID_EXCLUDED_KEYS}
    digest = hashlib.sha1(json.dumps(flat, sort_keys=True).encode()).hexdigest()[:10]
    return (f"{case.preset}_v{_fmt(case.speed * 3.6)}_T{_fmt(case.temperature)}"
            f"_k{_fmt(case.fastener_stiffness / 1e6)}_{digest}")


def study_summary_lines(study: Study) -> list[str]:
    """Human-readable lines for ``warptrack study show``."""
    lines = [f"study {study.name}: {study.description}".rstrip(": ")]
    if study.reproduces:
        lines.append("reproduces: " + ", ".join(study.reproduces))
    if study.source:
        lines.append(f"file: {study.source}")
    lines.append("base: " + (", ".join(f"{k} = {v!r}" for k, v in study.base.items()) or "(case defaults)"))
    for i, axis in enumerate(study.axes):
        kind = "zip of " if len(axis) > 1 else ""
        lines.append(f"axis {i} ({kind}{len(next(iter(axis.values())))} values): "
                     + "; ".join(f"{k} = {v}" for k, v in axis.items()))
    if study.trends:
        lines.append("paper trends compared: " + ", ".join(study.trends))
    if study.figures:
        lines.append("figures: " + ", ".join(f.get("file") or f["kind"] for f in study.figures))
    return lines


# --------------------------------------------------------------------------------------------------
# The report of a sweep: table, plots, trends.

SIZE_FACTOR = 2.0
"""[-] Our relative change "matches the paper's size" when it lies within this factor of the
paper's (same sign, ratio in [1/SIZE_FACTOR, SIZE_FACTOR]). The paper quotes its changes to a few
per cent and our coarse presets differ from its mesh, so a factor, not a tight tolerance, says
whether an effect is of the same size."""

THIRD_FASTENER_FROM_CENTRE_M = 2.5 * 0.629
"""[m] Distance of the 3rd fastener from the slab centre (8 fastener pairs per slab at 0.629 m, the
centre between the 1st pair on each side): where the paper's CA mortar stress starts to rise sharply."""

VALUE_MATCH_RTOL = 1e-9
"""[-] Relative tolerance to pick the rows of a trend's `from`/`to` values: study values are typed
in the file and pass through the case's unit conversion (e.g. km/h -> m/s -> km/h), which is exact
to a few ulps."""

QUANTITY_LABELS = {
    "rail_displacement_mm": "Rail displacement (mm)",
    "slab_displacement_mm": "Slab displacement (mm)",
    "ca_mortar_displacement_mm": "CA mortar displacement (mm)",
    "ca_mortar_compression_mm": "CA mortar compression (mm)",
    "ca_mortar_stress_kPa": "CA mortar vertical stress (kPa)",
    "ca_mortar_acceleration_g": "CA mortar acceleration (g)",
    "base_displacement_mm": "Base displacement (mm)",
    "fastener_force_kN": "Fastener force (kN)",
    "wheel_rail_force_kN": "Wheel-rail force (kN)",
    "car_body_acceleration_m_s2": "Car-body acceleration (m/s²)",
}
KEY_LABELS = {
    "track.temperature_C": ("Temperature (°C)", "°C"),
    "vehicle.speed_kmh": ("Speed (km/h)", "km/h"),
    "track.fastener_stiffness_kN_per_mm": ("Fastener stiffness (kN/mm)", "kN/mm"),
    "track.fastener_damping_kN_s_per_m": ("Fastener damping (kN·s/m)", "kN·s/m"),
}
_MARKERS = "osd^v<>ph*"


def _key_label(key: str) -> str:
    return KEY_LABELS.get(key, (key, ""))[0]


def _key_value(key: str, value) -> str:
    unit = KEY_LABELS.get(key, ("", ""))[1]
    return f"{value:g} {unit}".strip() if isinstance(value, (int, float)) else str(value)


def read_summary(case_dir: Path) -> dict | None:
    """A case's summary.json, or None when it is missing or unreadable (a run killed mid-write)."""
    try:
        return json.loads((Path(case_dir) / "summary.json").read_text())
    except (OSError, ValueError):
        return None


def is_completed(case_dir: Path) -> bool:
    """Whether a case folder holds a finished run (summary.json with status "completed")."""
    summary = read_summary(case_dir)
    return summary is not None and summary.get("status") == "completed"


def _as_float(v):
    try:
        f = float(v)
    except (TypeError, ValueError):
        return None
    return f if math.isfinite(f) else None


def results_rows(study: Study, cases: list[StudyCase], cases_dir: Path) -> list[dict]:
    """One row per case: case_id, the swept values, status, every maximum (None if absent), error
    (and ``_case_values``, every case key in user units, for the trend conditions)."""
    rows = []
    for sc in cases:
        summary = read_summary(Path(cases_dir) / sc.case_id) or {}
        row = {"case_id": sc.case_id, **sc.values, "status": summary.get("status", "missing")}
        for q in MAXIMA_KEYS:
            row[q] = _as_float(summary.get(q)) if row["status"] == "completed" else None
        row["error"] = summary.get("error") or ""
        row["_case_values"] = _flatten(sc.case.to_toml_dict())  # every key, user units (not in the CSV)
        rows.append(row)
    return rows


def write_csv(study: Study, rows: list[dict], path: Path) -> None:
    """The tidy table: columns case_id, swept keys, status, maxima, error; floats as repr (exact)."""
    import csv

    columns = ["case_id", *study.swept_keys, "status", *MAXIMA_KEYS, "error"]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for row in rows:
            w.writerow(["" if row.get(c) is None else (repr(row[c]) if isinstance(row[c], float) else row[c])
                        for c in columns])


def _groups(rows: list[dict], keys: list[str]) -> dict[tuple, list[dict]]:
    out: dict[tuple, list[dict]] = {}
    for row in rows:
        out.setdefault(tuple(row[k] for k in keys), []).append(row)
    return out


def _series_keys(study: Study, fig: dict) -> list[str]:
    if fig.get("series"):
        return [fig["series"]]
    return [k for k in study.swept_keys if k != fig["x"]]


def _series_label(keys, values) -> str:
    return ", ".join(_key_value(k, v) for k, v in zip(keys, values)) or None


def _subplots(n: int):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    cols = 2 if n == 4 else min(n, 3)
    rows = (n + cols - 1) // cols
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return plt, fig, list(axes.flat[:n])


def plot_maxima(study: Study, spec: dict, rows: list[dict], path: Path) -> Path | None:
    """Figures 12-14, 16, 17 style: each maximum against the swept key, one line per series."""
    x, quantities = spec["x"], spec.get("quantities", MAXIMA_KEYS)
    done = [r for r in rows if r["status"] == "completed"]
    if not done:
        return None
    skeys = _series_keys(study, spec)
    plt, fig, axes = _subplots(len(quantities))
    for ax, q in zip(axes, quantities):
        for i, (svals, grp) in enumerate(_groups(done, skeys).items()):
            pts = sorted((r[x], r[q]) for r in grp if r[q] is not None)
            if pts:
                ax.plot(*zip(*pts), marker=_MARKERS[i % len(_MARKERS)], label=_series_label(skeys, svals))
        ax.set_xlabel(_key_label(x))
        ax.set_ylabel(QUANTITY_LABELS[q])
        ax.grid(True, alpha=0.3)
    if skeys and axes:
        axes[0].legend(fontsize=8)
    fig.suptitle(spec.get("title", f"{study.name}: maxima"))
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def plot_growth(study: Study, spec: dict, rows: list[dict], path: Path) -> Path | None:
    """Figure 15 style: growth rate (%) of each maximum between successive values of the swept key,
    ``100 (y_i - y_{i-1}) / y_{i-1}``, grouped bars per series."""
    import numpy as np

    x, quantities = spec["x"], spec.get("quantities", MAXIMA_KEYS)
    done = [r for r in rows if r["status"] == "completed"]
    skeys = _series_keys(study, spec)
    groups = _groups(done, skeys)
    if not groups:
        return None
    plt, fig, axes = _subplots(len(quantities))
    width = 0.8 / max(len(groups), 1)
    for ax, q in zip(axes, quantities):
        intervals = None
        for i, (svals, grp) in enumerate(groups.items()):
            pts = sorted((r[x], r[q]) for r in grp if r[q] is not None)
            if len(pts) < 2:
                continue
            xs, ys = zip(*pts)
            rate = [100.0 * (b - a) / a if a else float("nan") for a, b in zip(ys[:-1], ys[1:])]
            intervals = [f"{a:g}-{b:g}" for a, b in zip(xs[:-1], xs[1:])]
            pos = np.arange(len(rate)) + (i - (len(groups) - 1) / 2) * width
            ax.bar(pos, rate, width=width, label=_series_label(skeys, svals))
        if intervals:
            ax.set_xticks(np.arange(len(intervals)), intervals, fontsize=8)
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_xlabel(_key_label(x))
        ax.set_ylabel(f"Growth rate (%)\n{QUANTITY_LABELS[q]}", fontsize=8)
        ax.grid(True, axis="y", alpha=0.3)
    if skeys and axes:
        axes[0].legend(fontsize=7)
    fig.suptitle(spec.get("title", f"{study.name}: growth rates"))
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def _profile(summary: dict):
    import numpy as np

    prof = (summary or {}).get("ca_mortar_profile")
    if not prof:
        return None
    try:
        x = np.asarray(prof["x_from_centre_m"], dtype=float)
        d = np.asarray(prof["displacement_mm"], dtype=float)
        s = np.asarray(prof["stress_kPa"], dtype=float)
    except (KeyError, TypeError, ValueError):
        return None
    if not (len(x) == len(d) == len(s)) or len(x) == 0:
        return None
    order = np.argsort(x)
    return x[order], d[order], s[order]


def plot_profile(study: Study, spec: dict, cases: list[StudyCase], cases_dir: Path, path: Path) -> Path | None:
    """Figures 18-19 style: CA mortar maximum displacement and vertical stress from the slab centre
    to the slab end (summary key ``ca_mortar_profile``), one line per case."""
    import numpy as np

    profiles = []
    for sc in cases:
        summary = read_summary(Path(cases_dir) / sc.case_id)
        if summary and summary.get("status") == "completed" and (p := _profile(summary)) is not None:
            profiles.append((sc, p))
    if not profiles:
        return None
    plt, fig, (ax_d, ax_s) = _subplots(2)
    for i, (sc, (x, d, s)) in enumerate(profiles):
        label = _series_label(list(sc.values), list(sc.values.values())) if len(profiles) > 1 else None
        m = _MARKERS[i % len(_MARKERS)]
        ax_d.plot(x, np.abs(d), marker=m, label=label)
        ax_s.plot(x, np.abs(s), marker=m, label=label)
    for ax, q in ((ax_d, "ca_mortar_displacement_mm"), (ax_s, "ca_mortar_stress_kPa")):
        ax.set_xlabel("Distance from slab centre (m)")
        ax.set_ylabel(QUANTITY_LABELS[q])
        ax.grid(True, alpha=0.3)
        ax.axvline(THIRD_FASTENER_FROM_CENTRE_M, color="0.6", ls="--", lw=0.8)
    if len(profiles) > 1:
        ax_d.legend(fontsize=8)
    fig.suptitle(spec.get("title", f"{study.name}: CA mortar along the slab"))
    fig.tight_layout()
    fig.savefig(path, dpi=150)
    plt.close(fig)
    return path


def plot_plan(study: Study, spec: dict, cases: list[StudyCase], cases_dir: Path, path: Path) -> Path | None:
    """Figure 20 style: plan view of the CA mortar vertical stress at its peak time, from a case's
    ``ca_mortar_plan.npz`` (x [m], y [m], stress [Pa]; a grid ``stress[len(y), len(x)]`` or
    scattered points of equal length). The first case that has the file is drawn."""
    import numpy as np

    for sc in cases:
        f = Path(cases_dir) / sc.case_id / "ca_mortar_plan.npz"
        if not f.exists():
            continue
        with np.load(f) as data:
            x, y, stress = (np.asarray(data[k], dtype=float) for k in ("x", "y", "stress"))
        kpa = stress / 1e3
        plt, fig, (ax,) = _subplots(1)
        fig.set_size_inches(9.0, 3.6)
        if kpa.ndim == 2 and kpa.shape == (y.size, x.size):
            mesh = ax.pcolormesh(x, y, kpa, shading="auto", cmap="jet")
        else:
            x, y, kpa = x.ravel(), y.ravel(), kpa.ravel()
            try:
                mesh = ax.tricontourf(x, y, kpa, levels=20, cmap="jet")
            except (ValueError, RuntimeError):  # too few or collinear points
                mesh = ax.scatter(x, y, c=kpa, s=12, marker="s", cmap="jet")
        fig.colorbar(mesh, ax=ax, label="Vertical stress (kPa)")
        ax.set_xlabel("x along the track (m)")
        ax.set_ylabel("y lateral (m)")
        ax.set_aspect("equal", adjustable="box")
        ax.set_title(spec.get("title", f"{study.name}: CA mortar vertical stress at its peak") + f"\n{sc.case_id}",
                     fontsize=9)
        fig.tight_layout()
        fig.savefig(path, dpi=150)
        plt.close(fig)
        return path
    return None


def write_plots(study: Study, cases: list[StudyCase], rows: list[dict], cases_dir: Path, out_dir: Path) -> list[Path]:
    """Every figure of the study that has data, as PNG under ``out_dir``; returns the files written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for i, spec in enumerate(study.figures):
        path = out_dir / (spec.get("file") or f"{study.name}_{i}_{spec['kind']}.png")
        kind = spec["kind"]
        if kind == "maxima":
            p = plot_maxima(study, spec, rows, path)
        elif kind == "growth":
            p = plot_growth(study, spec, rows, path)
        elif kind == "profile":
            p = plot_profile(study, spec, cases, cases_dir, path)
        else:
            p = plot_plan(study, spec, cases, cases_dir, path)
        if p is not None:
            written.append(p)
    return written


def _pct(a, b):
    return 100.0 * (b - a) / a if (a is not None and b is not None and a != 0) else None


def _verdict(ours, paper) -> str:
    if ours is None or paper is None:
        return "no data"
    if paper == 0 or ours == 0 or math.copysign(1, ours) != math.copysign(1, paper):
        return "opposite direction" if ours * paper < 0 else "no change"
    ratio = ours / paper
    if 1 / SIZE_FACTOR <= ratio <= SIZE_FACTOR:
        return "direction and size"
    return f"direction only ({'larger' if ratio > 1 else 'smaller'}, x{ratio:.2g})"


def _close(a, b) -> bool:
    return isinstance(a, (int, float)) and isinstance(b, (int, float)) and math.isclose(
        a, b, rel_tol=VALUE_MATCH_RTOL, abs_tol=VALUE_MATCH_RTOL)


def trend_checks(study: Study, rows: list[dict]) -> list[dict]:
    """The comparisons of the study's change trends: one dict per (trend, group, quantity) with our
    and the paper's relative change [%] and the verdict (see :data:`SIZE_FACTOR`)."""
    trends = {t["id"]: t for t in load_paper_trends()}
    out = []
    for tid in study.trends:
        t = trends[tid]
        if t.get("kind") == "profile":
            continue
        key = t["key"]
        if key not in study.swept_keys:
            out.append({"trend": tid, "group": None, "quantity": None, "note": f"{key} is not swept"})
            continue
        others = [k for k in study.swept_keys if k != key]
        at = t.get("at", {})
        for gvals, grp in _groups(rows, others).items():
            group = dict(zip(others, gvals))
            lo = next((r for r in grp if _close(r[key], t["from"]) and r["status"] == "completed"), None)
            hi = next((r for r in grp if _close(r[key], t["to"]) and r["status"] == "completed"), None)
            case_values = grp[0]["_case_values"] if grp and "_case_values" in grp[0] else study.base
            condition = all(_close(group.get(k, case_values.get(k)), v) for k, v in at.items())
            for ch in t["changes"]:
                q = ch["quantity"]
                a, b = (lo or {}).get(q), (hi or {}).get(q)
                paper = ch.get("percent")
                if paper is None:
                    paper = _pct(ch["paper_from"], ch["paper_to"])
                ours = _pct(a, b)
                out.append({"trend": tid, "group": group, "paper_condition": condition, "quantity": q,
                            "ours_from": a, "ours_to": b, "ours_percent": ours,
                            "paper_from": ch.get("paper_from"), "paper_to": ch.get("paper_to"),
                            "paper_percent": paper, "verdict": _verdict(ours, paper),
                            "note": ch.get("note", "")})
    return out


def profile_checks(summary: dict) -> dict | None:
    """The paper's position trend on one CA mortar profile: where the displacement is least, whether
    the stress is largest at the slab end, and the stress gradient [kPa/m] inside and beyond the 3rd
    fastener from the centre."""
    import numpy as np

    p = _profile(summary)
    if p is None:
        return None
    x, d, s = p[0], np.abs(p[1]), np.abs(p[2])
    imin = int(np.argmin(d))
    inner, outer = x <= THIRD_FASTENER_FROM_CENTRE_M, x >= THIRD_FASTENER_FROM_CENTRE_M

    def slope(mask):
        return float(np.polyfit(x[mask], s[mask], 1)[0]) if mask.sum() >= 2 else None

    return {"displacement_falls_then_rises": 0 < imin < len(x) - 1 and d[-1] > d[imin],
            "displacement_min_at_m": float(x[imin]),
            "stress_max_at_end": int(np.argmax(s)) == len(x) - 1,
            "stress_max_at_m": float(x[int(np.argmax(s))]),
            "stress_slope_inner_kPa_per_m": slope(inner), "stress_slope_outer_kPa_per_m": slope(outer)}


def _num(v, digits=4) -> str:
    return "–" if v is None else f"{v:.{digits}g}"


def trends_markdown(study: Study, cases: list[StudyCase], rows: list[dict], cases_dir: Path) -> str:
    """``trends.md``: each of the paper's trends of this study next to ours (sign and size)."""
    trends = {t["id"]: t for t in load_paper_trends()}
    lines = [f"# Study `{study.name}`: trends against the paper",
             "",
             f"{study.description}".strip(),
             "",
             f"Reproduces: {', '.join(study.reproduces) or '-'}. Paper: Chen et al., Lubricants 2025, 13(2), 58, "
             f"section 3. A change matches in size when ours is within a factor {SIZE_FACTOR:g} of the paper's.",
             ""]
    failed = [r for r in rows if r["status"] != "completed"]
    if failed:
        lines += [f"**{len(failed)} of {len(rows)} cases did not complete** ("
                  + ", ".join(f"`{r['case_id']}`: {r['status']}" for r in failed) + ").", ""]
    checks = trend_checks(study, rows)
    for tid in study.trends:
        t = trends[tid]
        lines.append(f"## {tid} ({t.get('figures', '')})")
        lines.append("")
        if t.get("kind") == "profile":
            lines += [f"Paper: {t['text']}.", ""]
            for sc in cases:
                pc = profile_checks(read_summary(Path(cases_dir) / sc.case_id) or {})
                if pc is None:
                    lines.append(f"- `{sc.case_id}`: no CA mortar profile in summary.json")
                    continue
                lines.append(
                    f"- `{sc.case_id}`: displacement {'falls then rises' if pc['displacement_falls_then_rises'] else 'does not fall then rise'}"
                    f" (least at {pc['displacement_min_at_m']:.3g} m); stress "
                    f"{'largest at the slab end' if pc['stress_max_at_end'] else 'largest at ' + format(pc['stress_max_at_m'], '.3g') + ' m, not the end'}; "
                    f"stress slope {_num(pc['stress_slope_inner_kPa_per_m'], 3)} kPa/m inside the 3rd fastener, "
                    f"{_num(pc['stress_slope_outer_kPa_per_m'], 3)} kPa/m beyond it")
            lines.append("")
            continue
        mine = [c for c in checks if c["trend"] == tid]
        if mine and mine[0]["quantity"] is None:
            lines += [f"Not compared: {mine[0]['note']}.", ""]
            continue
        lines.append(f"Change from {_key_value(t['key'], t['from'])} to {_key_value(t['key'], t['to'])}"
                     + (f" (paper at {', '.join(_key_value(k, v) for k, v in t['at'].items())})" if t.get("at") else "")
                     + ".")
        lines.append("")
        lines.append("| group | quantity | ours from → to | ours % | paper from → to | paper % | verdict |")
        lines.append("|---|---|---|---|---|---|---|")
        for c in mine:
            group = ", ".join(_key_value(k, v) for k, v in c["group"].items()) or "all"
            if c["paper_condition"] and t.get("at"):
                group += " (paper's)"
            paper_vals = (f"{_num(c['paper_from'])} → {_num(c['paper_to'])}" if c["paper_from"] is not None else "–")
            lines.append(f"| {group} | {c['quantity']} | {_num(c['ours_from'])} → {_num(c['ours_to'])} | "
                         f"{_num(c['ours_percent'], 3)} | {paper_vals} | {_num(c['paper_percent'], 3)} | {c['verdict']} |")
        lines.append("")
        counted = [c for c in mine if c["verdict"] != "no data"]
        if counted:
            n_dir = sum(c["verdict"].startswith("direction") for c in counted)
            n_size = sum(c["verdict"] == "direction and size" for c in counted)
            lines += [f"Direction reproduced in {n_dir} of {len(counted)}, size too in {n_size}.", ""]
    return "\n".join(lines).rstrip() + "\n"


def write_report(study: Study, cases: list[StudyCase], out_dir: Path) -> dict:
    """Write ``results.csv``, ``plots/*.png`` and ``trends.md`` under ``out_dir`` from the case
    folders in ``out_dir/cases``; returns {"rows", "csv", "plots", "trends"}."""
    out_dir = Path(out_dir)
    cases_dir = out_dir / "cases"
    rows = results_rows(study, cases, cases_dir)
    csv_path = out_dir / "results.csv"
    write_csv(study, rows, csv_path)
    plots = write_plots(study, cases, rows, cases_dir, out_dir / "plots")
    trends_path = None
    if study.trends:
        trends_path = out_dir / "trends.md"
        trends_path.write_text(trends_markdown(study, cases, rows, cases_dir))
    return {"rows": rows, "csv": csv_path, "plots": plots, "trends": trends_path}
