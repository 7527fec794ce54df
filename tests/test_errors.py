"""Every bad input gives a clear error naming the subsystem, particle and value."""

import numpy as np
import pytest
from ase import Atoms, units

from avimd import InputError, Simulation, SimulationError, Subsystem
from potentials import HarmonicAngle, HarmonicBond, LennardJones, Morse

from conftest import lj_cluster


def lj(dt=1.0, **kw):
    return Subsystem(LennardJones(0.0104, 3.4, cutoff=8.0), dt, **kw)


@pytest.mark.parametrize("dt", [0.0, -1.0, np.nan, np.inf, "fast"])
def test_bad_dt(dt):
    with pytest.raises(InputError, match=r"subsystem 'nb'.*dt"):
        Subsystem(LennardJones(0.01, 3.4, 8.0), dt, name="nb")


def test_particle_out_of_range_names_subsystem_and_index():
    atoms = lj_cluster(n_side=2)
    with pytest.raises(InputError, match=r"subsystem 'lj' \(#1\): particle index 8 is out of "
                                         r"range for 8 atoms"):
        Simulation(atoms, [lj(name="first"), lj(particles=[0, 8], name="lj")])


def test_duplicated_particle():
    with pytest.raises(InputError, match=r"subsystem 'x'.*particle 3 is listed more than once"):
        lj(particles=[1, 3, 3], name="x")


def test_particles_as_a_boolean_mask():
    # a numpy/ASE mask (atoms.symbols == "O") was refused as not integer
    atoms = lj_cluster(n_side=2)
    mask = np.arange(len(atoms)) % 3 == 0
    by_mask = Simulation(atoms, [lj(particles=mask, name="lj")])
    by_index = Simulation(atoms, [lj(particles=np.flatnonzero(mask), name="lj")])
    for sim in (by_mask, by_index):
        sim.run(20.0)
    assert np.array_equal(by_mask.get_positions(), by_index.get_positions())
    with pytest.raises(InputError, match=r"subsystem 'lj' \(#0\): particles is a boolean mask "
                                         r"of 5 entries for 8 atoms"):
        Simulation(atoms, [lj(particles=np.ones(5, bool), name="lj")])
    with pytest.raises(InputError, match=r"subsystem 'x': the particles mask selects no "
                                         r"particle"):
        lj(particles=np.zeros(8, bool), name="x")
    # a slice needs the atoms' number: refused with the forms that work (it read "object array")
    with pytest.raises(InputError, match=r"subsystem 'x': particles is a slice.*give "
                                         r"range\(2, stop\) or np.arange\(len\(atoms\)\)"
                                         r"\[2:None:None\]"):
        lj(particles=slice(2, None), name="x")


def test_simulation_repr_lists_its_subsystems():
    sim = Simulation(lj_cluster(n_side=2), [lj(particles=[0, 1, 2], name="lj"),
                                            Subsystem(HarmonicBond([(0, 1)], 1.0, 1.0), 0.5,
                                                      phase=0.5)])
    sim.run(2.0)
    text = repr(sim)
    fs = units.fs
    assert text.startswith(f"Simulation(8 atoms, t = {2.0 / fs:g} fs, cpu, 2 subsystems:")
    assert f"  lj: LennardJones, dt = {1.0 / fs:g} fs, 3 particles" in text
    assert f"  harmonicbond1: HarmonicBond, dt = {0.5 / fs:g} fs (phase 0.5), 2 particles" in text


def test_bond_index_out_of_range_and_degenerate():
    atoms = lj_cluster(n_side=2)
    with pytest.raises(InputError, match=r"subsystem 'bonds' \(#0\).*term 1 \(2, 9\).*9 out of "
                                         r"range for 8 atoms"):
        Simulation(atoms, [Subsystem(HarmonicBond([(0, 1), (2, 9)], 1.0, 1.0), 1.0,
                                     name="bonds")])
    with pytest.raises(InputError, match=r"HarmonicBond: term 1 \(4, 4\) is degenerate"):
        HarmonicBond([(0, 1), (4, 4)], 1.0, 1.0)
    with pytest.raises(InputError, match=r"HarmonicAngle: term 0 \(1, 2, 1\) is degenerate"):
        HarmonicAngle([(1, 2, 1)], 1.0, 1.0)
    with pytest.raises(InputError, match=r"shape \(m, 3\)"):
        HarmonicAngle([(1, 2)], 1.0, 1.0)


