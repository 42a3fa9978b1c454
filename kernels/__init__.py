"""Warp device code of warptrack (installed as ``warptrack.kernels``).

Only ``@wp.kernel``/``@wp.func`` definitions and constants live here; nothing imports the host
package. Every module sets ``enable_backward=False``: the solver needs no adjoints and compiles in
half the time.
"""
