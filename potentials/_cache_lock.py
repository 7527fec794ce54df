"""Numba's on-disk cache made safe for processes that compile the same functions at once.

Numba saves a new signature of a cached function by reading the function's index, taking the
first data-file number the index does not name, writing the index and then the data
(``numba.core.caching.IndexDataCacheFile.save``), with no lock. Two processes compiling
different signatures of one function at the same time can both take number 1: the index then
names one signature and the data file holds the other's machine code, which the next process
to load that signature runs on the wrong arguments (numba issue #4807, open: segmentation
faults, or wrong results). avimd starts such processes itself (the event loop compiled ahead in a
second process, :mod:`avimd.compile_ahead`; pytest-xdist's workers; ``avimd compare --dask``),
and a run of SHAKE's projection from Python crashed after a cold ``avimd compare`` here.

:func:`install` makes every save hold an exclusive lock on the cache folder for the whole
read-choose-write, and every load a shared one for reading index and data, so a save never
interleaves with another and a load never reads an index ahead of its data. The lock is an
``flock`` on :data:`LOCK_NAME` in the folder; where there is no ``fcntl``, or the folder cannot
hold the file, Numba's own behaviour stays. It is installed when :mod:`numba.core.caching` is
first imported (:mod:`potentials._on_import`), so ``import potentials`` does not import Numba.
"""

import contextlib
import os

try:
    import fcntl
except ImportError:  # not POSIX: Numba's cache as it is
    fcntl = None

from ._on_import import when_imported

#: The lock file in each cache folder (not a cache file: the cache guard and wheels leave it).
LOCK_NAME = "avimd-numba-cache.lock"
MODULE = "numba.core.caching"


def _open_lock(folder):
    """A descriptor of the folder's lock file, or None where it cannot be had."""
    if fcntl is None:
        return None
    try:
        return os.open(os.path.join(folder, LOCK_NAME), os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        return None


#: Folders whose lock this process holds, and how deep: a save or load inside another (an
#: unpickled cache entry importing a module that compiles) runs under the outer one's lock
#: rather than waiting on its own process (flock locks belong to each open file).
_held = {}


@contextlib.contextmanager
def locked(folder, exclusive):
    """Hold the cache folder's lock (exclusive or shared) inside the block; without one where
    it cannot be had (a read-only folder, a file system without ``flock``)."""
    if _held.get(folder):
        _held[folder] += 1
        try:
            yield
        finally:
            _held[folder] -= 1
        return
    fd = _open_lock(folder)
    _held[folder] = 1
    try:
        if fd is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
            except OSError:
                os.close(fd)
                fd = None
        yield
    finally:
        _held[folder] = 0
        if fd is not None:
            os.close(fd)  # releases the lock


def patch(caching):
    """Wrap ``caching.IndexDataCacheFile``'s save and load in the folder's lock (once)."""
    cls = caching.IndexDataCacheFile
    if getattr(cls, "_avimd_locked", False):
        return
    save, load = cls.save, cls.load

    def locked_save(self, key, data):
        with locked(self._cache_path, True):
            return save(self, key, data)

    def locked_load(self, key):
        with locked(self._cache_path, False):
            return load(self, key)

    locked_save.__doc__, locked_load.__doc__ = save.__doc__, load.__doc__
    cls.save, cls.load = locked_save, locked_load
    cls._avimd_locked = True


def install():
    """Lock Numba's cache saves and loads in this process: now if Numba's caching module is
    loaded, else when it is."""
    when_imported(MODULE, patch)
