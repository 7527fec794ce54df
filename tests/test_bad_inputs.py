"""The bad-input suite: every input the hardening probe named (and their neighbours), each
refused with an InputError (or a subclass) whose message names the offending value or key.
No input crashes the process, hangs or writes a file."""

import math

import numpy as np
import pytest
from ase import Atoms
from ase.constraints import FixBondLengths, FixCartesian, FixedLine, FixedPlane
from numba import njit

from avimd import H5MDWriter, InputError, Simulation, Subsystem
from avimd.build import water_box, water_subsystems
from avimd.cli import main
from avimd.config import Config
from potentials import (KERNEL_SIGNATURE, CustomPotential, Dihedral, DSFCoulomb, HarmonicAngle,
                        HarmonicBond, LennardJones, Morse, NonBonded, UniformField)

from conftest import lj_cluster

NAN, INF = float("nan"), float("inf")


def lj(**kw):
    args = dict(epsilon=0.0104, sigma=3.4, cutoff=8.0)
    args.update(kw)
    return LennardJones(**args)


def morse(**kw):
    args = dict(D=0.3, alpha=1.5, r0=2.0, cutoff=8.0)
    args.update(kw)
    return Morse(**args)


def nb(**kw):
    args = dict(charges=[0.4, -0.4, 0.0], epsilon=0.01, sigma=3.0, cutoff=8.0)
    args.update(kw)
    return NonBonded(**args)


CASES = []


def case(call, pattern, error=InputError):
    CASES.append(pytest.param(call, pattern, error, id=f"{len(CASES):03d} {pattern[:40]}"))


# ---------------------------------------------------------------- pair potential parameters
for key, values in {"epsilon": ["x", True, NAN, INF, -1.0, [1.0, 2.0]],
                    "sigma": ["x", True, NAN, 0.0, -3.4],
                    "cutoff": ["8", False, NAN, 0.0, -1.0],
                    "skin": ["1", True, NAN, -0.1],
                    "switch": ["a", -1.0, 0.0]}.items():
    for v in values:
        case(lambda key=key, v=v: lj(**{key: v}), rf"LennardJones: {key}")
case(lambda: lj(switch=9.0), r"LennardJones: switch 9.0 must be below the cutoff 8.0")
for v in ("no", 1, None, "True"):
    case(lambda v=v: lj(threads=v), rf"LennardJones: threads must be True or False \(a boolean\), got {v!r}")
for key, values in {"D": ["x", -1.0, NAN], "alpha": [0.0, -1.0, "1"], "r0": [-2.0, 0.0, INF],
                    "cutoff": [0.0, "8"]}.items():
    for v in values:
        case(lambda key=key, v=v: morse(**{key: v}), rf"Morse: {key}")
for ex, what in (([(0, -1)], r"exclusions\[0\] = \[0, -1\] has a negative index"),
                 ([(0.0, 1.5)], r"exclusions must be integer atom indices, got float64"),
                 ([0, 1, 2], r"exclusions has 3 indices, not a whole number of 2-atom"),
                 ([(0, 1, 2)], r"exclusions must have shape \(m, 2\), got \(1, 3\)"),
                 (np.array([[0, 2 ** 64 - 1]], np.uint64), r"exclusions holds 18446744073709551615"),
                 ([("a", "b")], r"exclusions must be integer atom indices, got <U1")):
    case(lambda ex=ex: lj(exclusions=ex), what)
case(lambda: lj().shares(0), r"shares: n must be an integer >= 1, got 0")
case(lambda: lj().shares(2.5), r"shares: n must be an integer >= 1, got 2.5")
case(lambda: lj(share=(3, 2)), r"share must be \(index, count\).*got \(3, 2\)")

# ------------------------------------------------------------------------- bonded potentials
for key, v, msg in (("k", -1.0, r"k\[0\] = -1 eV/Å² must be >= 0"),
                    ("k", "2.0", r"k must be a number or an array of numbers, got '2.0'"),
                    ("k", NAN, r"k\[0\] = nan is not finite"),
                    ("k", [1.0, 2.0], r"k must be a scalar or have one value per term \(1\)"),
                    ("r0", -1.0, r"r0\[0\] = -1 Å must be >= 0"),
                    ("r0", True, r"r0 must be a number or an array of numbers, got True"),
                    ("r0", INF, r"r0\[0\] = inf is not finite")):
    case(lambda key=key, v=v: HarmonicBond([(0, 1)], **{"k": 1.0, "r0": 1.0, key: v}),
         r"HarmonicBond: " + msg)