def test_bond_terms_outside_named_particles():
    atoms = lj_cluster(n_side=2)
    with pytest.raises(InputError, match="atom 5, which is not among the subsystem's particles"):
        Simulation(atoms, [Subsystem(HarmonicBond([(0, 5)], 1.0, 1.0), 1.0, particles=[0, 1])])


def test_bad_masses():
    atoms = lj_cluster(n_side=2)
    masses = atoms.get_masses()
    masses[3] = 0.0
    atoms.set_masses(masses)
    with pytest.raises(InputError, match=r"particle 3 \(Ar\) has mass 0.0"):
        Simulation(atoms, [lj()])


@pytest.mark.parametrize("what", ["positions", "velocities"])
@pytest.mark.parametrize("value", [np.nan, np.inf])
def test_non_finite_positions_or_velocities(what, value):
    atoms = lj_cluster(n_side=2)
    arr = atoms.get_positions() if what == "positions" else atoms.get_velocities()
    arr[5, 1] = value
    (atoms.set_positions if what == "positions" else atoms.set_velocities)(arr)
    word = "position" if what == "positions" else "velocity"
    with pytest.raises(InputError, match=rf"particle 5 has a non-finite {word}"):
        Simulation(atoms, [lj()])


def test_cutoff_longer_than_half_box():
    atoms = lj_cluster(n_side=2)
    atoms.set_cell([20.0, 15.0, 20.0])
    atoms.pbc = True
    with pytest.raises(InputError, match=r"subsystem 'pair' \(#0\): Morse cutoff 8 Å is longer "
                                         r"than half the shortest periodic box length \(15 Å, "
                                         r"half 7.5 Å\)"):
        Simulation(atoms, [Subsystem(Morse(0.1, 1.0, 3.0, cutoff=8.0), 1.0, name="pair")])
    # the message names the repeat that is wide enough (16 Å on each axis), and it is
    atoms.set_cell([7.0, 15.0, 20.0])
    with pytest.raises(InputError, match=r"\(3, 2, 1\) copies along the cell vectors are at "
                                         r"least twice the cutoff wide: atoms.repeat\(\(3, 2, "
                                         r"1\)\); avimd.build.repeated\(atoms, \(3, 2, 1\)\) "
                                         r"copies a topology in atoms.info too, \[system\] "
                                         r"repeat = \[3, 2, 1\] in a config\)"):
        Simulation(atoms, [Subsystem(Morse(0.1, 1.0, 3.0, cutoff=8.0), 1.0)])
    Simulation(atoms.repeat((3, 2, 1)), [Subsystem(Morse(0.1, 1.0, 3.0, cutoff=8.0), 1.0)])
    atoms.set_cell([20.0, 15.0, 20.0])
    # open systems have no such limit, and a short enough cutoff is fine
    atoms.pbc = False
    Simulation(atoms, [Subsystem(Morse(0.1, 1.0, 3.0, cutoff=8.0), 1.0)])


def test_a_skewed_cell_is_triclinic_when_periodic_on_every_axis_or_a_slab():
    atoms = lj_cluster(n_side=2)
    atoms.set_cell([[20.0, 0, 0], [5.0, 20.0, 0], [0, 0, 20.0]])
    atoms.pbc = True
    assert Simulation(atoms, [lj()]).box.tolist() == [20.0, 20.0, 20.0, 5.0, 0.0, 0.0]
    atoms.pbc = [True, True, False]  # a slab: z open
    assert Simulation(atoms, [lj()]).box.tolist() == [20.0, 20.0, 0.0, 5.0, 0.0, 0.0]
    atoms.pbc = [True, False, True]  # periodic along a tilted c: not a slab
    atoms.set_cell([[20.0, 0, 0], [0, 20.0, 0], [5.0, 0, 20.0]])
    with pytest.raises(InputError, match="periodic axis 2: the cell vector.*does not lie along"):
        Simulation(atoms, [lj()])
    atoms.pbc = [True, True, False]  # the open c's tilt plays no part: rectangular
    assert Simulation(atoms, [lj()]).box.tolist() == [20.0, 20.0, 0.0]


