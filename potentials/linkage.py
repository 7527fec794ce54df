"""Calls between compiled functions by symbol name: a compile-time firewall.

Numba compiles a call from one jitted function to another by linking the callee's code into
the caller and optimising the whole again, so every kernel that rebuilds a neighbour list used
to carry its own copy of the list builders (serial, triclinic and threaded: about 12 s of
compilation on a cold cache) and paid for it again in each kernel, each triclinic twin and
each virial function. Here the callee is compiled once (or loaded from Numba's cache),
:func:`export` puts its entry point into LLVM's symbol table under a fixed name, and its
callers hold only a declaration of that name (:func:`extern`), resolved when their code is
loaded, fresh or from the cache. The call is an ordinary call of Numba's calling convention:
exceptions propagate as from a direct call; what is lost is only inlining, which a function
called once per list rebuild does not need.

The callee is exported on demand: ``extern`` takes the module-level function that exports it
(``provide``, idempotent), calls it when a caller is compiled and records it among the
caller's reload hooks (Numba runs a compiled function's ``reload_init`` before loading it
from the cache, as it does for parallel functions), so a process exports the symbol exactly
when the first caller needing it is compiled or loaded, never at import.

A callee the callers can do without for a while is called through a *slot* instead
(:func:`deferred`): a pointer-sized cell of this process whose address its callers' code
reads at each call, empty until :func:`arm` compiles (or loads) the callee and stores its
entry point there; while it is empty the call returns a fallback value. Loading a caller then
costs nothing of the callee's compilation, which can happen later or in another process
(avimd.compile_ahead): the neighbour list's miss check (5.4 s of compilation on a cold cache)
is armed before a simulation's event loop first runs, and a kernel called before that rebuilds
its list where the check would have been asked.
"""

import ctypes
import functools

import llvmlite.binding as ll
from llvmlite import ir
from numba.core import cgutils
from numba.extending import intrinsic


def _entry_point(dispatcher, signature):
    """The address of ``dispatcher``'s code for ``signature``, compiled or loaded from the
    cache."""
    args = tuple(signature.args)
    dispatcher.compile(args)
    cres = dispatcher.overloads[args]
    return cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name)


def export(dispatcher, signature, symbol):
    """Compile ``dispatcher`` for ``signature`` (or load it from the cache) and register its
    entry point as ``symbol``."""
    ll.add_symbol(symbol, _entry_point(dispatcher, signature))


def _codegen(symbol, signature, provide):
    def codegen(context, builder, sig, args):
        provide()
        context.active_code_library._reload_init.add(provide)
        fnty = context.call_conv.get_function_type(signature.return_type, signature.args)
        fn = cgutils.get_or_insert_function(builder.module, fnty, symbol)
        status, result = context.call_conv.call_function(builder, fn, signature.return_type,
                                                         signature.args, args)
        with cgutils.if_unlikely(builder, status.is_error):
            context.call_conv.return_status_propagate(builder, status)
        return result
    return codegen


def _callable(symbol, signature, codegen):
    """An intrinsic named ``symbol`` taking exactly ``signature``'s argument types, lowered
    by ``codegen``."""
    def typed(args):
        if tuple(args) != tuple(signature.args):
            raise TypeError(f"{symbol} takes {tuple(signature.args)}, got {tuple(args)}")
        return signature, codegen

    names = ", ".join(f"a{i}" for i in range(len(signature.args)))
    namespace = {"_typed": typed}
    exec(f"def call(typingctx, {names}):\n"
         f"    return _typed(({names},))\n", namespace)
    call = namespace["call"]
    call.__name__ = call.__qualname__ = symbol
    return intrinsic(call)


def extern(symbol, signature, provide):
    """A function callable from jitted code that calls ``symbol`` (exported with
    ``signature`` by :func:`export`, which the module-level ``provide()`` does once); its
    arguments must have exactly the signature's types."""
    return _callable(symbol, signature, _codegen(symbol, signature, provide))


_slots = {}  # symbol: the ctypes cell holding its entry point (0: not armed)


def slot(symbol):
    """The cell behind ``symbol`` (created and registered with LLVM once per process)."""
    cell = _slots.get(symbol)
    if cell is None:
        cell = _slots[symbol] = ctypes.c_void_p(0)
        ll.add_symbol(symbol, ctypes.addressof(cell))
    return cell


def arm(dispatcher, signature, symbol):
    """Compile ``dispatcher`` for ``signature`` (or load it from the cache) and store its entry
    point in the slot ``symbol``, so that :func:`deferred` callers call it; idempotent."""
    cell = slot(symbol)
    if not cell.value:
        cell.value = _entry_point(dispatcher, signature)


def armed(symbol):
    """Whether the slot ``symbol`` holds an entry point."""
    return bool(slot(symbol).value)


def _deferred_codegen(symbol, signature, fallback):
    register = functools.partial(slot, symbol)

    def codegen(context, builder, sig, args):
        register()
        context.active_code_library._reload_init.add(register)  # before a cached copy loads
        fnty = context.call_conv.get_function_type(signature.return_type, signature.args)
        cell = builder.module.globals.get(symbol)
        if cell is None:
            cell = ir.GlobalVariable(builder.module, ir.IntType(8).as_pointer(), symbol)
            cell.linkage = "external"
        address = builder.load(cell)
        result = cgutils.alloca_once_value(
            builder, context.get_constant(signature.return_type, fallback))
        with builder.if_then(cgutils.is_not_null(builder, address), likely=True):
            fn = builder.bitcast(address, fnty.as_pointer())
            status, value = context.call_conv.call_function(builder, fn, signature.return_type,
                                                            signature.args, args)
            with cgutils.if_unlikely(builder, status.is_error):
                context.call_conv.return_status_propagate(builder, status)
            builder.store(value, result)
        return builder.load(result)
    return codegen


def deferred(symbol, signature, fallback):
    """A function callable from jitted code that calls the function :func:`arm` stored in the
    slot ``symbol`` (compiled for ``signature``), or returns ``fallback`` (a constant of the
    signature's return type) while the slot is empty; its arguments must have exactly the
    signature's types."""
    return _callable(symbol, signature, _deferred_codegen(symbol, signature, fallback))
