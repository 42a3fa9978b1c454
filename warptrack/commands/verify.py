"""``warptrack verify``: run the solver's verification set and write a JSON report."""

from __future__ import annotations

import json
import math
import time
from pathlib import Path


def register(sub):
    p = sub.add_parser("verify", help="run the verification set (closed-form references) and report")
    p.add_argument("--device", default="cpu", help="Warp device (cpu, cuda, cuda:0)")
    p.add_argument("--only", nargs="*", default=None, help="run only these groups")
    p.add_argument("--out", default="verification.json", help="JSON report path")
    p.set_defaults(func=run)


def groups():
    """All verification groups: the core's, and those of other modules that provide them."""
    from .. import verification

    found = dict(verification.ALL_CASES)
    try:
        from .. import verify_hourglass

        found.update(getattr(verify_hourglass, "ALL_CASES", {}))
    except ImportError:
        pass
    return found


def run(args) -> int:
    import warp as wp

    from ..cli import UserError, check_device_option

    wp.config.quiet = True
    check_device_option(args.device)
    available = groups()
    names = args.only or list(available)
    unknown = [n for n in names if n not in available]
    if unknown:
        raise UserError(f"--only: unknown group(s) {unknown}; allowed: {sorted(available)}")
    rows = []
    t0 = time.time()
    for name in names:
        for r in available[name](args.device):
            d = r.as_dict() if hasattr(r, "as_dict") else dict(r)
            d["group"] = name
            rows.append(d)
            mark = "pass" if d["passed"] else "FAIL"
            tol = d["tolerance"]
            tol_s = "report" if isinstance(tol, float) and math.isnan(tol) else f"{tol:.3g}"
            print(f"{mark:4}  {d['case'][:70]:70}  {d['computed']:+.5g} vs {d['reference']:+.5g}  "
                  f"err {d['error']:.3g} (tol {tol_s})", flush=True)
    failed = [r for r in rows if not r["passed"]]
    report = {
        "device": str(args.device),
        "warp_version": wp.config.version,
        "wall_time_s": time.time() - t0,
        "cases": rows,
        "passed": not failed,
    }
    Path(args.out).write_text(json.dumps(report, indent=2, default=float))
    print(f"{len(rows) - len(failed)}/{len(rows)} passed; report in {args.out}")
    return 0 if not failed else 1