def test_empty_subsystem_list_and_wrong_types():
    atoms = lj_cluster(n_side=2)
    with pytest.raises(InputError, match="subsystem list is empty"):
        Simulation(atoms, [])
    with pytest.raises(InputError, match=r"subsystem #0: expected avimd.Subsystem"):
        Simulation(atoms, [LennardJones(0.01, 3.4, 8.0)])
    with pytest.raises(InputError, match="must be a potentials.Potential"):
        Subsystem("lj", 1.0)
    with pytest.raises(InputError, match="name 'a' is already used by subsystem #0"):
        Simulation(atoms, [lj(name="a"), lj(name="a")])


def test_bad_parameters():
    with pytest.raises(InputError, match="LennardJones: sigma = -3.4 must be > 0"):
        LennardJones(0.01, -3.4, 8.0)
    with pytest.raises(InputError, match=r"HarmonicBond: k must be a scalar or have one value per "
                                         r"term \(2\)"):
        HarmonicBond([(0, 1), (1, 2)], k=[1.0, 2.0, 3.0], r0=1.0)
    with pytest.raises(InputError, match=r"HarmonicBond: r0\[1\] = nan is not finite"):
        HarmonicBond([(0, 1), (1, 2)], k=1.0, r0=[1.0, np.nan])


def test_bad_run_duration():
    sim = Simulation(lj_cluster(n_side=2), [lj()])
    for bad in (-1.0, np.nan, "long"):
        with pytest.raises(InputError, match="duration"):
            sim.run(bad)
    with pytest.raises(InputError, match="beyond the longest run the event queue can hold"):
        sim.run(1e30)
    assert sim.time == 0.0  # nothing ran


def test_blown_up_run_stops_with_time_and_subsystem():
    # a stiff bond on a step far beyond its stability limit grows exponentially until overflow
    atoms = Atoms("Ar3", positions=[(0, 0, 0), (1.1, 0, 0), (9.0, 0, 0)])
    subs = [Subsystem(HarmonicBond([(0, 1)], k=1000.0, r0=1.0), 4.0, name="bond"),
            Subsystem(LennardJones(0.0104, 3.4, cutoff=8.0), 1.0, particles=[1, 2], name="lj")]
    sim = Simulation(atoms, subs, max_displacement=None, runaway_factor=None)
    with pytest.raises(SimulationError, match=r"subsystem 'bond' \(#0\) produced a non-finite "
                                              r"force on particles \[0, 1\] at t = ") as err:
        sim.run(1e4)
    assert err.value.subsystem == "bond" and 0 < err.value.time < 1e4
    # the failing kick was not applied: velocities stay finite
    assert np.isfinite(sim.state.velocities).all()
    # with the runaway watch on (the default), the same run stops long before overflow
    sim = Simulation(atoms, subs)
    with pytest.raises(SimulationError, match=r"run blown up: .*subsystem 'bond' \(#0\).*"
                                              r"probably too long") as err:
        sim.run(1e4)
    assert err.value.subsystem in ("bond", "lj") and err.value.particle in (0, 1)


def test_empty_term_lists_are_accepted():
    # [] reads as a float64 array: it was refused as "term indices must be integers"
    bonds = HarmonicBond([], k=1.0, r0=1.0)
    assert bonds.terms.shape == (0, 2) and bonds.terms.dtype == np.int64
    assert HarmonicAngle([], k=1.0, theta0=1.9).terms.shape == (0, 3)
