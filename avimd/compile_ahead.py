"""A cold first run's compilation split over two cores: the event loop compiled in a second
process while this one compiles the kernels.

On a cold cache a run compiles its kernels first (the simulation's set-up makes their function
table and evaluates them) and the event loop and the report's evaluation after them, one after
the other: in the default job of ``avimd run`` about 13 and 11 s (the 2-core VM of 2026-12-23,
benchmarks/README.md "Cold start"). The loop's machine code does not depend on the kernels
(it calls them through function pointers), so another process can compile it at the same time,
from a system of two atoms, and leave it in Numba's on-disk cache, from where this process loads
it when it first needs it. The kernels the loop calls directly (bonds, angles) come with it: the
set-up compiles them after the others, and by then it finds them in the cache.

For a run with neighbour lists there is one more piece that can go either way: their miss
check, which the kernels call through a slot armed before the loop first runs
(:func:`potentials.neighbors.arm_miss_check`, 3-5 s on a cold cache). Whichever process is
free first takes it (:func:`claim`: a file created exclusively in a directory the two share):
the second process after the loop, this one once its kernels are compiled; the other then
loads it from the cache. If the loop is still compiling when this process needs it
(:func:`running`), this one first compiles what it will call after the wait: a Python
subsystem's event functions and the report's virial functions
(:meth:`avimd.Simulation._compile_report`): villin with PME waited 13 s there and compiled
11 s of them after the wait.

:func:`start` spawns that process: from :class:`avimd.Simulation`'s set-up, when compiling ahead
is on (``avimd run`` and ``avimd compare`` switch it on with :func:`enabled_here`; the environment
variable ``AVIMD_COMPILE_AHEAD=1`` for a script, ``0`` to keep it off everywhere), the loop has
no copy in the cache yet, the machine has a second core and the run is one that process
compiles the same loop for (fewer than :data:`avimd._loop.LOOKAHEAD_SUBSYSTEMS` subsystems, on
the CPU). A constrained run's loop is another variant, compiled there from a rigid water
(``--constrained``): its type does not depend on the kinds of cluster a run has, and the
costly kinds' own functions are not in it (slots, :func:`avimd.clusters.arm`). :func:`join`, called before the
loop's and the report's first calls, waits for it. It never fails a run: if that process fails
or is still running after :data:`WAIT_SECONDS`, this one compiles whatever it lacks itself, as
without it.
"""

import atexit
import contextlib
import os
import shutil
import subprocess
import sys
import tempfile

ENV = "AVIMD_COMPILE_AHEAD"
#: The longest a run waits for the second process before compiling the loop itself [s].
WAIT_SECONDS = 180.0

#: The directory of the two processes' claims (:func:`claim`), passed to the second one.
CLAIMS_ENV = "AVIMD_COMPILE_AHEAD_CLAIMS"

_enabled = False
_pending = None  # the running second process
_claims = None  # its claims directory, in this process


#: The neighbour lists' miss check as a :func:`claim`.
MISS_CHECK = "miss_check"


@contextlib.contextmanager
def enabled_here():
    """Simulations set up inside this block may compile ahead (the command line's runs); a
    second process still running when it ends is stopped."""
    global _enabled
    before, _enabled = _enabled, True
    try:
        yield
    finally:
        _enabled = before
        _stop()


def enabled():
    """Whether compiling ahead is on: the environment's ``AVIMD_COMPILE_AHEAD`` (1 / 0) if
    set, else whether this is inside :func:`enabled_here`."""
    value = os.environ.get(ENV, "").strip()
    if value:
        return value not in ("0", "no", "false", "off")
    return _enabled


