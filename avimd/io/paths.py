"""Checks on output paths, made before anything is opened or run."""

import os
from pathlib import Path

from ..errors import InputError


def check_output_path(path, what, overwrite=True):
    """Raise naming ``path`` if it cannot be written: missing folder, a folder in the way, an
    unwritable location, or (with ``overwrite=False``) an existing file."""
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{what} {str(path)!r}: folder {str(folder)!r} does not exist")
    if path.is_dir():
        raise InputError(f"{what} {str(path)!r} is a folder, not a file")
    if not os.access(folder, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise InputError(f"{what} {str(path)!r} is not writable")
    if path.exists() and not overwrite:
        raise InputError(f"{what} {str(path)!r} already exists; pass overwrite=True to replace it")
    return path
