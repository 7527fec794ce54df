"""Tables of compiled functions as plain integer arrays, read back as first-class functions.

The event loop calls each subsystem's kernel through a function pointer. A Numba typed List of
first-class functions held them before, but every process compiled the List's own methods
again (they are not cacheable), and its ``append`` once per kernel: about 2 s before a new
process ran its first event, 0.3 s per distinct kernel after that. Here a table is a
``(n, 3)`` int64 array of each function's entry points (its C wrapper, its Python object and
its Numba entry, the three words of Numba's ``FunctionType`` value), built in Python, and
:func:`kernel_at` / :func:`forcing_at` turn a row back into a callable ``FunctionType`` value
inside compiled code: nothing to compile per process or per kernel, and every consumer stays
cacheable. A call goes through the Numba entry, so a kernel's exception propagates as before.

The table does not own its functions: :class:`FunctionTable` keeps them alive beside it.
"""

import numpy as np
from numba import njit, types
from numba.core import cgutils
from numba.experimental.function_type import _get_jit_address, _get_wrapper_address
from numba.extending import intrinsic

from .forcing import FORCING_TYPE
from .kernel import KERNEL_TYPE


class FunctionTable:
    """The entry points of ``functions`` (Numba dispatchers) for ``function_type``'s signature
    as ``self.rows`` (``(n, 3)`` int64), which stays valid while this object lives."""

    def __init__(self, functions, function_type):
        self.functions = list(functions)
        sig = function_type.signature
        self.rows = np.array([(_get_wrapper_address(f, sig), id(f), _get_jit_address(f, sig))
                              for f in self.functions], np.int64).reshape(-1, 3)


def _from_words(function_type):
    @intrinsic
    def from_words(typingctx, c_addr, py_addr, jit_addr):
        def codegen(context, builder, sig, args):
            value = cgutils.create_struct_proxy(function_type)(context, builder)
            pointer = context.get_value_type(types.voidptr)
            value.c_addr = builder.inttoptr(args[0], pointer)
            value.py_addr = builder.inttoptr(args[1], pointer)
            value.jit_addr = builder.inttoptr(args[2], pointer)
            return value._getvalue()
        return function_type(types.int64, types.int64, types.int64), codegen
    return from_words


_kernel_from_words = _from_words(KERNEL_TYPE)
_forcing_from_words = _from_words(FORCING_TYPE)


@njit(cache=True, inline="always")
def kernel_at(rows, i):
    """Force kernel ``i`` of a table's ``rows``, callable."""
    return _kernel_from_words(rows[i, 0], rows[i, 1], rows[i, 2])


@njit(cache=True, inline="always")
def forcing_at(rows, i):
    """Forcing kernel ``i`` of a table's ``rows``, callable."""
    return _forcing_from_words(rows[i, 0], rows[i, 1], rows[i, 2])