for pairs, msg in (([(0, 1.5)], r"term indices must be integers, got dtype float64"),
                   ([(0, 0)], r"term 0 \(0, 0\) is degenerate"),
                   ([(0, 1, 2)], r"terms must have shape \(m, 2\), got \(1, 3\)"),
                   ([(0, -3)], r"pairs\[0\] = \[0, -3\] has a negative index"),
                   (np.array([[0, 2 ** 64 - 2]], np.uint64), r"pairs holds 18446744073709551614")):
    case(lambda pairs=pairs: HarmonicBond(pairs, 1.0, 1.0), r"HarmonicBond: " + msg)
for theta, msg in ((109.47, r"theta0 = 109.47 rad is outside \[0, pi\] \(degrees\? 109.47° is "
                            r"1.91061 rad\)"),
                   (-0.1, r"theta0 = -0.1 rad is outside \[0, pi\]"),
                   (3.5, r"theta0 = 3.5 rad is outside \[0, pi\] \(degrees\? 3.5° is"),
                   (181.0, r"theta0 = 181 rad is outside \[0, pi\]$"),
                   ("1.9", r"theta0 must be a number or an array of numbers, got '1.9'")):
    case(lambda theta=theta: HarmonicAngle([(0, 1, 2)], 1.0, theta), r"HarmonicAngle: " + msg)
case(lambda: HarmonicAngle([(0, 1, 2)], -1.0, 1.9), r"HarmonicAngle: k\[0\] = -1 eV/rad² must")
case(lambda: HarmonicAngle([(0, 1, 1)], 1.0, 1.9), r"HarmonicAngle: term 0 \(0, 1, 1\) is "
                                                   r"degenerate")
for n, msg in ((1.5, r"multiplicity n = 1.5 must be a whole number"),
               (-1.0, r"n\[0\] = -1 must be >= 0"), ("3", r"n must be a number")):
    case(lambda n=n: Dihedral([(0, 1, 2, 3)], 1.0, n, 0.0), r"Dihedral: " + msg)
case(lambda: Dihedral([(0, 1, 2, 3)], "k", 1, 0.0), r"Dihedral: k must be a number")
case(lambda: Dihedral([(0, 1, 2, 3)], 1.0, 1, NAN), r"Dihedral: phi0\[0\] = nan is not finite")

# ----------------------------------------------------------------------------- non-bonded
for kw, msg in ((dict(charges=[[0.4, -0.4]]), r"charges must be one number per atom \(1-D\), "
                                              r"got shape \(1, 2\)"),
                (dict(charges=["a", "b", "c"]), r"charges must be a number"),
                (dict(charges=[0.4, NAN, 0.0]), r"charges\[1\] = nan is not finite"),
                (dict(epsilon=[0.1, 0.1]), r"epsilon must be one number or one per atom \(3"),
                (dict(epsilon=-0.1), r"epsilon and sigma must be >= 0"),
                (dict(sigma=[3.0, -1.0, 3.0]), r"epsilon and sigma must be >= 0"),
                (dict(sigma="3"), r"sigma must be a number"),
                (dict(scale14_lj=-0.5), r"scale14_lj = -0.5 must be >= 0"),
                (dict(scale14_coulomb=1.5), r"scale14_coulomb = 1.5 must be <= 1"),
                (dict(scale14_coulomb="x"), r"scale14_coulomb must be a number"),
                (dict(alpha=-0.2), r"alpha must be >= 0, got -0.2"),
                (dict(alpha=NAN), r"alpha = nan is not finite"),
                (dict(exclusions=[(0, -1)]), r"exclusions\[0\] = \[0, -1\] has a negative"),
                (dict(exclusions=[(0.0, 1.0)]), r"exclusions must be integer atom indices"),
                (dict(exclusions=[0, 1, 2]), r"exclusions has 3 indices"),
                (dict(pairs14=[(0, 1.5)]), r"pairs14 must be integer atom indices"),
                (dict(pairs14=[(-1, 2)]), r"pairs14\[0\] = \[-1, 2\] has a negative index"),
                (dict(part="middle", split=(3.0, 4.0)), r"part must be one of .*'middle'"),
                (dict(split=(5.0, 4.0), part="near"), r"split needs 0 < r_in < r_out"),
                (dict(split=(3.0,), part="near"), r"split must be \(r_in, r_out\)"),
                (dict(split=(3.0, 9.0), part="near"), r"split needs .* <= cutoff \(8.0\), got \(3.0, 9.0\)"),
                (dict(part="near"), r"split=\(r_in, r_out\) and part='near' or 'far' go "
                                    r"together"),
                (dict(skin=-1.0), r"skin = -1 Å must be >= 0"),
                (dict(cutoff=-8.0), r"cutoff = -8 must be > 0")):
    case(lambda kw=kw: nb(**kw), r"NonBonded: " + msg)
