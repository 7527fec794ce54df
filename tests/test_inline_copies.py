"""Numba's inliner without its copies of fresh IR (potentials/_inline_copies.py) compiles the
same machine code, and inlines right where one helper is inlined at many sites."""

import os
import re
import subprocess
import sys
import textwrap
import types

import numpy as np
from numba import njit

import potentials
from potentials import _inline_copies

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(potentials.__file__)))


def test_patched_exactly_where_numba_reads_as_known():
    import numba.core.inline_closurecall as icc

    worker = icc.InlineWorker
    if worker.__dict__.get("_avimd_no_copies"):
        assert _inline_copies.applies(type("Numba", (), {
            "inline_function": worker._avimd_numba_inline_function,
            "inline_ir": worker.inline_ir}))
        assert worker.inline_function.__module__ == "potentials._inline_copies"
    else:  # another Numba (or the copies asked for): Numba's own inliner
        assert worker.inline_function.__module__ == icc.__name__


def test_another_numba_is_left_alone():
    import copy

    import numba.core.inline_closurecall as icc

    class Changed(icc.InlineWorker):  # a Numba whose inline_ir reads otherwise
        def inline_ir(self, caller_ir, block, i, callee_ir, callee_freevars, arg_typs=None):
            return super().inline_ir(caller_ir, block, i, callee_ir, callee_freevars, arg_typs)

    assert not _inline_copies.applies(Changed)
    module = types.SimpleNamespace(InlineWorker=Changed, copy=copy)
    _inline_copies.patch(module)
    assert "inline_function" not in Changed.__dict__ and module.copy is copy


@njit(inline="always")
def _twice(a, i):
    return 2.0 * a[i]


@njit(inline="always")
def _sum_twice(a, n):
    s = 0.0
    for i in range(n):
        s += _twice(a, i)  # the same helper, nested, at every level
    return s + _twice(a, 0)


def _scaled(factor):
    @njit(inline="always")
    def scale(x):
        return factor * x  # a free variable of the inlined function
    return scale


_triple = _scaled(3.0)


@njit
def _many_sites(a):
    return _sum_twice(a, a.size) - _sum_twice(a, 2) + _twice(a, 1) + _triple(a[2]) + _triple(1.0)


@njit
def _other_caller(a):
    return _twice(a, 2) + _sum_twice(a, 1)


def _many_sites_numpy(a):
    return (2 * a.sum() + 2 * a[0]) - (2 * a[:2].sum() + 2 * a[0]) + 2 * a[1] + 3 * a[2] + 3.0


def test_one_helper_inlined_at_many_sites_and_callers():
    a = np.array([1.0, 2.5, -4.0, 8.0])
    assert _many_sites(a) == _many_sites_numpy(a)
    assert _other_caller(a) == 2 * a[2] + 2 * a[0] + 2 * a[0]
    b = np.array([0.5, -3.0, 7.0, 1.5, 2.0])
    assert _many_sites(b) == _many_sites_numpy(b)  # compiled once, run again


#: Compiles three kernels built of inlined helpers (bonded geometry, the open system's pair
#: walk) on an empty cache; prints their assembly
#: with the symbol names taken out (Numba's names carry its flags, whose fastmath set is in
#: hash order: both processes are started with one hash seed, so that the messages that quote
#: a name have one length).
DUMP = """
import re, sys
sys.path.insert(0, sys.argv[1])
from potentials.kernel import KERNEL_SIGNATURE
from potentials.bonded import harmonic_angle_kernel, periodic_torsion_kernel
from potentials.lj_coulomb import lj_coulomb_nocutoff_kernel
import numba.core.inline_closurecall as icc
print(bool(icc.InlineWorker.__dict__.get("_avimd_no_copies")))
for f in (harmonic_angle_kernel, periodic_torsion_kernel, lj_coulomb_nocutoff_kernel):
    f.compile(KERNEL_SIGNATURE.args)
    asm = f.overloads[KERNEL_SIGNATURE.args].library.get_asm_str()
    print(re.sub(r"_ZN[A-Za-z0-9_$]+", "", asm))
"""


def _assembly(tmp_path, copies):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / f"cache{copies}"),
               AVIMD_NUMBA_INLINE_COPIES=str(copies), PYTHONHASHSEED="0")
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(DUMP), ROOT], env=env,
                         capture_output=True, text=True, timeout=600, check=True).stdout
    patched, asm = out.split("\n", 1)
    return patched == "True", asm


def test_same_machine_code_as_numbas_inliner(tmp_path):
    patched, asm = _assembly(tmp_path, 0)
    kept, reference = _assembly(tmp_path, 1)
    assert not kept  # AVIMD_NUMBA_INLINE_COPIES=1: Numba's own inliner
    import numba.core.inline_closurecall as icc

    assert patched == bool(icc.InlineWorker.__dict__.get("_avimd_no_copies"))
    assert len(re.findall(r"^\S+:", asm, re.M)) > 10  # the kernels' code is there
    assert asm == reference
