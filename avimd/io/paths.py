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


def check_distinct(paths):
    """Raise if two outputs (``{what: path}``, None entries ignored) name one file: writing both
    would corrupt both."""
    seen = {}
    for what, path in paths.items():
        if path is None or not (isinstance(path, (str, bytes)) or hasattr(path, "__fspath__")):
            continue
        key = os.path.realpath(os.fsdecode(path))
        if key in seen:
            raise InputError(f"{seen[key]} and {what} are the same file {os.fsdecode(path)!r}; "
                             "give each output its own path")
        seen[key] = what

