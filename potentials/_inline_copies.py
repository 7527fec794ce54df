"""Numba's ``inline="always"`` without its two deep copies of IR it has just built.

avimd's kernels are trees of ``@njit(inline="always")`` helpers (the pair walks, the list
builder, the bonded geometry): each call site is inlined at Numba's IR level by
``InlineWorker.inline_function``, which runs the untyped pipeline on the callee to build a
fresh IR and then hands it to ``inline_ir``, which deep-copies it twice before use (once to
mutate, once to return an unmutated original, which no caller in Numba reads). The IR is this
call's own, so neither copy protects anything; the copies were 40-45% of the kernels' compile
time (cProfile of ``lj_coulomb_ewald_kernel``: ``copy_ir`` 3.4 of 7.8 s; numba issue #8989,
numba-cuda issue #688, where the same copies were measured).

:func:`patch` replaces ``inline_function`` with one that builds the callee's IR the same way
and inlines it with the module's ``copy.deepcopy`` returning its argument for the length of
that call (``copy_ir`` in ``inline_ir`` is the module's only use of ``copy``). The machine code
is the same instruction for instruction (the kernels' assembly compared, symbol names aside:
``tests/test_inline_copies.py``). ``inline_ir``'s other caller, the overload inliner, which
may pass a cached IR, keeps its copies.

It applies only where Numba's two functions read as those of the Numba it was written
against (:data:`KNOWN`); any other Numba is left as it is. ``AVIMD_NUMBA_INLINE_COPIES=1``
keeps Numba's copies. Installed when Numba's inliner module is first imported
(:mod:`potentials._on_import`).
"""

import hashlib
import inspect
import os

from ._on_import import when_imported

MODULE = "numba.core.inline_closurecall"
ENV = "AVIMD_NUMBA_INLINE_COPIES"

#: SHA-256 of the source of ``InlineWorker.inline_function`` and ``InlineWorker.inline_ir``
#: (as :func:`source_digest` reads them) of the Numba versions checked (0.68.1).
KNOWN = {
    "inline_function": "1b53f183258e659da3c7dd47a5cd6dfb342016a03e20a079fb24f469d7c6d1e1",
    "inline_ir": "26fd2b7600c9d9295c925c2dd4d498929ef6ae43c09bf285298255527da5362b",
}


def source_digest(function):
    """SHA-256 of a function's source, or None where it cannot be read."""
    try:
        return hashlib.sha256(inspect.getsource(function).encode()).hexdigest()
    except (OSError, TypeError):
        return None


def applies(worker_class):
    """Whether ``worker_class`` (Numba's InlineWorker) has the two functions of :data:`KNOWN`."""
    return all(source_digest(getattr(worker_class, name, None)) == digest
               for name, digest in KNOWN.items())


class _NoCopy:
    """Stands for the ``copy`` module in Numba's inliner while it inlines an IR of its own."""

    @staticmethod
    def deepcopy(x, memo=None):
        return x


def patch(module):
    """Replace ``module.InlineWorker.inline_function`` (once), where :func:`applies`."""
    worker = module.InlineWorker
    if getattr(worker, "_avimd_no_copies", False) or \
            os.environ.get(ENV, "").strip() not in ("", "0") or not applies(worker):
        return

    def inline_function(self, caller_ir, block, i, function, arg_typs=None):
        callee_ir = self.run_untyped_passes(function)  # built here, held by nothing else
        freevars = function.__code__.co_freevars
        copy = module.copy
        module.copy = _NoCopy
        try:
            return self.inline_ir(caller_ir, block, i, callee_ir, freevars, arg_typs=arg_typs)
        finally:
            module.copy = copy

    inline_function.__doc__ = worker.inline_function.__doc__
    worker._avimd_numba_inline_function = worker.inline_function
    worker.inline_function = inline_function
    worker._avimd_no_copies = True


def install():
    """Patch Numba's inliner in this process: now if it is loaded, else when it is."""
    when_imported(MODULE, patch)
