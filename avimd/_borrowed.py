"""Borrowed array views for the event loop's hot path.

Numba counts references to every array: each slice taken inside the loop, and each array handed
to a kernel through a function pointer, costs an atomic increment and decrement of its owner's
reference count. :func:`borrow` returns a view of the same memory that carries no owner, so slices
of it are free. Only for use inside a compiled function whose arguments own the memory for the
whole call (the event loop): a borrowed view must never be returned or stored.
"""

from numba import types
from numba.core import cgutils
from numba.extending import intrinsic


@intrinsic
def borrow(typingctx, arr):
    """The same array (data, shape, strides) without a reference to its owner."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, sig, args):
        src = context.make_array(sig.args[0])(context, builder, args[0])
        out = context.make_array(sig.return_type)(context, builder)
        context.populate_array(out, data=src.data, shape=src.shape, strides=src.strides,
                               itemsize=src.itemsize, meminfo=None, parent=None)
        return out._getvalue()

    return arr(arr), codegen


@intrinsic
def matrix(typingctx, flat, start, rows, cols):
    """The C-contiguous (rows, cols) view of ``flat[start:start + rows * cols]``, unchecked and
    owner-free: the caller guarantees the bounds (numba's ``reshape`` goes through a generic C
    helper, costly per event: benchmarks/README.md, "Design measurements")."""
    if not (isinstance(flat, types.Array) and flat.ndim == 1 and flat.layout == "C"):
        return None
    out_type = types.Array(flat.dtype, 2, "C")

    def codegen(context, builder, sig, args):
        src = context.make_array(sig.args[0])(context, builder, args[0])
        _, start, rows, cols = args
        out = context.make_array(out_type)(context, builder)
        intp = context.get_value_type(types.intp)
        itemsize = context.get_constant(types.intp, context.get_abi_sizeof(
            context.get_data_type(flat.dtype)))
        data = builder.gep(src.data, [start])
        shape = [builder.sext(rows, intp) if rows.type != intp else rows,
                 builder.sext(cols, intp) if cols.type != intp else cols]
        strides = [builder.mul(shape[1], itemsize), itemsize]
        context.populate_array(out, data=data, shape=shape, strides=strides, itemsize=itemsize,
                               meminfo=None, parent=None)
        return out._getvalue()

    return out_type(flat, types.intp, types.intp, types.intp), codegen


@intrinsic
def prefetch(typingctx, arr, index):
    """Hint the CPU to bring element ``index`` of the C-contiguous ``arr`` (counted in the
    flattened array) into cache; no effect on results. Used to start the next event's memory
    loads while the current one computes."""
    if not (isinstance(arr, types.Array) and arr.layout == "C" and
            isinstance(index, types.Integer)):
        return None

    def codegen(context, builder, sig, args):
        import llvmlite.ir as ir

        src = context.make_array(sig.args[0])(context, builder, args[0])
        idx = args[1]
        if idx.type != context.get_value_type(types.intp):
            idx = builder.sext(idx, context.get_value_type(types.intp))
        ptr = builder.gep(src.data, [idx])
        i8p = ir.IntType(8).as_pointer()
        i32 = ir.IntType(32)
        fnty = ir.FunctionType(ir.VoidType(), [i8p, i32, i32, i32])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "llvm.prefetch.p0i8")
        builder.call(fn, [builder.bitcast(ptr, i8p), i32(0), i32(3), i32(1)])
        return context.get_dummy_value()

    return types.none(arr, index), codegen
