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

The callee must be exported before any caller's code is loaded: its module exports it at
import, and the callers' modules import that module first.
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


def _codegen(symbol, signature):
    def codegen(context, builder, sig, args):
        fnty = context.call_conv.get_function_type(signature.return_type, signature.args)
        fn = cgutils.get_or_insert_function(builder.module, fnty, symbol)
        status, result = context.call_conv.call_function(builder, fn, signature.return_type,
                                                         signature.args, args)
        with cgutils.if_unlikely(builder, status.is_error):
            context.call_conv.return_status_propagate(builder, status)
        return result
    return codegen


def _typed(symbol, signature, args):
    if tuple(args) != tuple(signature.args):
        raise TypeError(f"{symbol} takes {tuple(signature.args)}, got {tuple(args)}")
    return signature, _codegen(symbol, signature)


def extern(symbol, signature):
    """A function callable from jitted code that calls ``symbol`` (exported with
    ``signature`` by :func:`export`); its arguments must have exactly the signature's types."""
    names = ", ".join(f"a{i}" for i in range(len(signature.args)))
    namespace = {"_typed": _typed, "symbol": symbol, "signature": signature}
    exec(f"def call(typingctx, {names}):\n"
         f"    return _typed(symbol, signature, ({names},))\n", namespace)
    call = namespace["call"]
    call.__name__ = call.__qualname__ = symbol
    return intrinsic(call)
