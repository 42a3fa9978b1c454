"""Opening the ``.npz`` archives warptrack writes (model, snapshots, checkpoints), with one error
for a file that is not one: a damaged or truncated archive, a single ``.npy`` array, a text file."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np


def open_npz(path, what: str, hint: str = ""):
    """``np.load`` of the ``.npz`` archive at ``path`` (no pickles), to use as a context manager.

    A file that is not a readable archive raises ValueError naming the file and ``what`` it should
    have been (e.g. ``"snapshots file"``), followed by ``hint`` (e.g. ``"; pass --overwrite ..."``);
    a missing file raises FileNotFoundError as ``np.load`` does.
    """
    try:
        z = np.load(Path(path), allow_pickle=False)
    except FileNotFoundError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{path}: not a readable {what} ({exc}){hint}") from None
    if not isinstance(z, np.lib.npyio.NpzFile):
        raise ValueError(f"{path}: not a {what} (a single array, not an archive){hint}")
    return z
