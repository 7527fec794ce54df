"""Shared small systems (compile time is paid once per session; kernels are cached on disk)."""

import numpy as np
import pytest
from ase import Atoms

ARGON = dict(epsilon=0.0104, sigma=3.40)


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
