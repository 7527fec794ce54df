"""Drop Numba's on-disk caches of avimd and potentials when any of their sources changed.

Numba keys a cached function by its own file only. A cached function that calls or inlines
functions from another file keeps their old machine code when only that other file changes
(numba issue #1833; the Numba docs' caching notes). Here a loop in ``avimd/_loop.py`` or a kernel
in ``potentials/pair.py`` embeds the neighbour-list code of ``potentials/neighbors.py``, so an
edit there (a checkout, a pull) can leave mismatched code in the cache. This can fail
silently, or crash.

:func:`check` hashes every source of both packages once per process. When the hash differs
from the one stored beside the caches, it deletes the cache files (``*.nbi``, ``*.nbc``) in the
packages' cache folders (:func:`_cache_dirs`). Everything is then compiled afresh once. It
costs about a millisecond per import.
"""

import hashlib
import os
from pathlib import Path

PACKAGES = ("avimd", "potentials")
#: folders of a source checkout whose own cached functions call into the packages
CHECKOUT_FOLDERS = ("benchmarks", "tests", "examples")
STAMP = "avimd-sources.sha256"

_checked = set()


def source_digest(root):
    """SHA-256 over the paths and contents of every .py file of the packages under ``root``."""
    digest = hashlib.sha256()
    for pkg in PACKAGES:
        for path in sorted((Path(root) / pkg).rglob("*.py")):
            digest.update(str(path.relative_to(root)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()


def _cache_dirs(root):
    """Where Numba may keep the packages' caches, and in a source checkout those of the
    benchmarks, tests and examples, which call into them: ``__pycache__`` beside the sources,
    and for each source folder its own subfolder of ``NUMBA_CACHE_DIR`` and of the user-wide
    cache (numba's locators name it ``<folder>_<sha1 of the folder's path>``). Only those
    folders: other projects' caches are never touched."""
    folders = PACKAGES
    setup = Path(root) / "setup.cfg"
    if setup.is_file() and "name = avimd" in setup.read_text():  # a checkout, not site-packages
        folders = PACKAGES + CHECKOUT_FOLDERS
    source_dirs = {p.parent for f in folders for p in (Path(root) / f).rglob("*.py")}
    dirs = [d / "__pycache__" for d in source_dirs]
    roots = [os.environ.get("NUMBA_CACHE_DIR")]
    try:
        from numba.misc.appdirs import AppDirs

        roots.append(AppDirs(appname="numba", appauthor=False).user_cache_dir)
    except ImportError:
        pass
    for cache_root in filter(None, roots):
        for d in source_dirs:
            path = os.path.abspath(d)
            name = "_".join([os.path.split(path)[-1], hashlib.sha1(path.encode()).hexdigest()])
            dirs.append(Path(cache_root) / name)
    return [d for d in dirs if d.is_dir()]


def check(root=None):
    """Delete stale cache files of the packages under ``root`` (default: this installation).
    Returns the number of files deleted. Never raises: a read-only or odd layout is left
    alone."""
    root = Path(root if root is not None else Path(__file__).resolve().parent.parent)
    if root in _checked:
        return 0
    _checked.add(root)
    try:
        digest = source_digest(root)
        stamp = Path(root) / PACKAGES[0] / "__pycache__" / STAMP
        if stamp.is_file() and stamp.read_text().strip() == digest:
            return 0
        removed = 0
        for folder in _cache_dirs(root):
            for pattern in ("*.nbi", "*.nbc"):
                for path in folder.glob(pattern):
                    path.unlink(missing_ok=True)
                    removed += 1
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_name(f"{STAMP}.{os.getpid()}")
        tmp.write_text(digest + "\n")
        os.replace(tmp, stamp)
        return removed
    except OSError:
        return 0


def cold(root=None):
    """True when the event loop has no compiled copy on disk yet (a first run compiles the
    kernels it uses: about half a minute of silence without a word from the caller)."""
    root = Path(root if root is not None else Path(__file__).resolve().parent.parent)
    user = os.environ.get("NUMBA_CACHE_DIR")
    try:
        folders = _cache_dirs(root)
        if user:  # Numba then keeps (and looks for) every cache there, nowhere else
            folders = [f for f in folders if Path(user) in f.parents]
        return not any(any(folder.glob("_loop.run_events_plain-*.nbi")) for folder in folders)
    except OSError:
        return False
