"""Shared small systems (compile time is paid once per session; kernels are cached on disk)."""

import os

# The device path (avimd.device) is tested on Numba's CUDA simulator where there is no GPU (read
# when numba.cuda is first imported: avimd.device.cuda_module).
if not os.path.exists("/dev/nvidia0"):
    os.environ.setdefault("NUMBA_ENABLE_CUDASIM", "1")

# Subprocesses (examples, benchmarks, the CLI) import the code these tests import, this checkout,
# not a copy installed beside it (CI's `pip install .`): one tree, so one Numba cache, filled by
# whichever process compiles a kernel first (two copies compiled every kernel twice on a cold
# cache: the suite 590 s against 273 s warm).
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
os.environ["PYTHONPATH"] = os.pathsep.join(
    [ROOT] + [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p])

# A test run started with SIGINT ignored (a background job of a non-interactive shell, some CI
# runners) passes the ignoring on to every process it starts, and Python then installs no
# KeyboardInterrupt at all: the tests of Ctrl-C (a frame write waits for its end, a device run
# stops between rounds, a killed run restarts) need it as an interactive run has it.
import signal  # noqa: E402

if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from ase import Atoms  # noqa: E402
from numba import njit  # noqa: E402

from potentials.kernel import KERNEL_SIGNATURE  # noqa: E402

ARGON = dict(epsilon=0.0104, sigma=3.40)
#: The bead-spring chains' parameters: LJ cutoff [Å], bond and angle constants.
RC = 8.5
K_BOND, R0 = 2.0, 3.8
K_ANGLE, TH0 = 0.5, 2.8
#: A config's system for the comparison tests: 8 flexible water molecules, 3 Å cutoff.
WATER_8_TOML = """
[system]
builder = "water_box"
options = { n_molecules = 8, seed = 0 }

[velocities]
temperature_K = 200.0
seed = 1

[water]
dt_fs = { bonds = 0.25, angles = 0.25, nonbonded = 0.25 }
cutoff = 3.0
"""


@njit(KERNEL_SIGNATURE, cache=True)
def trap_kernel(x, box, idx, params, iwork, fwork, forces):
    """An isotropic harmonic trap about params[0, 1:4] with stiffness params[0, 0]."""
    k = params[0, 0]
    energy = 0.0
    for i in range(x.shape[0]):
        for d in range(3):
            u = x[i, d] - params[0, 1 + d]
            energy += 0.5 * k * u * u
            forces[i, d] -= k * u
    return energy


def chain_subsystems(bonds, angles, dt_bond, dt_angle, dt_lj):
    """Bonds, angles and LJ of :func:`chain_cluster` as three subsystems on their own steps."""
    from avimd import Subsystem
    from potentials import HarmonicAngle, HarmonicBond, LennardJones

    return [Subsystem(HarmonicBond(bonds, K_BOND, R0), dt_bond, name="bonds"),
            Subsystem(HarmonicAngle(angles, K_ANGLE, TH0), dt_angle, name="angles"),
            Subsystem(LennardJones(cutoff=RC, **ARGON), dt_lj, name="lj")]


def lj_cluster(n_side=3, spacing=3.9, temperature_scale=0.01, seed=0):
    """A small open cubic cluster of argon atoms with random velocities."""
    rng = np.random.default_rng(seed)
    g = np.arange(n_side) * spacing
    pos = np.array([(a, b, c) for a in g for b in g for c in g], float)
    pos += rng.normal(scale=0.05, size=pos.shape)
    atoms = Atoms(f"Ar{len(pos)}", positions=pos)
    atoms.set_velocities(rng.normal(scale=temperature_scale, size=pos.shape))
    return atoms


def chain_cluster(n_chains=3, n_beads=5, seed=1, spread=0.02):
    """Bead-spring chains (bonds, angles, LJ between all beads): a small 'molecular cluster'."""
    rng = np.random.default_rng(seed)
    pos, bonds, angles = [], [], []
    for c in range(n_chains):
        start = len(pos)
        origin = np.array([0.0, 4.2 * c, 0.0])
        for b in range(n_beads):
            pos.append(origin + [3.8 * b, 0.6 * (b % 2), 0.3 * c])
            if b > 0:
                bonds.append((start + b - 1, start + b))
            if b > 1:
                angles.append((start + b - 2, start + b - 1, start + b))
    pos = np.array(pos) + rng.normal(scale=0.05, size=(len(pos), 3))
    atoms = Atoms(f"Ar{len(pos)}", positions=pos)
    atoms.set_velocities(rng.normal(scale=spread, size=pos.shape))
    return atoms, np.array(bonds), np.array(angles)


@pytest.fixture
def cluster():
    return lj_cluster()


@pytest.fixture
def chains():
    return chain_cluster()