def start(constrained=False, n_subsystems=1, device=None, lists=False):
    """Spawn the process that compiles the event loop (and with ``lists`` the neighbour
    lists' miss check), where it helps (see the module notes); returns whether it was
    spawned."""
    global _pending, _claims
    from potentials import _cache_guard

    from ._loop import LOOKAHEAD_SUBSYSTEMS

    if _pending is not None or not enabled() or device is not None or \
            n_subsystems >= LOOKAHEAD_SUBSYSTEMS or (os.cpu_count() or 1) < 2 or \
            not _cache_guard.cold():
        return False
    env = dict(os.environ)
    env[ENV] = "0"  # it does not spawn one of its own
    env["PYTHONPATH"] = _import_path(env.get("PYTHONPATH", ""))
    try:
        claims = tempfile.mkdtemp(prefix="avimd-compile-ahead-")
    except OSError:  # nowhere to share claims: compile here, as without the second process
        return False
    env[CLAIMS_ENV] = claims
    try:
        _pending = subprocess.Popen([sys.executable, "-m", "avimd.compile_ahead"] +
                                    (["--lists"] if lists else []) +
                                    (["--constrained"] if constrained else []), env=env,
                                    stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                                    stderr=subprocess.DEVNULL)
    except OSError:  # no process to be had: compile here, as without it
        shutil.rmtree(claims, ignore_errors=True)
        return False
    _claims = claims
    return True


def claim(task):
    """Whether this process is to compile ``task`` (a name both processes use) now: True
    when no second process runs beside it, else for the first of the two to ask (the
    other finds it in the cache)."""
    directory = _claims if _claims is not None else os.environ.get(CLAIMS_ENV)
    if not directory:
        return True
    try:
        os.close(os.open(os.path.join(directory, task), os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    except OSError:  # no claim to be had (the directory is gone): compile here
        return True
    return True


def _import_path(pythonpath):
    """``pythonpath`` with the directories this process imported avimd and potentials from in
    front: the second process must compile the same files (one Numba cache), not another copy
    that its own sys.path would find first (an installed one beside a checkout)."""
    import potentials

    roots = []
    for package in (sys.modules[__package__], potentials):
        root = os.path.dirname(os.path.dirname(os.path.abspath(package.__file__)))
        if root not in roots:
            roots.append(root)
    return os.pathsep.join(roots + [p for p in pythonpath.split(os.pathsep) if p])


def running():
    """True while the second process is still compiling (this process would wait in
    :func:`join`: time for work of its own the run will need, such as the report's)."""
    return _pending is not None and _pending.poll() is None


def join():
    """Wait for the second process, if one is running (at most WAIT_SECONDS, then it is
    stopped); returns its exit status, or None when there was none (or it was stopped)."""
    global _pending
    process, _pending = _pending, None
    if process is None:
        return None
    try:
        with _claims_removed():
            return process.wait(WAIT_SECONDS)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait()
        return None
    except KeyboardInterrupt:
        process.kill()
        raise


@contextlib.contextmanager
def _claims_removed():
    """Remove the claims directory once the block ends."""
    global _claims
    try:
        yield
    finally:
        if _claims is not None:
            shutil.rmtree(_claims, ignore_errors=True)
            _claims = None


@atexit.register
def _stop():
    """Stop a second process nobody waited for (a run that failed in its set-up)."""
    global _pending
    process, _pending = _pending, None
    with _claims_removed():
        if process is not None and process.poll() is None:
            process.kill()
            process.wait()


def compile_loop(lists=False, constrained=False):
    """What the second process runs: a two-atom system through the event loop, the report's
    evaluation and the queue, so that all of them are compiled and cached for the kinds of
    argument every unconstrained CPU run passes them; with ``lists`` also the miss check; with
    ``constrained`` a rigid water instead (SETTLE), for the loop every constrained run calls
    and the clusters' drift, projection and reported paths around it."""
    from ase import Atoms, units

    from potentials import HarmonicBond

    from .holonomic import BondConstraints
    from .simulation import Simulation
    from .subsystems import Subsystem

    if constrained:
        atoms = Atoms("OH2", positions=[[0.0, 0.0, 0.0], [0.96, 0.0, 0.0], [-0.24, 0.93, 0.0]])
        water = [BondConstraints([[0, 1], [0, 2], [1, 2]])]
    else:
        atoms = Atoms("H2", positions=[[0.0, 0.0, 0.0], [0.8, 0.0, 0.0]])
        water = None
    sim = Simulation(atoms, [Subsystem(HarmonicBond([[0, 1]], k=1.0, r0=0.74),
                                       dt=0.5 * units.fs)], constraints=water)
    sim.run(2.0 * units.fs)
    sim.total_energy()
    if lists and claim(MISS_CHECK):
        from potentials.neighbors import arm_miss_check

        arm_miss_check()


if __name__ == "__main__":
    compile_loop(lists="--lists" in sys.argv[1:], constrained="--constrained" in sys.argv[1:])
