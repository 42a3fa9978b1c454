"""Run by tests/test_assembly.py::test_block_assembly_with_cpu_blocks in its own process:
``wp.config.enable_cpu_blocks`` is global and changes every module's hash. Prints one JSON line:
the chunk sizes run, the partials per element of each and whether each agreed with the gather
(the tolerances of tests/test_assembly.py)."""

import json
import sys
from pathlib import Path

import warp as wp

wp.config.quiet = True
wp.config.enable_cpu_blocks = True
sys.path.insert(0, str(Path(__file__).parent))
import test_assembly as T  # noqa: E402


def main():
    ref = T.run_beam("cpu", "gather")[:3]
    out = {"blocks": [], "partials_per_element": [], "passed": []}
    for block_dim in (32, 128):
        u, energy, prony, solver = T.run_beam("cpu", "block", block_dim)
        out["blocks"].append(solver.block.block)
        out["partials_per_element"].append(solver.block.plan.partial_count / solver.model.hex_count)
        try:
            T.compare_with_gather(u, energy, prony, ref)
            ok = bool((T.run_beam("cpu", "block", block_dim)[0] == u).all())
        except AssertionError as exc:
            print(exc, file=sys.stderr)
            ok = False
        out["passed"].append(ok)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