case(lambda: DSFCoulomb([0.1, "x"], cutoff=8.0), r"DSFCoulomb: charges must be a number")
for force, msg in (([0.0, 0.0], r"force must have shape \(3,\) or \(n, 3\), got \(1, 2\)"),
                   ([0.0, NAN, 0.0], r"force must be finite")):
    case(lambda force=force: UniformField(force), r"UniformField: " + msg)


# ------------------------------------------------------------------------ custom potentials
@njit(KERNEL_SIGNATURE, cache=True)
def _zero(x, box, idx, params, iwork, fwork, forces):
    return 0.0


def _two_args(x, box):
    return 0.0


case(lambda: CustomPotential(lambda *a: 0.0), r"CustomPotential: kernel .* is not a Numba "
                                              r"@njit function")
case(lambda: CustomPotential(njit(_two_args)), r"CustomPotential '_two_args': the kernel takes 2 "
                                               r"arguments, the convention has 7")
case(lambda: CustomPotential(_zero, check="yes"), r"check must be True or False \(a boolean\), got 'yes'")
case(lambda: CustomPotential(_zero, iwork_size=-1), r"iwork_size must be an integer >= 0, got -1")
case(lambda: CustomPotential(_zero, fwork_size=2.5), r"fwork_size must be an integer >= 0, got "
                                                     r"2.5")
case(lambda: CustomPotential(_zero, params="abc"), r"params must be a numeric array, got 'abc'")
case(lambda: CustomPotential(_zero, params=np.zeros((1, 1, 1))), r"params must be 1-D or 2-D")
case(lambda: CustomPotential(_zero, terms=[(0, 1.5)]), r"terms must be a 2-D array of integer "
                                                       r"atom indices, got float64")

# -------------------------------------------------------------------------------- subsystems
for dt in (True, "0.1", NAN, INF, 0.0, -1.0, [1.0, 2.0], None, np.array([0.5, 0.5])):
    case(lambda dt=dt: Subsystem(HarmonicBond([(0, 1)], 1.0, 1.0), dt, name="b"),
         r"subsystem 'b': dt")
for particles, msg in (([], r"particles is empty"),
                       ([1.5, 2.0], r"particles must be a 1-D sequence of integer indices or a "
                                    r"boolean mask, got float64"),
                       ([[0, 1]], r"particles must be a 1-D sequence .* shape \(1, 2\)"),
                       ([1, 3, 3], r"particle 3 is listed more than once"),
                       (np.array([2 ** 64 - 1], np.uint64), r"particle index 18446744073709551615 "
                                                            r"is too large")):
    case(lambda p=particles: Subsystem(lj(), 1.0, particles=p, name="s"),
         r"subsystem 's': " + msg)
case(lambda: Subsystem(object(), 1.0, name="o"), r"subsystem 'o': potential must be a "
                                                 r"potentials.Potential or an ASE calculator, "
                                                 r"got object")
case(lambda: Subsystem(lj(), 1.0, name=""), r"name must be a non-empty string, got ''")
case(lambda: Subsystem(lj(), 1.0, name=5), r"name must be a non-empty string, got 5")


