"""The ``warptrack`` command.

Each sub-command lives in a module of :mod:`warptrack.commands` that defines
``register(subparsers)``; the module adds its parser and sets ``func`` (a callable taking the
parsed ``argparse.Namespace`` and returning an exit code). Modules are discovered, so adding a
command never edits this file.
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from . import __version__


class UserError(Exception):
    """Bad input from the command line or a case file; printed as one line, exit code 2."""


def check_device_option(name: str, key: str = "--device") -> None:
    """:class:`UserError` unless Warp has the device ``name`` on this machine (``key``: the option
    or case key that gave it, for the message)."""
    import warp as wp

    from .case import CaseError
    from .runner import check_device

    wp.init()
    try:
        check_device(name, key)
    except CaseError as exc:
        raise UserError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    from . import commands

    parser = argparse.ArgumentParser(
        prog="warptrack",
        description="Explicit FE vehicle-track-subgrade dynamics of CRTS I slab track (NVIDIA Warp).",
    )
    parser.add_argument("--version", action="version", version=f"warptrack {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(commands.__path__), key=lambda m: m.name):
        module = importlib.import_module(f"{commands.__name__}.{info.name}")
        if hasattr(module, "register"):
            module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    import warp

    warp.config.quiet = True  # no per-module load messages on the command line
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except (UserError, ValueError, OSError, KeyError) as exc:  # OSError: a path that cannot be read or written
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else exc
        print(f"warptrack {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
