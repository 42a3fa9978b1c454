"""warptrack: explicit finite-element vehicle-track-subgrade dynamics in NVIDIA Warp.

Host code lives here; device code lives in :mod:`warptrack.kernels`. SI units throughout
([m], [kg], [s], [N], [Pa]); unit-suffixed names appear only at the CLI/config boundary.
"""

import re

__version__ = "0.1.0"

MIN_WARP_VERSION = (1, 19)
"""The oldest Warp (major, minor) warptrack runs on: the oldest its test suite has passed on
(1.19.0: the CPU suite, and the CUDA subset in the GPU sessions; 1.20.1 on the CPU). Under Warp
1.12 the device CG of the static solve returned a zero displacement (benchmarks/NOTES.md §31);
the versions between are untested, so all older than 1.19 are refused."""


def check_warp_version(version: str) -> None:
    """Raise ``ImportError`` if the Warp version string ``version`` (``warp.__version__``) is older
    than :data:`MIN_WARP_VERSION` or unreadable."""
    parts = re.match(r"(\d+)\.(\d+)", version)
    if parts is None or (int(parts[1]), int(parts[2])) < MIN_WARP_VERSION:
        need = ".".join(map(str, MIN_WARP_VERSION))
        raise ImportError(f"warptrack needs warp-lang >= {need}, found warp {version!r}; "
                          f"upgrade it: python -m pip install 'warp-lang>={need}'")


def _check_installed_warp() -> None:
    import warp

    check_warp_version(warp.__version__)


_check_installed_warp()