# -------------------------------------------------------------------------------- simulations
def _sim(atoms=None, subs=None, **kw):
    atoms = lj_cluster(n_side=2) if atoms is None else atoms
    subs = [Subsystem(lj(), 1.0)] if subs is None else subs
    return Simulation(atoms, subs, **kw)


def _atoms_with(**changes):
    atoms = lj_cluster(n_side=2)
    if "positions" in changes:
        pos = atoms.positions
        pos[1, 2] = changes["positions"]
        atoms.positions = pos
    if "velocity" in changes:
        v = atoms.get_velocities()
        v[2] = changes["velocity"]
        atoms.set_velocities(v)
    if "mass" in changes:
        m = atoms.get_masses()
        m[3] = changes["mass"]
        atoms.set_masses(m)
    return atoms


case(lambda: _sim(atoms="atoms"), r"atoms must be an ase.Atoms, got str")
case(lambda: _sim(atoms=Atoms()), r"atoms: the system has no atoms")
case(lambda: _sim(subs=[]), r"the subsystem list is empty")
case(lambda: _sim(subs=["lj"]), r"subsystem #0: expected avimd.Subsystem, got str")
case(lambda: _sim(atoms=_atoms_with(positions=NAN)), r"particle 1 has a non-finite position")
case(lambda: _sim(atoms=_atoms_with(positions=INF)), r"particle 1 has a non-finite position")
case(lambda: _sim(atoms=_atoms_with(velocity=(1e306, 0, 0))), r"particle 2 has a velocity "
                                                              r"\[1e\+306, 0.0, 0.0\]")
case(lambda: _sim(atoms=_atoms_with(velocity=(NAN, 0, 0))), r"particle 2 has a non-finite "
                                                            r"velocity")
case(lambda: _sim(atoms=_atoms_with(mass=0.0)), r"particle 3 \(Ar\) has mass 0.0")
case(lambda: _sim(atoms=_atoms_with(mass=-4.0)), r"particle 3 \(Ar\) has mass -4.0")
case(lambda: _sim(atoms=_atoms_with(mass=NAN)), r"particle 3 \(Ar\) has mass nan")


def _twice():
    s = Subsystem(lj(), 1.0)
    return _sim(subs=[s, s])


case(_twice, r"subsystem #1 is the same Subsystem object as #0")
case(lambda: _sim(subs=[Subsystem(lj(), 1.0, name="a"), Subsystem(lj(), 1.0, name="a")]),
     r"subsystem #1: name 'a' is already used by subsystem #0")
case(lambda: _sim(subs=[Subsystem(lj(), 1.0, particles=[0, 8], name="far")]),
     r"subsystem 'far' \(#0\): particle index 8 is out of range for 8 atoms")
case(lambda: _sim(subs=[Subsystem(HarmonicBond([(0, 9)], 1.0, 1.0), 1.0, name="b")]),
     r"subsystem 'b' \(#0\): HarmonicBond term 0 \(0, 9\) has atom index 9 out of range")
case(lambda: _sim(subs=[Subsystem(lj(exclusions=[(0, 12)]), 1.0, name="x")]),
     r"subsystem 'x' \(#0\): LennardJones exclusion 0 \(0, 12\) names an atom beyond the 8")
case(lambda: _sim(subs=[Subsystem(nb(), 1.0, name="q")]),
     r"subsystem 'q' \(#0\): NonBonded has 3 charges for 8 atoms")
case(lambda: _sim(subs=[Subsystem(UniformField(np.zeros((3, 3))), 1.0, name="f")]),
     r"subsystem 'f' \(#0\): UniformField has 3 force rows for 8 particles")
for key, v in (("max_displacement", 0.0), ("max_displacement", "5"), ("runaway_factor", -1.0),
               ("runaway_factor", True), ("max_displacement", NAN)):
    case(lambda key=key, v=v: _sim(**{key: v}), rf"Simulation: {key} must be a number > 0 or "
                                                rf"None, got {v!r}")


def _constrained(constraint):
    atoms = lj_cluster(n_side=2)
    atoms.set_constraint(constraint)
    return _sim(atoms=atoms)


case(lambda: _constrained(FixBondLengths([(0, 1)], bondlengths=[-2.0])),
     r"BondConstraints: length -2.0 of pair \(0, 1\) must be finite and > 0")
