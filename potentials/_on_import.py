"""Run a patch on one of Numba's modules when it is first imported, not before.

``import potentials`` (and ``import avimd``, ``avimd --help``) must not import Numba, yet two of
Numba's modules are adjusted before they are used: its cache (:mod:`potentials._cache_lock`)
and its inliner (:mod:`potentials._inline_copies`). :func:`when_imported` runs a patch on the
module now if it is loaded, else as soon as its code has run (a finder on ``sys.meta_path``
hands the module to a loader that runs the module's own loader, then the patches).
"""

import importlib.abc
import importlib.util
import sys

#: module name -> the patches to run on it once it is loaded
_pending = {}


class _Loader(importlib.abc.Loader):
    """The module's own loader, running its patches once the module has run."""

    def __init__(self, loader, patches):
        self.loader = loader
        self.patches = patches

    def __getattr__(self, name):  # the rest (get_source, get_data...) is the module's loader's
        return getattr(self.loader, name)

    def create_module(self, spec):
        return self.loader.create_module(spec)

    def exec_module(self, module):
        self.loader.exec_module(module)
        for patch in self.patches:
            patch(module)


class _Finder(importlib.abc.MetaPathFinder):
    """Finds a module that has patches waiting as the other finders do and hands it to
    :class:`_Loader` with them."""

    def find_spec(self, fullname, path, target=None):
        patches = _pending.pop(fullname, None)
        if patches is None:
            return None
        if not _pending and self in sys.meta_path:  # nothing left to wait for
            sys.meta_path.remove(self)
        # (the search below does not come back here: the module's patches are taken)
        spec = importlib.util.find_spec(fullname)
        if spec is not None and spec.loader is not None:
            spec.loader = _Loader(spec.loader, patches)
        return spec


def when_imported(module, patch):
    """Run ``patch(module object)`` now if ``module`` is loaded, else right after it is first
    imported. A patch must be safe to run twice (each checks its own mark)."""
    if module in sys.modules:
        patch(sys.modules[module])
        return
    _pending.setdefault(module, [])
    if patch not in _pending[module]:
        _pending[module].append(patch)
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.insert(0, _Finder())
