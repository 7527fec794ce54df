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
"""

import llvmlite.binding as ll
from numba.core import cgutils
from numba.extending import intrinsic


def export(dispatcher, signature, symbol):
    """Compile ``dispatcher`` for ``signature`` (or load it from the cache) and register its
    entry point as ``symbol``."""
    args = tuple(signature.args)
    dispatcher.compile(args)
    cres = dispatcher.overloads[args]
    ll.add_symbol(symbol, cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name))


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


def _typed(symbol, signature, provide, args):
    if tuple(args) != tuple(signature.args):
        raise TypeError(f"{symbol} takes {tuple(signature.args)}, got {tuple(args)}")
    return signature, _codegen(symbol, signature, provide)


def extern(symbol, signature, provide):
    """A function callable from jitted code that calls ``symbol`` (exported with
    ``signature`` by :func:`export`, which the module-level ``provide()`` does once); its
    arguments must have exactly the signature's types."""
    names = ", ".join(f"a{i}" for i in range(len(signature.args)))
    namespace = {"_typed": _typed, "symbol": symbol, "signature": signature,
                 "provide": provide}
    exec(f"def call(typingctx, {names}):\n"
         f"    return _typed(symbol, signature, provide, ({names},))\n", namespace)
    call = namespace["call"]
    call.__name__ = call.__qualname__ = symbol
    return intrinsic(call)