case(lambda: _constrained(FixedLine(0, [0.0, 0.0, 0.0])),
     r"FixedLine: direction \[.*\] of atom 0 must be finite and nonzero")
case(lambda: _constrained([FixCartesian(0, mask=(1, 0, 0)), FixedPlane(0, [0, 0, 1])]),
     r"FixedPlane on atom 0: atom 0 is already in FixCartesian on atom 0")


def _periodic_short_box():
    atoms = lj_cluster(n_side=2)
    atoms.set_cell([10.0, 10.0, 10.0])
    atoms.pbc = True
    return _sim(atoms=atoms)


case(_periodic_short_box, r"LennardJones cutoff 8 Å is longer than half the shortest periodic "
                          r"box length \(10 Å, half 5 Å\)")


def _skewed(cell, pbc):
    def build():
        atoms = lj_cluster(n_side=2)
        atoms.set_cell(cell)
        atoms.pbc = pbc
        return _sim(atoms=atoms)
    return build


case(_skewed([[20.0, 0, 0], [0, 20.0, 0], [5.0, 0, 20.0]], [True, False, True]),
     r"periodic axis 2: the cell vector \[5.0, 0.0, 20.0\] does not lie along axis 2.*a slab "
     r"periodic along a and b \(pbc=\(True, True, False\)\), a along x and b in the xy plane")
case(_skewed([[20.0, 5.0, 0], [0, 20.0, 0], [0, 0, 20.0]], True),
     r"triclinic cell .* is not lower triangular.*in_standard_form\(atoms\)")


# ------------------------------------------------------------------------------- runs, state
def _run(*args, **kw):
    sim = _sim()
    try:
        sim.run(*args, **kw)
    finally:
        assert sim.time == 0.0  # nothing ran
    return sim


for d in ("10", True, -1.0, NAN, INF, None, [1.0], b"1"):
    case(lambda d=d: _run(d), r"run: duration")
case(lambda: _run(1e30), r"run: t = 1e\+30 fs|beyond the longest run the event queue can hold")
for every in (0.0, -1.0, "x", NAN):
    case(lambda every=every: _run(10.0, interval=every), r"run: interval")
case(lambda: _run(10.0, writers=[object()]), r"writer <object .*> has no write\(\) method")
case(lambda: _run(10.0, writers=[3]), r"writer 3 has no write\(\) method")


def _set(**kw):
    sim = _sim()
    sim.set_state(**kw)


case(lambda: _set(positions=np.zeros((3, 3))), r"set_state: positions must have shape \(8, 3\), "
                                               r"got \(3, 3\)")
case(lambda: _set(velocities="fast"), r"set_state: velocities must be a numeric")
case(lambda: _set(positions=np.full((8, 3), NAN)), r"particle 0 has a non-finite position")
case(lambda: _set(velocities=np.full((8, 3), 1e306)), r"particle 0 has a velocity .* kinetic "
                                                      r"energy is not finite")

# ------------------------------------------------------------------------------------ builders
case(lambda: water_box(0), r"water_box: n_molecules must be >= 1, got 0")
case(lambda: water_box(8, density=-1.0), r"water_box: density must be > 0 g/cm\^3, got -1.0")
case(lambda: water_box(8, model="tip99"), r"tip99")
case(lambda: water_subsystems(water_box(8), dt="0.5"), r"water_subsystems: dt must be one step "
                                                       r"or a dict of steps .* got '0.5'")
case(lambda: water_subsystems(water_box(8), dt={"bonds": 1.0}),
     r"water_subsystems: dt needs the keys bonds, angles, nonbonded; missing")
case(lambda: water_subsystems(water_box(27), dt=1.0, cutoff=4.0, split_by="residue",
                              split=(2.0, 3.0)), r"split_by must be 'atom' or 'molecule', got "
                                                 r"'residue'")
case(lambda: water_subsystems(water_box(27), dt=1.0, cutoff=4.0, near_skin=0.3),
     r"near_skin needs a split")
case(lambda: water_subsystems(lj_cluster(n_side=3), dt=1.0), r"atom 0 is Ar, expected O")
case(lambda: water_subsystems(lj_cluster(n_side=2), dt=1.0), r"8 atoms are not whole O H H")


