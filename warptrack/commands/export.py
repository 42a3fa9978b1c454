"""``warptrack export-usd``, ``export-vtk`` and ``export-inp``: exports of a finished run directory.

A run directory holds ``model.npz`` (:func:`warptrack.io.results.save_model`) and
``snapshots.npz`` (:meth:`warptrack.io.snapshots.Snapshots.save`; of a run killed outright, the
part files it wrote at its checkpoints instead); see :mod:`warptrack.io.results` for the layout.
Only ``export-inp`` works without snapshots.
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser("export-usd", help="USD stage of a run's snapshots (surface per part, magnified)")
    p.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="run directory with model.npz and snapshots.npz")
    p.add_argument("--every", type=int, default=1, help="use every N-th snapshot (default 1)")
    p.add_argument("--scale", type=float, default=1.0, help="displacement magnification [-] (default 1)")
    p.add_argument("--out", type=Path, default=None, help="output file (default RUN_DIR/snapshots.usd)")
    p.add_argument("--parts", default=None, help="comma-separated element sets to draw (default: all parts)")
    p.add_argument("--time-codes-per-second", type=float, default=1.0,
                   help="USD time codes per simulated second (default 1: a time code is a second)")
    p.set_defaults(func=run_export_usd)

    v = subparsers.add_parser("export-vtk", help="VTK .vtu per snapshot and a .pvd series for ParaView")
    v.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="run directory with model.npz and snapshots.npz")
    v.add_argument("--every", type=int, default=1, help="use every N-th snapshot (default 1)")
    v.add_argument("--out", type=Path, default=None, help="output directory (default RUN_DIR/vtk)")
    v.add_argument("--ascii", action="store_true", help="ASCII instead of base64 binary data")
    v.set_defaults(func=run_export_vtk)

    q = subparsers.add_parser("export-inp", help="ABAQUS/CalculiX input deck of a run's model")
    q.add_argument("run_dir", type=Path, metavar="RUN_DIR", help="run directory with model.npz (or the file)")
    q.add_argument("--out", type=Path, required=True, help="output .inp file")
    q.add_argument("--dialect", choices=("abaqus", "calculix"), default="abaqus", help="target solver (default abaqus)")
    q.set_defaults(func=run_export_inp)


def _run_files(run_dir: Path, need_snapshots: bool = True):
    from ..cli import UserError
    from ..io import results
    from ..io.snapshots import snapshot_parts

    if not run_dir.exists():
        raise UserError(f"run directory {run_dir} does not exist")
    model_path = run_dir if run_dir.is_file() else run_dir / results.MODEL_FILE
    if not model_path.exists():
        raise UserError(f"{model_path} is missing: {run_dir} is not a run directory of `warptrack run` "
                        f"(which writes {results.MODEL_FILE} into its --out)")
    snap_path = run_dir / results.SNAPSHOTS_FILE
    if need_snapshots and not snap_path.exists() and not snapshot_parts(snap_path.parent):
        raise UserError(f"{snap_path} is missing: the run recorded no snapshots (run it with --usd or "
                        f"--set run.snapshot_every=N to record them)")
    return model_path, snap_path


def _snapshots(snap_path: Path):
    """The run's snapshots: snapshots.npz and, of a run killed outright, the parts it wrote at its
    checkpoints (:func:`warptrack.io.snapshots.load_run_snapshots`)."""
    from ..cli import UserError
    from ..io.snapshots import load_run_snapshots

    try:
        return load_run_snapshots(snap_path.parent)
    except (ValueError, OSError) as exc:
        raise UserError(str(exc)) from None


def _every(n: int) -> int:
    from ..cli import UserError

    if n < 1:
        raise UserError(f"--every must be >= 1, got {n}")
    return n


def run_export_usd(args: argparse.Namespace) -> int:
    from ..io import results
    from ..io.usd import write_usd

    model_path, snap_path = _run_files(args.run_dir)
    mesh, _ = results.load_mesh(model_path)
    snaps = _snapshots(snap_path)
    parts = None if not args.parts else [p.strip() for p in args.parts.split(",") if p.strip()]
    out = args.out or args.run_dir / results.USD_FILE
    write_usd(out, mesh, snaps, scale=args.scale, every=_every(args.every), parts=parts,
              time_codes_per_second=args.time_codes_per_second)
    print(f"wrote {out} ({len(range(0, snaps.count, args.every))} time samples, scale {args.scale:g})")
    return 0


def run_export_vtk(args: argparse.Namespace) -> int:
    from ..io import results
    from ..io.vtk import write_vtk_series

    model_path, snap_path = _run_files(args.run_dir)
    mesh, _ = results.load_mesh(model_path)
    snaps = _snapshots(snap_path)
    out = args.out or args.run_dir / results.VTK_DIR
    pvd = write_vtk_series(out, mesh, snaps, every=_every(args.every), encoding="ascii" if args.ascii else "binary")
    print(f"wrote {pvd} ({len(range(0, snaps.count, args.every))} .vtu files)")
    return 0


def run_export_inp(args: argparse.Namespace) -> int:
    from ..io import results
    from ..io.abaqus import write_inp

    model_path, _ = _run_files(args.run_dir, need_snapshots=False)
    record = results.load_model(model_path)
    write_inp(args.out, record, dialect=args.dialect)
    print(f"wrote {args.out} ({record.mesh.node_count} nodes, {record.mesh.hex_count} elements, "
          f"{record.connector_count} connectors, {record.spring_count} springs, {record.face_count} absorbing faces)")
    return 0
