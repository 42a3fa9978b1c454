"""Sub-commands of the ``warptrack`` CLI: one module each, each with ``register(subparsers)``."""