# --------------------------------------------------------------------------------- H5MD writer
def _writer(tmp_path=None, **kw):
    import tempfile
    from pathlib import Path

    folder = Path(tempfile.mkdtemp())
    return H5MDWriter(folder / "x.h5md", _sim(**kw.pop("sim", {})), **kw)


case(lambda: _writer(fields=("position", "charge")), r"fields must be a non-empty subset")
case(lambda: _writer(fields=()), r"fields must be a non-empty subset")
case(lambda: _writer(precision="half"), r"precision must be 'double' or 'single', got 'half'")
case(lambda: _writer(overwrite="no"), r"H5MDWriter: overwrite must be True or False \(a boolean\), got "
                                      r"'no'")
case(lambda: _writer(append=1), r"H5MDWriter: append must be True or False \(a boolean\), got 1")
case(lambda: _writer(sim={"subs": [Subsystem(lj(), 1.0, name="a/b")]}),
     r"subsystem name 'a/b' cannot name an H5MD observable")
case(lambda: _writer(sim={"subs": [Subsystem(lj(), 1.0, name="énergie")]}),
     r"subsystem name 'énergie' cannot name an H5MD observable")


@pytest.mark.parametrize("call, pattern, error", CASES)
def test_bad_input_is_refused_naming_the_value(call, pattern, error):
    with pytest.raises(error, match=pattern):
        call()


# -------------------------------------------------------------------- configs and the CLI
CONFIG = """
[system]
builder = "polymer_cluster"
options = { n_chains = 2, n_beads = 4, seed = 0 }

[velocities]
temperature_K = 30.0
seed = 1

[[subsystems]]
potential = "HarmonicBond"
dt_fs = 4.0
parameters = { pairs = "bonds", k = 2.0, r0 = 3.8 }

[[subsystems]]
potential = "LennardJones"
dt_fs = 10.0
select = "all"
parameters = { epsilon = 0.0104, sigma = 3.4, cutoff = 8.5 }

[run]
duration_ps = 0.12
sync_fs = 20.0

[output]
h5md = "out.h5md"
interval_fs = 40.0
"""

