"""A potential written in the user's own script runs inside the compiled event loop."""

import numpy as np
import pytest
from ase import Atoms, units
from numba import njit

from avimd import InputError, Simulation, Subsystem
from avimd import _loop
from potentials import KERNEL_SIGNATURE, CustomPotential, HarmonicBond, LennardJones
from potentials.bonded import harmonic_bond_kernel

from conftest import ARGON, chain_cluster, trap_kernel
from reference import velocity_verlet


@njit(cache=True)  # no explicit signature: compiled for the convention when first used
def pair_spring_kernel(x, box, idx, params, iwork, fwork, forces):
    energy = 0.0
    for m in range(idx.shape[0]):
        i, j = idx[m, 0], idx[m, 1]
        for d in range(3):
            u = x[i, d] - x[j, d]
            energy += 0.5 * params[0, 0] * u * u
            forces[i, d] -= params[0, 0] * u
            forces[j, d] += params[0, 0] * u
        iwork[1] += 1  # the kernel's own counter in its workspace
    return energy


def test_custom_kernel_matches_numpy_velocity_verlet():
    rng = np.random.default_rng(2)
    atoms = Atoms("Ar4", positions=rng.normal(size=(4, 3)))
    atoms.set_velocities(rng.normal(scale=0.01, size=(4, 3)))
    centre = np.array([0.5, -0.2, 0.1])
    trap = CustomPotential(trap_kernel, params=[[0.3, *centre]], translation_invariant=False)
    dt = 2 * units.fs
    sim = Simulation(atoms, [Subsystem(trap, dt)])
    sim.run(500 * dt)
    x, v = velocity_verlet(atoms.positions, atoms.get_velocities(), atoms.get_masses(),
                           lambda y: -0.3 * (y - centre), dt, 500)
    assert np.allclose(sim.get_positions(), x, rtol=1e-12, atol=1e-12)
    assert np.allclose(sim.get_velocities(), v, rtol=1e-12, atol=1e-14)


def test_custom_term_kernel_mixed_with_built_ins_on_other_steps():
    atoms = Atoms("Ar3", positions=[(0, 0, 0), (3.9, 0, 0), (0, 4.2, 0.3)])
    atoms.set_velocities([(0.01, 0, 0), (0, 0.02, 0), (0, 0, -0.01)])
    springs = CustomPotential(pair_spring_kernel, params=[[0.05]], terms=[(0, 2)], iwork_size=2)
    subs = [Subsystem(springs, 1.3 * units.fs, name="springs"),
            Subsystem(HarmonicBond([(0, 1)], 1.0, 3.8), 0.7 * units.fs, name="bond"),
            Subsystem(LennardJones(0.0104, 3.4, 8.0), 2.9 * units.fs, name="lj")]
    sim = Simulation(atoms, subs)
    p0 = sim.linear_momentum()
    sim.run(3000 * units.fs)
    assert sim._work.iw[sim._work.span[0, 0] + 1] == sim.force_evaluations["springs"]
    assert np.abs(sim.linear_momentum() - p0).max() < 1e-14
    e = sim.potential_energy(per_subsystem=True)
    x = sim.get_positions()
    assert np.isclose(e["springs"], 0.5 * 0.05 * ((x[0] - x[2]) ** 2).sum(), rtol=1e-12)


def test_the_loop_compiles_once_for_any_kernels():
    # built-in and user kernels share one compiled loop (first-class function pointers)
    atoms = Atoms("Ar2", positions=[(0, 0, 0), (3.9, 0, 0)])
    trap = CustomPotential(trap_kernel, params=[[0.3, 0, 0, 0]], translation_invariant=False)
    for subs in ([Subsystem(trap, 1.0)], [Subsystem(LennardJones(0.01, 3.4, 8.0), 1.0)],
                 [Subsystem(trap, 1.0), Subsystem(HarmonicBond([(0, 1)], 1.0, 3.8), 0.3)]):
        sim = Simulation(atoms, subs)
        sim.run(10.0)
        sim.total_energy()
    # one loop for every kernel table; a second only for constrained systems (their cluster
    # table instead of None, which prunes the clusters' code), whatever their kernels
    from numba import types

    cluster_arg = [sig[12] for sig in _loop.run_events_plain.signatures]
    assert cluster_arg.count(types.none) == 1 and len(cluster_arg) <= 2
    assert len(_loop.evaluate.signatures) == 1


def test_custom_potential_rejects_plain_python_functions():
    def not_jitted(x, box, idx, params, iwork, fwork, forces):
        return 0.0

    with pytest.raises(InputError, match=r"not a Numba @njit function(.|\n)*def kernel\(x, box"):
        CustomPotential(not_jitted)


@njit(KERNEL_SIGNATURE, cache=True)
def bond_through_a_pointer(x, box, idx, params, iwork, fwork, forces):
    """The built-in bond kernel behind a user kernel: the loop must call it by pointer."""
    return harmonic_bond_kernel(x, box, idx, params, iwork, fwork, forces)


