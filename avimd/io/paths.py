"""Checks on output paths, made before anything is opened or run."""

import os
from pathlib import Path

from ..errors import InputError

#: Names read as H5MD files (``avimd check``, ``ase.io``'s avimd format, MDAnalysis).
H5MD_SUFFIXES = (".h5md", ".h5", ".hdf5")
#: ASE's trajectory format (ase.io.Trajectory, ULM).
TRAJ_SUFFIX = ".traj"


def file_format(path):
    """"h5md" or "traj" by the name's suffix (any case: ``RUN.H5MD`` too), else None."""
    suffix = Path(path).suffix.lower()
    return "h5md" if suffix in H5MD_SUFFIXES else "traj" if suffix == TRAJ_SUFFIX else None


def is_path(value):
    """Whether ``value`` names a file (str, bytes or os.PathLike), as opposed to None or an open
    file object."""
    return isinstance(value, (str, bytes)) or hasattr(value, "__fspath__")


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
        if not is_path(path):
            continue
        key = os.path.realpath(os.fsdecode(path))
        if key in seen:
            raise InputError(f"{seen[key]} and {what} are the same file {os.fsdecode(path)!r}; "
                             "give each output its own path")
        seen[key] = what


def check_format_name(path, what, written_as, instead):
    """Raise if an output's name says the other of avimd's two trajectory formats than the one
    it is written in (``written_as``: "traj" or "h5md"): ASE's Trajectory writes its own format
    under any name, and a ``run.h5md`` holding it is then read as a corrupt H5MD file by
    ``avimd check``, MDAnalysis and ``ase.io``. ``instead``: how to get the format the name
    says, with ``{name}`` for the path."""
    if not is_path(path):
        return
    name = os.fsdecode(path)
    named = file_format(name)
    if written_as == "traj" and named == "h5md":
        raise InputError(f"{what} {name!r} would be ASE's .traj format (ase.io.Trajectory) "
                         f"under an H5MD name: {instead.format(name=name)}, or name it "
                         f"{str(Path(name).with_suffix(TRAJ_SUFFIX))!r}")
    if written_as == "h5md" and named == "traj":
        raise InputError(f"{what} {name!r} would be an H5MD (HDF5) file under the name of "
                         f"ASE's .traj format: {instead.format(name=name)}, or name it "
                         f"{str(Path(name).with_suffix('.h5md'))!r}")


def check_plot_path(path, what="--plot"):
    """Raise naming ``path`` if a plot cannot be written there: :func:`check_output_path`'s
    reasons, or a name whose suffix is not an image format matplotlib writes (without one it
    would add ".png" to the name). Made before the work whose figures it draws."""
    check_output_path(path, what)
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    formats = FigureCanvasAgg.get_supported_filetypes()
    suffix = Path(path).suffix.lstrip(".").lower()
    if suffix not in formats:
        raise InputError(f"{what} {os.fsdecode(path)!r}: name the image with a suffix matplotlib "
                         f"writes ({', '.join('.' + f for f in sorted(formats))})")
    return Path(path)
