"""``python -m warptrack``: the same command line as the ``warptrack`` script."""

from warptrack.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