def test_directly_called_built_in_kernels_equal_the_pointer_path():
    atoms, bonds, _ = chain_cluster(n_chains=2, n_beads=6)
    direct = HarmonicBond(bonds, 2.0, 3.8)
    idx, params, _, _ = direct.kernel_arrays(np.arange(len(atoms)), atoms.positions, np.zeros(3))
    pointer = CustomPotential(bond_through_a_pointer, params=params, terms=bonds)
    assert _loop.direct_code(direct.kernel) == 1 and _loop.direct_code(pointer.kernel) == 0
    lj = Subsystem(LennardJones(cutoff=8.5, **ARGON), 3 * units.fs, name="lj")
    runs = []
    for pot in (direct, pointer):
        sim = Simulation(atoms, [Subsystem(pot, 1 * units.fs, name="b"), lj])
        sim.run(300 * units.fs)
        runs.append(sim)
    assert np.array_equal(runs[0].get_positions(), runs[1].get_positions())
    assert np.array_equal(runs[0].get_velocities(), runs[1].get_velocities())
    assert runs[0].potential_energy() == runs[1].potential_energy()


# ------------------------------------------------------------- signature and checked mode
def three_args(x, box, idx):
    return 0.0


def returns_nothing(x, box, idx, params, iwork, fwork, forces):
    for i in range(x.shape[0]):
        forces[i, 0] -= x[i, 0]


def bad_types(x, box, idx, params, iwork, fwork, forces):
    return "energy"


@pytest.mark.parametrize("func, why", [
    (three_args, r"takes 3 arguments, the convention has 7"),
    (returns_nothing, r"does not compile for the kernel convention|returns none"),
    (bad_types, r"does not compile for the kernel convention"),
])
def test_wrong_kernels_fail_at_construction_showing_the_convention(func, why):
    with pytest.raises(InputError, match=why) as err:
        CustomPotential(njit(func))
    assert "def kernel(x, box, idx, params, iwork, fwork, forces) -> float" in str(err.value)


@njit(cache=True)
def reads_params(x, box, idx, params, iwork, fwork, forces):
    energy = 0.0
    for i in range(x.shape[0]):
        energy += params[0, 0] * x[i, 0]
        forces[i, 0] -= params[0, 0]
    return energy


@njit(cache=True)
def writes_past_forces(x, box, idx, params, iwork, fwork, forces):
    energy = 0.0
    for i in range(x.shape[0] + 1):
        forces[i, 0] -= 0.0
    return energy


@njit(cache=True)
def wrong_sign(x, box, idx, params, iwork, fwork, forces):
    energy = 0.0
    for i in range(x.shape[0]):
        energy += 0.5 * x[i, 0] ** 2
        forces[i, 0] += x[i, 0]
    return energy


def _two_atoms():
    atoms = Atoms("Ar2", positions=[(0.3, 0, 0), (3.9, 0.1, 0)])
    return atoms


@pytest.mark.parametrize("kernel, message", [
    (reads_params, r"subsystem 'mine' \(#0\): custom kernel 'reads_params' \(check=True\) "
                   r"failed: IndexError.*no params were given"),
    (writes_past_forces, r"subsystem 'mine' \(#0\): custom kernel 'writes_past_forces' .*"
                         r"IndexError"),
    (wrong_sign, r"the force on local particle \d, axis 0, is .* central differences"),
])
def test_checked_mode_catches_what_the_fast_path_reads_as_garbage(kernel, message):
    pot = CustomPotential(kernel, check=True, translation_invariant=False)
    with pytest.raises(InputError, match=message):
        Simulation(_two_atoms(), [Subsystem(pot, 1.0, name="mine")])
    # unchecked, the same kernel runs (reading whatever lies past the arrays)
    assert not CustomPotential(kernel, translation_invariant=False).check


def test_checked_mode_by_environment_and_net_force_check(monkeypatch):
    monkeypatch.setenv("AVIMD_CHECK_KERNELS", "1")
    trap = CustomPotential(trap_kernel, params=[[0.3, 0, 0, 0]])  # says translation invariant
    assert trap.check
    with pytest.raises(InputError, match=r"declared translation_invariant but its forces sum"):
        Simulation(_two_atoms(), [Subsystem(trap, 1.0)])
    ok = CustomPotential(trap_kernel, params=[[0.3, 0, 0, 0]], translation_invariant=False)
    sim = Simulation(_two_atoms(), [Subsystem(ok, 1.0)])  # a correct kernel passes, and runs
    sim.run(50.0)
    fast = Simulation(_two_atoms(), [Subsystem(CustomPotential(
        trap_kernel, params=[[0.3, 0, 0, 0]], translation_invariant=False, check=False), 1.0)])
    fast.run(50.0)
    assert np.array_equal(sim.get_positions(), fast.get_positions())


@njit(cache=True)
def index_past_after_a_while(x, box, idx, params, iwork, fwork, forces):
    energy = 0.0
    n = x.shape[0] + (1 if x[0, 0] > 1.0 else 0)  # reads past x once particle 0 passes 1 Å
    for i in range(n):
        energy += 0.01 * x[i, 0] ** 2
        forces[i, 0] -= 0.02 * x[i, 0]
    return energy


def test_checked_kernel_out_of_bounds_in_the_loop_is_a_simulation_error():
    from avimd import SimulationError

    atoms = _two_atoms()
    atoms.set_velocities([(0.5, 0, 0), (0, 0, 0)])
    pot = CustomPotential(index_past_after_a_while, check=True, translation_invariant=False,
                          rotation_invariant=False)
    sim = Simulation(atoms, [Subsystem(pot, 1.0 * units.fs, name="mine")])
    with pytest.raises(SimulationError, match=r"subsystem 'mine' \(#0\) failed at t = .* fs .*"
                                              r"IndexError"):
        sim.run(100 * units.fs)
    with pytest.raises(SimulationError, match="cannot run on"):
        sim.run(1.0)
