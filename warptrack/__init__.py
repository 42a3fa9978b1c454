"""warptrack: explicit finite-element vehicle-track-subgrade dynamics in NVIDIA Warp.

Host code lives here; device code lives in :mod:`warptrack.kernels`. SI units throughout
([m], [kg], [s], [N], [Pa]); unit-suffixed names appear only at the CLI/config boundary.
"""

__version__ = "0.1.0"