CONFIG_CASES = [
    ('builder = "polymer_cluster"', 'builder = "crystal"', r"system.builder = 'crystal': "
                                                           r"expected one of"),
    ("seed = 0 }", "seed = 0, chains = 3 }", r"system.options .* do not fit the "
                                             r"polymer_cluster builder"),
    ("temperature_K = 30.0", "temperature_K = -30.0", r"velocities.temperature_K = -30.0"),
    ("temperature_K = 30.0", 'temperature_K = "hot"', r"velocities.temperature_K = 'hot'"),
    ("seed = 1", 'seed = "one"', r"velocities.seed = 'one': expected an integer"),
    ("dt_fs = 4.0", "dt_fs = 0.0", r"subsystems\[0\].dt_fs = 0.0: expected a number > 0"),
    ("dt_fs = 4.0", 'dt_fs = "4"', r"subsystems\[0\].dt_fs = '4': expected a finite number"),
    ("dt_fs = 4.0", "dt_fs = true", r"subsystems\[0\].dt_fs = True: expected a finite number"),
    ("k = 2.0,", 'k = "2.0",', r"subsystems\[0\].parameters.k = '2.0': expected a number"),
    ("k = 2.0,", "k = -2.0,", r"subsystems\[0\]: HarmonicBond: k\[0\] = -2 eV/Å² must be >= 0"),
    ('pairs = "bonds"', 'pairs = "bends"', r"subsystems\[0\].parameters.pairs = 'bends'"),
    ("r0 = 3.8 }", "r0 = 3.8, kk = 1 }", r"subsystems\[0\].parameters do not fit HarmonicBond"),
    ("epsilon = 0.0104", "epsilon = -0.0104", r"LennardJones: epsilon = -0.0104 eV must be >= 0"),
    ('select = "all"', 'select = "everything"', r"subsystems\[1\].select = 'everything'"),
    ('select = "all"', "select = { range = [0, 99] }", r"select.range = \[0, 99\]: expected .* "
                                                       r"stop <= 8"),
    ('select = "all"', "select = { range = [0.5, 3] }", r"select.range = \[0.5, 3\]: expected "
                                                        r"\[start, stop\] integers"),
    ('select = "all"', 'select = { mdanalysis = "nonsense ((" }', r"select.mdanalysis = "
                                                                  r"'nonsense \(\('"),
    ('select = "all"', 'select = { colour = "red" }', r"subsystems\[1\].select"),
    ("duration_ps = 0.12", "duration_ps = 0.13", r"run.duration_ps = 0.13: expected a whole "
                                                 r"number of run.sync_fs = 20 fs intervals"),
    ("duration_ps = 0.12", "duration_ps = 1e20", r"run.duration_ps = 1e\+20"),
    ("duration_ps = 0.12", "duration_ps = -1.0", r"run.duration_ps = -1.0: expected a number > 0"),
    ("sync_fs = 20.0", "sync_fs = 500.0", r"run.sync_fs = 500.0: expected at most "
                                          r"run.duration_ps = 0.12 ps"),
    ("sync_fs = 20.0", "sync_fs = 25.0", r"run.duration_ps = 0.12: expected a whole number"),
    ("interval_fs = 40.0", "interval_fs = 30.0", r"output.interval_fs = 30.0: expected a "
                                                 r"multiple of run.sync_fs = 20"),
    ("interval_fs = 40.0", "interval_fs = 40.0\noverwrite = \"false\"",
     r"output.overwrite = 'false': expected true or false"),
    ("interval_fs = 40.0", "interval_fs = 40.0\noverwrite = 1",
     r"output.overwrite = 1: expected true or false"),
    ("interval_fs = 40.0", "interval_fs = 40.0\ntraj = \"out.h5md\"",
     r"output.traj and output.h5md are the same file"),
    ("interval_fs = 40.0", "interval_fs = 40.0\ncheckpoint_interval_fs = 40.0",
     r"output.checkpoint_interval_fs needs output.checkpoint"),
    ('h5md = "out.h5md"', 'h5md = "no/such/folder/out.h5md"', r"folder .* does not exist"),
    ("[run]", "[run]\nlength = 2", r"unknown key run.length"),
    ("[output]", "[outputs]", r"unknown section \[outputs\]"),
    ('potential = "HarmonicBond"', 'potential = "Spring"', r"subsystems\[0\].potential = "
                                                           r"'Spring'"),
]


@pytest.mark.parametrize("old, new, pattern", CONFIG_CASES,
                         ids=[f"cfg {i:02d}" for i in range(len(CONFIG_CASES))])
def test_bad_config_is_refused_before_anything_is_written(tmp_path, old, new, pattern):
    assert old in CONFIG
    path = tmp_path / "bad.toml"
    path.write_text(CONFIG.replace(old, new, 1))
    with pytest.raises(InputError, match=pattern):  # ConfigError, or a path's InputError
        Config.from_file(path).run(quiet=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]


@pytest.mark.parametrize("args, code, pattern", [
    (["run", "--duration", "-1"], 2, r"argument --duration: '-1' must be a finite number > 0"),
    (["run", "--duration", "abc"], 2, r"argument --duration: 'abc' is not a number"),
    (["run", "--tol-momentum", "0"], 2, r"argument --tol-momentum: '0' must be a finite"),
    (["check", "missing.h5md"], 2, r"'missing.h5md' does not exist"),
    (["check", "x.h5md", "--dt", "nan"], 2, r"argument --dt: 'nan' must be a finite number"),
    (["compare", "missing.toml"], 2, r"config 'missing.toml' does not exist"),
    (["run", "missing.toml"], 2, r"config 'missing.toml' does not exist"),
    (["run", "--restart", "missing.npz"], 2, r"--restart .missing.npz.: no such checkpoint file"),
])
def test_cli_bad_arguments_exit_2_naming_them(tmp_path, monkeypatch, capsys, args, code,
                                              pattern):
    monkeypatch.chdir(tmp_path)
    try:
        got = main(args)
    except SystemExit as stop:  # argparse's own refusals
        got = stop.code
    assert got == code
    assert __import__("re").search(pattern, capsys.readouterr().err)


def test_there_are_at_least_150_cases():
    assert len(CASES) + len(CONFIG_CASES) + 8 >= 150
    assert not math.isnan(len(CASES))
