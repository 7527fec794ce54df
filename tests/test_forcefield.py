"""OpenMM systems imported as avimd subsystems (avimd.forcefield), against OpenMM's Reference
platform (double precision) force by force, and PME against a plain numpy Ewald sum."""

import math
import os

import numpy as np
import pytest
from ase import units

from avimd import InputError, Simulation, Subsystem
from avimd.forcefield import DA, KJ_PER_MOL, from_openmm, from_openmm_files
from avimd.system import box_lengths

openmm = pytest.importorskip("openmm", reason="openmm is not installed (pip install .[test])")
from openmm import app  # noqa: E402
from openmm import unit as u  # noqa: E402

DATA = os.path.join(os.path.dirname(openmm.__file__), "app", "data")
PS = 1000 * units.fs
FORCE = KJ_PER_MOL / 10  # (kJ/mol/nm) in eV/Å


def villin(method, constraints=None, rigid_water=False, solvent=True, tol=5e-4,
           forcefield=("amber14-all.xml", "amber14/tip3pfb.xml"), switch_nm=None):
    """The villin headpiece in water shipped with OpenMM (8867 atoms), amber14-all +
    amber14/tip3pfb, or the peptide alone (water and ions deleted)."""
    pdb = app.PDBFile(os.path.join(DATA, "test.pdb"))
    top, pos = pdb.topology, pdb.positions
    if not solvent:
        modeller = app.Modeller(top, pos)
        modeller.deleteWater()
        modeller.delete([r for r in modeller.topology.residues()
                         if r.name.upper() in ("CL", "NA")])
        top, pos = modeller.topology, modeller.positions
    ff = app.ForceField(*forcefield)
    kw = dict(nonbondedCutoff=0.9 * u.nanometer) if method != app.NoCutoff else {}
    if switch_nm is not None:
        kw["switchDistance"] = switch_nm * u.nanometer
    system = ff.createSystem(top, nonbondedMethod=method, constraints=constraints,
                             rigidWater=rigid_water, ewaldErrorTolerance=tol, **kw)
    return system, top, pos


def reference_context(system, positions, integrator=None):
    ctx = openmm.Context(system, integrator or openmm.VerletIntegrator(1e-3),
                         openmm.Platform.getPlatformByName("Reference"))
    ctx.setPositions(positions)
    return ctx


def openmm_parts(system, positions):
    """{force label: (energy [eV], forces [eV/Å])}, one force group each; a force is labelled
    by its class name, a second one of a class ``Class#2``, as from_openmm names them."""
    for k, f in enumerate(system.getForces()):
        f.setForceGroup(k)
    ctx = reference_context(system, positions)
    out, seen = {}, {}
    for k, f in enumerate(system.getForces()):
        s = ctx.getState(getEnergy=True, getForces=True, groups={k})
        name = type(f).__name__
        seen[name] = seen.get(name, 0) + 1
        label = name if seen[name] == 1 else f"{name}#{seen[name]}"
        out[label] = (s.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole) * KJ_PER_MOL,
                      s.getForces(asNumpy=True)._value * FORCE)
    return out


def avimd_parts(atoms, subsystems):
    """{force class name: (energy, forces)}: the parts of each OpenMM force summed."""
    x = atoms.get_positions()
    box = box_lengths(atoms.cell.array, atoms.pbc)  # (6,) for a triclinic box
    out = {}
    for s in subsystems:
        e, f = s.potential.evaluate(x, box)
        key = s.name.split(".")[0]
        e0, f0 = out.get(key, (0.0, 0.0))
        out[key] = (e0 + e, f0 + f)
    return out


def compare(system, top, pos, bonded_rel=1e-9, force_rel=1e-5, energy_rel=1e-9):
    """Per OpenMM force: relative energy error and max force error over the RMS force."""
    atoms, subs = from_openmm(system, pos, 1.0 * units.fs, topology=top)
    ref = openmm_parts(system, pos)
    ours = avimd_parts(atoms, subs)
    assert set(ours) == set(ref) - {"CMMotionRemover"}
    report = {}
    for name, (e, f) in ours.items():
        e0, f0 = ref[name]
        rms = np.sqrt((f0 ** 2).sum(axis=1).mean())
        report[name] = (abs(e - e0) / abs(e0), np.abs(f - f0).max() / rms)
        tol = bonded_rel if name != "NonbondedForce" else energy_rel
        assert report[name][0] < tol, (name, report[name])
        assert report[name][1] < force_rel, (name, report[name])
    return atoms, subs, report


@pytest.fixture(scope="module")
def villin_pme():
    return villin(app.PME)


def test_villin_pme_equals_openmm_reference_per_force(villin_pme):
    """PME (tolerance 5e-4, alpha and grid by OpenMM's rule): every force to round-off, since
    the same algorithm (order-5 B-splines, the same grid and moduli) is computed; measured
    1e-12 relative on the non-bonded energy, 1.3e-13 of the RMS force."""
    system, top, pos = villin_pme
    atoms, subs, report = compare(system, top, pos)
    names = [s.name for s in subs]
    assert names == ["HarmonicBondForce", "NonbondedForce.direct", "NonbondedForce.exceptions",
                     "NonbondedForce.reciprocal", "NonbondedForce.direct.exclusions",
                     "PeriodicTorsionForce", "HarmonicAngleForce"]
    assert any("CMMotionRemover dropped" in n for n in atoms.info["openmm_notes"])
    ctx = reference_context(system, pos)
    nb = [f for f in system.getForces() if isinstance(f, openmm.NonbondedForce)][0]
    alpha, nx, ny, nz = nb.getPMEParametersInContext(ctx)
    recip = subs[3].potential
    assert recip.grid == (nx, ny, nz)
    assert recip.alpha == pytest.approx(alpha / 10, rel=1e-14)
    assert len(atoms) == 8867 and atoms.pbc.all()
    mass = system.getParticleMass(0).value_in_unit(u.dalton)
    assert atoms.get_masses()[0] == pytest.approx(mass * DA, rel=1e-15)


@pytest.mark.parametrize("method", ["Ewald", "CutoffPeriodic"])
def test_villin_ewald_and_reaction_field_equal_openmm_reference(method):
    system, top, pos = villin(getattr(app, method))
    _, subs, _ = compare(system, top, pos)
    direct = [s for s in subs if s.name == "NonbondedForce.direct"][0].potential
    assert direct.method == ("ewald" if method == "Ewald" else "cutoff")
    assert direct.dispersion_correction


def test_peptide_in_vacuum_no_cutoff_equals_openmm_reference():
    system, top, pos = villin(app.NoCutoff, solvent=False)
    atoms, subs, report = compare(system, top, pos)
    assert not atoms.pbc.any() and len(atoms) < 1000
    assert "NonbondedForce.reciprocal" not in [s.name for s in subs]


CHARMM = ("charmm36.xml", "charmm36/water.xml")


def test_charmm36_equals_openmm_reference_per_force():
    """CHARMM36 as OpenMM builds it: harmonic impropers (CustomTorsionForce), Lennard-Jones by
    type pair with NBFIX (CustomNonbondedForce, switched from 0.75 nm) and the 1-4 LJ pairs
    (CustomBondForce) beside charges-only NonbondedForce, CMAP and Urey-Bradley bonds; villin in
    water, reaction field (PME's reciprocal part is the amber tests'). Measured: every energy
    to 1e-13 relative, forces to 1e-12 of the RMS force."""
    system, top, pos = villin(app.CutoffPeriodic, forcefield=CHARMM, switch_nm=0.75)
    cnb = [f for f in system.getForces() if isinstance(f, openmm.CustomNonbondedForce)][0]
    assert cnb.getUseSwitchingFunction()
    atoms, subs, report = compare(system, top, pos)
    names = {s.name: s.potential for s in subs}
    assert {"CustomTorsionForce", "CustomBondForce", "CustomNonbondedForce",
            "CMAPTorsionForce"} <= set(names)
    lj = names["CustomNonbondedForce"]
    assert lj.switch == pytest.approx(7.5) and lj.cutoff == pytest.approx(9.0)
    assert lj.acoef.shape[0] > 10  # the LJ types of villin and water
    # the run: momentum kept, the switched LJ a smooth part of it
    sim = Simulation(atoms, subs)
    p0 = sim.linear_momentum()
    sim.run(4 * units.fs)
    assert np.abs(sim.linear_momentum() - p0).max() < 1e-9


def test_charmm36_peptide_in_vacuum_no_cutoff_equals_openmm_reference():
    system, top, pos = villin(app.NoCutoff, solvent=False, forcefield=CHARMM)
    atoms, subs, report = compare(system, top, pos)
    assert not atoms.pbc.any()
    assert [s.potential.method for s in subs if s.name == "CustomNonbondedForce"] == \
        ["nocutoff"]


#: The custom forms of OpenMM's CHARMM and AMBER builders, as they write them: charmm36.xml
#: (app/forcefield.py), CharmmPsfFile (app/charmmpsffile.py, pi printed with %f) and
#: AmberPrmtopFile (app/internal/amber_file_parser.py): (improper, LJ table, whether the LJ
#: table holds sqrt(A)).
OPENMM_FORMS = [
    ("k*(theta-theta0)^2",
     "acoef(type1, type2)/r^12 - bcoef(type1, type2)/r^6;", False),
    ("k*min(dtheta, 2*pi-dtheta)^2; dtheta = abs(theta-theta0);pi = %f;" % math.pi,
     "(a/r6)^2-b/r6; r6=r^6;a=acoef(type1, type2);b=bcoef(type1, type2)", True),
    (f"k*min(dtheta, 2*{math.pi}-dtheta)^2; dtheta = abs(theta-theta0)",
     "(a/r6)^2-b/r6; r6=r^6;a=acoef(type1, type2);b=bcoef(type1, type2);", True),
]


@pytest.mark.parametrize("improper, table, root", OPENMM_FORMS, ids=["charmm36.xml", "psf",
                                                                        "prmtop"])
def test_custom_forms_beyond_villin_and_their_refusals(improper, table, root):
    """Each builder's forms: impropers away from zero (theta0 of both signs: OpenMM's dihedral
    sign; the folded form past |phi - phi0| = pi), LJ by type pair with a cutoff and without;
    and what is refused by name: another expression, interaction groups, a long-range
    correction without a periodic box."""
    rng = np.random.default_rng(3)
    n = 12
    system = openmm.System()
    for _ in range(n):
        system.addParticle(12.0)
    pos = rng.uniform(0.0, 0.8, (n, 3))
    imp = openmm.CustomTorsionForce(improper)
    imp.addPerTorsionParameter("k")
    imp.addPerTorsionParameter("theta0")
    for t in range(8):
        quad = rng.choice(n, 4, replace=False)
        imp.addTorsion(*map(int, quad), [float(rng.uniform(10, 100)),
                                         float(rng.uniform(-3.0, 3.0))])
    system.addForce(imp)
    lj = openmm.CustomNonbondedForce(table)
    lj.addPerParticleParameter("type")
    a = rng.uniform(1e-6, 4e-6, (3, 3))
    b = rng.uniform(1e-3, 4e-3, (3, 3))
    a, b = a + a.T, b + b.T
    if root:  # the table holds sqrt(A): (a/r^6)^2
        a = np.sqrt(a)
    lj.addTabulatedFunction("acoef", openmm.Discrete2DFunction(3, 3, a.T.ravel().tolist()))
    lj.addTabulatedFunction("bcoef", openmm.Discrete2DFunction(3, 3, b.T.ravel().tolist()))
    for i in range(n):
        lj.addParticle([float(i % 3)])
    lj.addExclusion(0, 1)
    lj.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffNonPeriodic)
    lj.setCutoffDistance(0.6)
    lj.setUseSwitchingFunction(True)
    lj.setSwitchingDistance(0.5)
    system.addForce(lj)
    atoms, subs, report = compare(system, None, pos * u.nanometer)
    assert set(report) == {"CustomTorsionForce", "CustomNonbondedForce"}
    folded = subs[0].potential
    if "min" in improper:  # some terms lie past the fold, where it matters
        phi = np.array([atoms.get_dihedral(*q, mic=False) for q in folded.terms])
        dist = np.abs((np.radians(phi) + np.pi) % (2 * np.pi) - np.pi
                      - folded.parameters()["phi0"])
        assert (dist > np.pi).any()
    lj.setNonbondedMethod(openmm.CustomNonbondedForce.NoCutoff)  # every pair, no switch
    atoms, subs, report = compare(system, None, pos * u.nanometer)
    assert subs[1].potential.method == "nocutoff" and subs[1].potential.switch is None
    lj.setNonbondedMethod(openmm.CustomNonbondedForce.CutoffNonPeriodic)
    lj.setUseLongRangeCorrection(True)  # (a correction needs a periodic box)
    with pytest.raises(InputError, match="long-range correction needs a box periodic"):
        Simulation(*from_openmm(system, pos, 1.0))
    lj.setUseLongRangeCorrection(False)
    with pytest.raises(InputError, match="is not periodic .* in a periodic system"):
        from_openmm(system, pos, 1.0, box_vectors=3.0 * np.eye(3))
    other = openmm.CustomTorsionForce("k*(1-cos(theta-theta0))")
    other.addPerTorsionParameter("k")
    other.addPerTorsionParameter("theta0")
    system.addForce(other)
    with pytest.raises(InputError, match=r"force #2 is a CustomTorsionForce with energy "
                                         r"'k\*\(1-cos\(theta-theta0\)\)'"):
        from_openmm(system, pos, 1.0)
    system.removeForce(2)
    lj.addInteractionGroup([0, 1], [2, 3])
    with pytest.raises(InputError, match="interaction groups"):
        from_openmm(system, pos, 1.0)


GROMACS_TOP = """
[ defaults ]
; nbfunc comb-rule gen-pairs fudgeLJ fudgeQQ
1 3 yes 0.5 0.5

[ atomtypes ]
CT  6 12.011 0.0 A 0.350 0.276144
HC  1  1.008 0.0 A 0.250 0.125520
OX  8 15.999 0.0 A 0.312 0.711280

[ moleculetype ]
MOL 3

[ atoms ]
1 CT 1 MOL C1 1 -0.18 12.011
2 HC 1 MOL H1 1  0.06  1.008
3 HC 1 MOL H2 1  0.06  1.008
4 CT 1 MOL C2 2 -0.12 12.011
5 OX 1 MOL O1 2 -0.30 15.999
6 HC 1 MOL H3 2  0.48  1.008

[ bonds ]
1 2 1 0.109 284512.0
1 3 1 0.109 284512.0
1 4 1 0.1529 224262.4
4 5 2 0.143 8180000.0
5 6 1 0.0945 462750.4

[ angles ]
2 1 3 1 107.8 276.144
2 1 4 1 110.7 313.8
3 1 4 1 110.7 313.8
1 4 5 2 109.5 520.0
4 5 6 1 108.5 460.24

[ pairs ]
2 5 1
3 5 1
1 6 1

[ dihedrals ]
1 2 3 4 2 35.0 20.0
2 1 4 5 1 0.0 1.2 3
3 1 4 5 1 0.0 1.2 3
1 4 5 6 1 0.0 2.0 1

[ system ]
an OPLS-like molecule, combination rule 3

[ molecules ]
MOL 8
"""


def test_gromacs_topology_with_combination_rule_3_equals_openmm_reference(tmp_path):
    """GromacsTopFile's custom forms (combination rule 3, OPLS's): Lennard-Jones from per-atom
    roots of C6 and C12 (CustomNonbondedForce with its long-range correction), its 1-4 pairs
    (CustomBondForce -C/r^6+A/r^12), a harmonic improper (type 2 dihedral) and GROMOS's quartic
    bond and cosine angle (types 2), beside harmonic bonds, angles and periodic torsions. Every force to round-off but the long-range correction, a
    constant that OpenMM integrates numerically: ours (analytic) is its value to 1e-6."""
    (tmp_path / "mol.top").write_text(GROMACS_TOP)
    box = [openmm.Vec3(3, 0, 0), openmm.Vec3(0, 3, 0), openmm.Vec3(0, 0, 3)]
    top = app.GromacsTopFile(str(tmp_path / "mol.top"), periodicBoxVectors=box)
    system = top.createSystem(nonbondedMethod=app.CutoffPeriodic,
                              nonbondedCutoff=0.9 * u.nanometer)
    rng = np.random.default_rng(0)
    mol = np.array([[0, 0, 0], [-0.05, 0.09, 0.02], [-0.05, -0.09, 0.03], [0.15, 0, 0],
                    [0.2, 0.13, 0.01], [0.29, 0.14, 0.05]])
    pos = np.concatenate([mol + 1.5 * np.array(c) + 0.3 + rng.normal(scale=0.01, size=(6, 3))
                          for c in np.ndindex(2, 2, 2)]) * u.nanometer
    forms = {f.getName(): getattr(f, "getEnergyFunction", lambda: "")()
             for f in system.getForces()}
    assert forms["LennardJonesForce"] == "A1*A2/r^12-C1*C2/r^6"
    assert forms["LennardJonesExceptions"] == "-C/r^6+A/r^12"
    assert forms["HarmonicTorsionForce"].startswith("0.5*k*(thetap-theta0)^2")
    assert forms["GROMOSBondForce"] == "0.25*k*(r^2-r0^2)^2"
    assert forms["GROMOSAngleForce"] == "0.5*k*(cos(theta)-cos(theta0))^2"
    cnb = [f for f in system.getForces() if isinstance(f, openmm.CustomNonbondedForce)][0]
    assert cnb.getUseLongRangeCorrection()
    lrc_openmm = [openmm_parts(system, pos)["CustomNonbondedForce"][0]]
    cnb.setUseLongRangeCorrection(False)
    atoms, subs, report = compare(system, top.topology, pos)  # everything at round-off
    lrc_openmm.append(openmm_parts(system, pos)["CustomNonbondedForce"][0])
    lj = [s.potential for s in subs if s.name == "CustomNonbondedForce"][0]
    assert not lj.dispersion_correction
    cnb.setUseLongRangeCorrection(True)
    atoms, subs = from_openmm(system, pos, 1.0 * units.fs, topology=top.topology)
    lj = [s.potential for s in subs if s.name == "CustomNonbondedForce"][0]
    assert lj.dispersion_correction and lj.acoef.shape == (3, 3)  # a type per atom type
    ours = lj.dispersion_energy(np.array([30.0, 30.0, 30.0]))
    theirs = lrc_openmm[0] - lrc_openmm[1]
    assert ours < 0 and abs(ours - theirs) < 1e-6 * abs(theirs), (ours, theirs)
    e_with, _ = lj.evaluate(atoms.get_positions(), np.array([30.0, 30.0, 30.0]))
    assert e_with == pytest.approx(lrc_openmm[0], rel=1e-6)
    # an H5MD file's connectivity holds every bond, the GROMOS ones too
    import h5py

    from avimd import H5MDWriter

    writer = H5MDWriter(tmp_path / "mol.h5md", Simulation(atoms, subs))
    writer.write()
    writer.close()
    with h5py.File(tmp_path / "mol.h5md", "r") as f:
        bonds = {tuple(sorted(b)) for b in f["connectivity/bonds"][()].tolist()}
    assert len(bonds) == 5 * 8 and (3, 4) in bonds  # the type-2 bond of the first molecule


def test_cmap_of_amber19_equals_openmm_reference():
    """ff19SB (amber19-all) brings CMAP correction maps: the peptide in vacuum, every force
    (CMAPTorsionForce through bicubic patches of periodic-spline derivatives) to round-off."""
    system, top, pos = villin(app.NoCutoff, solvent=False,
                              forcefield=("amber19-all.xml",))
    assert any(isinstance(f, openmm.CMAPTorsionForce) for f in system.getForces())
    _, subs, report = compare(system, top, pos)
    assert "CMAPTorsionForce" in report


def test_cutoff_nonperiodic_switch_and_rb_torsions_equal_openmm():
    """A water box (OpenMM's tip3p.pdb) with CutoffNonPeriodic, then CutoffPeriodic with the
    LJ switch and the dispersion correction, plus random Ryckaert-Bellemans torsions."""
    pdb = app.PDBFile(os.path.join(DATA, "tip3p.pdb"))
    ff = app.ForceField("amber14/tip3pfb.xml")
    rng = np.random.default_rng(3)
    for method, switch in ((app.CutoffNonPeriodic, False), (app.CutoffPeriodic, True)):
        system = ff.createSystem(pdb.topology, nonbondedMethod=method,
                                 nonbondedCutoff=0.8 * u.nanometer, rigidWater=False)
        nb = [f for f in system.getForces() if isinstance(f, openmm.NonbondedForce)][0]
        if switch:
            nb.setUseSwitchingFunction(True)
            nb.setSwitchingDistance(0.65)
            nb.setUseDispersionCorrection(True)
        rb = openmm.RBTorsionForce()  # a water's three atoms and the nearest other oxygen
        x = pdb.positions.value_in_unit(u.nanometer)
        oxygens = np.arange(0, system.getNumParticles(), 3)
        for w in rng.choice(oxygens, 12, replace=False):
            d = np.linalg.norm(np.array([x[o] for o in oxygens]) - np.array(x[w]), axis=1)
            d[oxygens == w] = np.inf
            rb.addTorsion(int(w + 1), int(w), int(w + 2), int(oxygens[np.argmin(d)]),
                          *rng.normal(scale=2.0, size=6))
        system.addForce(rb)
        _, subs, report = compare(system, pdb.topology, pdb.positions)
        assert "RBTorsionForce" in report
        direct = [s for s in subs if s.name == "NonbondedForce.direct"][0].potential
        assert (direct.switch is not None) == switch


def _charges_system(n, box_nm, charges, method, tol):
    system = openmm.System()
    system.setDefaultPeriodicBoxVectors(*(np.eye(3) * box_nm))
    nb = openmm.NonbondedForce()
    for q in charges:
        system.addParticle(20.0)
        nb.addParticle(float(q), 0.3, 0.4)
    nb.setNonbondedMethod(method)
    nb.setCutoffDistance(0.45 * box_nm)
    nb.setEwaldErrorTolerance(tol)
    nb.setUseDispersionCorrection(False)
    nb.addException(0, 1, 0.0, 0.3, 0.0)  # an exclusion: its reciprocal part comes out
    nb.addException(2, 3, 0.25 * charges[2] * charges[3], 0.3, 0.2)  # a scaled pair
    system.addForce(nb)
    return system


def _charged(n=40):
    """n random charges summing to +1 e in a 2 nm box [nm], the pairs (0, 1) and (2, 3) of
    _charges_system's exceptions close."""
    rng = np.random.default_rng(5)
    q = rng.normal(size=n)
    q += (1.0 - q.sum()) / n
    pos = rng.uniform(0, 2.0, size=(n, 3))
    pos[1] = pos[0] + 0.1
    pos[3] = pos[2] + [0.0, 0.12, 0.0]
    return q, pos


def test_net_charge_and_exceptions_under_pme_equal_openmm():
    """A charged system (net +1 e): the neutralising background term, an exclusion's
    reciprocal correction and a scaled exception, PME and Ewald."""
    n = 40
    q, pos = _charged(n)
    for method in (openmm.NonbondedForce.PME, openmm.NonbondedForce.Ewald):
        system = _charges_system(n, 2.0, q, method, 1e-5)
        atoms, subs = from_openmm(system, pos, 1.0)
        ctx = reference_context(system, pos)
        s = ctx.getState(getEnergy=True, getForces=True)
        e0 = s.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole) * KJ_PER_MOL
        f0 = s.getForces(asNumpy=True)._value * FORCE
        x, box = atoms.get_positions(), np.diag(atoms.cell.array).copy()
        e = sum(sub.potential.evaluate(x, box)[0] for sub in subs)
        f = sum(sub.potential.evaluate(x, box)[1] for sub in subs)
        assert abs(e - e0) < 1e-11 * abs(e0) + 1e-11
        assert np.abs(f - f0).max() < 1e-11 * np.abs(f0).max()


def numpy_ewald(x, q, box, alpha, r_max, k_max, ke):
    """The Ewald sum of point charges written out in plain numpy: real-space images up to
    r_max, wave vectors |n| <= k_max, the self term and the neutral background."""
    n = len(x)
    energy = 0.0
    shifts = np.array([(a, b, c) for a in range(-2, 3) for b in range(-2, 3)
                       for c in range(-2, 3)]) * box
    for i in range(n):
        d = x[i] - x[None, :, :] + shifts[:, None, :]  # (images, n, 3)
        r = np.linalg.norm(d, axis=2)
        mask = (r > 0) & (r < r_max)
        energy += 0.5 * q[i] * np.sum((q[None, :] * np.vectorize(math.erfc)(alpha * r) /
                                       np.where(r > 0, r, 1.0))[mask])
    grid = np.array([(a, b, c) for a in range(-k_max, k_max + 1)
                     for b in range(-k_max, k_max + 1) for c in range(-k_max, k_max + 1)
                     if (a, b, c) != (0, 0, 0)])
    k = 2 * np.pi * grid / box
    k2 = (k ** 2).sum(axis=1)
    s = (q[None, :] * np.exp(1j * k @ x.T)).sum(axis=1)
    volume = np.prod(box)
    energy += np.sum(2 * np.pi / volume * np.exp(-k2 / (4 * alpha ** 2)) / k2 * np.abs(s) ** 2)
    energy -= alpha / np.sqrt(np.pi) * np.sum(q ** 2)
    energy -= np.pi * q.sum() ** 2 / (2 * volume * alpha ** 2)
    return ke * energy


def test_pme_converges_to_a_plain_numpy_ewald_sum():
    """PME plus the erfc real-space part against the Ewald sum written out in numpy: the
    error falls with the tolerance (OpenMM's rule for alpha and the grid) and reaches 1e-6
    relative at tolerance 1e-6."""
    import potentials
    from potentials.ewald import pme_parameters

    rng = np.random.default_rng(11)
    n, box = 24, np.array([11.0, 12.0, 13.0])
    x = rng.uniform(0, 1, size=(n, 3)) * box
    q = rng.normal(size=n)
    q -= q.mean()
    cutoff = 5.4
    errors = []
    for tol in (1e-3, 1e-4, 1e-5, 1e-6):
        alpha, grid = pme_parameters(cutoff, tol, box)
        direct = potentials.LJCoulomb(q, 0.0, 0.0, method="ewald", cutoff=cutoff, alpha=alpha,
                                      skin=0.5)
        recip = potentials.EwaldSum(q, alpha, grid=grid)
        e = direct.evaluate(x, box)[0] + recip.evaluate(x, box)[0]
        ref = numpy_ewald(x, q, box, alpha, cutoff, 14, potentials.COULOMB)
        errors.append(abs(e - ref) / abs(ref))
    assert errors[-1] < 1e-6, errors
    assert errors[0] > 10 * errors[-1], errors


def test_pme_of_every_spline_order_approaches_the_ewald_k_space_sum():
    """PME's reciprocal energy and forces at B-spline orders 4, 5 (OpenMM's, with loops of its
    own) and 6 (the general loops) against the plain Ewald k-space sum on the same alpha:
    each close to it, and closer as the order rises on a fixed grid."""
    import potentials
    from potentials.ewald import ewald_parameters, pme_parameters

    rng = np.random.default_rng(5)
    n, box = 60, np.array([14.0, 15.0, 16.0])
    x = rng.uniform(0, 1, size=(n, 3)) * box
    q = rng.normal(size=n)
    q -= q.mean()
    alpha, grid = pme_parameters(6.0, 1e-5, box)
    _, kmax = ewald_parameters(6.0, 1e-10, box)
    e_ref, f_ref = potentials.EwaldSum(q, alpha, method="ewald", kmax=kmax).evaluate(x, box)
    rms = np.sqrt((f_ref ** 2).mean())
    errors = []
    for order in (4, 5, 6):
        e, f = potentials.EwaldSum(q, alpha, grid=grid, order=order).evaluate(x, box)
        errors.append((abs(e - e_ref) / abs(e_ref), np.abs(f - f_ref).max() / rms))
    assert all(de < 1e-4 and df < 5e-3 for de, df in errors), errors
    assert errors[0][1] > errors[1][1] > errors[2][1], errors


def test_velocity_verlet_matches_openmm_verlet_integrator(villin_pme):
    """10 steps of 0.5 fs, flexible water and PME, every part on one step (velocity Verlet)
    against OpenMM's VerletIntegrator (leapfrog from v(-h/2)), Reference platform, without its
    CMMotionRemover (which avimd drops): equal to round-off, since the forces are."""
    system, top, pos = villin_pme
    h, steps = 0.5 * units.fs, 10
    atoms, subs = from_openmm(system, pos, h, topology=top)
    rng = np.random.default_rng(0)
    v = rng.normal(scale=0.005, size=(len(atoms), 3))
    m = atoms.get_masses()
    atoms.set_velocities(v - (m[:, None] * v).sum(axis=0) / m.sum())  # no centre-of-mass motion
    sim = Simulation(atoms, subs)
    system = openmm.XmlSerializer.clone(system)
    for k in reversed(range(system.getNumForces())):  # avimd drops it: OpenMM must too
        if isinstance(system.getForce(k), openmm.CMMotionRemover):
            system.removeForce(k)
    x0, v0 = sim.get_positions(), sim.get_velocities()
    a0 = sim.get_forces() / sim.masses[:, None]
    sim.run(steps * h)
    integrator = openmm.VerletIntegrator(h / PS)
    ctx = reference_context(system, x0 / 10, integrator)
    ctx.setVelocities((v0 - 0.5 * h * a0) / 10 * PS)
    integrator.step(steps)
    x = ctx.getState(getPositions=True).getPositions(asNumpy=True)._value * 10
    moved = np.abs(x - x0).max()
    diff = np.abs(sim.get_positions() - x).max()
    assert moved > 0.02
    assert diff < 1e-11, (diff, moved)  # measured 1.8e-13 Å


def test_an_openmm_mts_integrators_groups_run_as_its_nested_plan():
    """OpenMM's MTSIntegrator(2 fs, [(1, 1), (0, 4)]) with the reciprocal space in group 1 and
    the rest of a NonbondedForce (PME, LJ, 40 charges, net +1 e, an exclusion and a scaled
    pair) and a bond in group 0, Reference platform, against from_openmm(...,
    dt=mts_steps(system, 2 fs, groups)): with the exclusions' correction a subsystem of its
    own (on the NonbondedForce's step, where OpenMM computes it) the same impulse r-RESPA,
    equal to round-off (the forces are); inside the reciprocal part (avimd's default) another
    split of the same forces, another trajectory."""
    from avimd.forcefield import mts_steps

    n = 40
    rng = np.random.default_rng(3)
    grid = np.array([[i, j, k] for i in range(4) for j in range(4) for k in range(3)])[:n]
    pos = (grid + 0.5) * [0.5, 0.5, 2.0 / 3] + rng.uniform(-0.05, 0.05, size=(n, 3))  # nm
    q = 0.4 * rng.normal(size=n)
    q += (1.0 - q.sum()) / n
    system = openmm.System()
    system.setDefaultPeriodicBoxVectors(*(np.eye(3) * 2.0))
    nb = openmm.NonbondedForce()
    for qi in q:
        system.addParticle(20.0)
        nb.addParticle(float(qi), 0.3, 0.4)
    nb.setNonbondedMethod(openmm.NonbondedForce.PME)
    nb.setCutoffDistance(0.9)
    nb.setEwaldErrorTolerance(1e-5)
    nb.setReciprocalSpaceForceGroup(1)
    # an exclusion and a scaled pair, each within a molecule's reach (OpenMM takes exceptions
    # without the periodic images by default, avimd with them: the same for these)
    nb.addException(0, 1, 0.0, 0.3, 0.0)
    nb.addException(6, 7, 0.5 * q[6] * q[7], 0.3, 0.2)
    bond = openmm.HarmonicBondForce()
    bond.addBond(4, 5, 0.45, 5000.0)
    system.addForce(nb)
    system.addForce(bond)
    system.addForce(openmm.HarmonicAngleForce())  # no terms, so no subsystem and no step
    groups, outer, steps = [(1, 1), (0, 4)], 2.0 * units.fs, 20
    plan = mts_steps(system, 2.0 * u.femtosecond, groups)
    assert set(plan) == {"NonbondedForce", "NonbondedForce.reciprocal", "HarmonicBondForce"}
    assert plan["NonbondedForce.reciprocal"] == pytest.approx(outer, rel=1e-15)
    assert plan["NonbondedForce"] == plan["HarmonicBondForce"] == pytest.approx(outer / 4,
                                                                                rel=1e-15)
    v = rng.normal(scale=0.005, size=(n, 3))
    integrator = openmm.MTSIntegrator(outer / PS, groups)
    ctx = reference_context(system, pos, integrator)
    ctx.setVelocities(v / 10 * PS)  # (velocity Verlet's: v at t = 0)
    integrator.step(steps)
    x = ctx.getState(getPositions=True).getPositions(asNumpy=True)._value * 10
    diff = {}
    for where in ("direct", "reciprocal"):
        atoms, subs = from_openmm(system, pos, plan, exclusion_correction=where)
        steps_of = {s.name: s.dt for s in subs}
        assert steps_of["NonbondedForce.direct"] == plan["NonbondedForce"]
        assert steps_of.get("NonbondedForce.direct.exclusions", plan["NonbondedForce"]) == \
            plan["NonbondedForce"]
        assert ("NonbondedForce.direct.exclusions" in steps_of) == (where == "direct")
        atoms.set_velocities(v)
        sim = Simulation(atoms, subs)
        sim.run(steps * outer)
        diff[where] = np.abs(sim.get_positions() - x).max()
    moved = np.abs(x - pos * 10).max()
    assert moved > 0.05
    # measured 2.1e-14 Å and 4.1e-7 Å, having moved 0.41 Å
    assert diff["direct"] < 1e-10, (diff, moved)
    assert diff["reciprocal"] > 1e3 * diff["direct"], diff
    # an exception across the box as positioned (atoms 2 and 3 of the lattice, 15 Å apart in
    # a 20 Å box): OpenMM takes it without images by default, avimd at the minimum image, so
    # the import says so, and not once OpenMM is told to use the images too
    nb.addException(2, 3, 0.5 * q[2] * q[3], 0.3, 0.2)
    notes = from_openmm(system, pos, plan)[0].info["openmm_notes"]
    assert any("1 exceptions span more than half the box as positioned (first (2, 3)" in note
               for note in notes), notes
    nb.setExceptionsUsePeriodicBoundaryConditions(True)
    notes = from_openmm(system, pos, plan)[0].info["openmm_notes"]
    assert not any("span more than half" in note for note in notes)
    # a force in a group the plan does not list is refused by name, and so are bad plans
    bond.setForceGroup(3)
    with pytest.raises(InputError, match=r"force #1 HarmonicBondForce is in force group 3, "
                                         r"which groups \[\(1, 1\), \(0, 4\)\] does not list"):
        mts_steps(system, outer, groups)
    for bad, message in (([(0, 0)], "substeps >= 1"), ([(0, 1), (0, 2)], "listed twice"),
                         ([(0, 1.5)], "not an integer"), ([0, 1], "pairs")):
        with pytest.raises(InputError, match=message):
            mts_steps(system, outer, bad)
    with pytest.raises(InputError, match="not a time"):
        mts_steps(system, 1.0 * u.nanometer, groups)
    with pytest.raises(InputError, match="must be a number > 0"):
        mts_steps(system, -1.0, groups)


def test_the_excluded_pairs_correction_goes_with_the_direct_part_or_the_reciprocal():
    """OpenMM computes an exception's -k_e q_i q_j erf(alpha r) / r (the reciprocal sum's
    share of the pair, taken out) with the direct space, in the NonbondedForce's force group:
    so does from_openmm by default (NonbondedForce.direct.exclusions), and
    exclusion_correction="reciprocal" puts it in the reciprocal part. The totals agree; the
    parts differ by exactly that term, here written in numpy over _charges_system's two
    exceptions."""
    from math import erf

    n = 40
    q, pos = _charged(n)
    system = _charges_system(n, 2.0, q, openmm.NonbondedForce.PME, 1e-5)
    nb = system.getForce(0)
    nb.setForceGroup(0)
    nb.setReciprocalSpaceForceGroup(1)
    ctx = reference_context(system, pos)
    kj = u.kilojoule_per_mole
    direct, recip = (ctx.getState(getEnergy=True, groups={g}).getPotentialEnergy()
                     .value_in_unit(kj) * KJ_PER_MOL for g in (0, 1))
    atoms, subs = from_openmm(system, pos, 1.0, exclusion_correction="reciprocal")
    x, box = atoms.get_positions(), np.diag(atoms.cell.array).copy()
    part = {s.name: s.potential.evaluate(x, box)[0] for s in subs}
    openmm_split = {s.name: s.potential.evaluate(x, box)[0]
                    for s in from_openmm(system, pos, 1.0)[1]}
    assert set(openmm_split) == set(part) | {"NonbondedForce.direct.exclusions"}
    ewald = subs[[s.name for s in subs].index("NonbondedForce.reciprocal")].potential
    alpha, ke = ewald.alpha, ewald.coulomb  # (OpenMM's Coulomb constant in eV Å / e²)
    e_excl = 0.0
    for k in range(nb.getNumExceptions()):
        i, j, _, _, _ = nb.getExceptionParameters(k)
        d = x[i] - x[j]
        r = np.linalg.norm(d - 20.0 * np.rint(d / 20.0))
        e_excl -= ke * q[i] * q[j] * erf(alpha * r) / r
    assert abs(e_excl) > 1e-3  # the term is there to be told apart
    assert part["NonbondedForce.reciprocal"] == pytest.approx(recip + e_excl, rel=1e-9)
    assert part["NonbondedForce.direct"] + part["NonbondedForce.exceptions"] == pytest.approx(
        direct - e_excl, rel=1e-9)
    # the default split is OpenMM's groups
    assert openmm_split["NonbondedForce.reciprocal"] == pytest.approx(recip, rel=1e-9)
    assert openmm_split["NonbondedForce.direct.exclusions"] == pytest.approx(e_excl, rel=1e-12)
    assert sum(v for k, v in openmm_split.items() if k != "NonbondedForce.reciprocal") == \
        pytest.approx(direct, rel=1e-9)


def test_constraints_are_kept_as_rattle_and_settle():
    """HBonds and rigid water become FixBondLengths on the atoms, which the simulation runs as
    RATTLE and SETTLE: after 10 steps of 2 fs the 582-atom peptide's H bonds and the waters of
    a small box hold their lengths; "drop" drops them and says which pairs have no bond."""
    from ase.constraints import FixBondLengths

    system, top, pos = villin(app.NoCutoff, constraints=app.HBonds, solvent=False)
    atoms, subs = from_openmm(system, pos, 2.0 * units.fs, topology=top)
    fix = [c for c in atoms.constraints if isinstance(c, FixBondLengths)]
    assert len(fix) == 1 and len(fix[0].pairs) == system.getNumConstraints()
    sim = Simulation(atoms, subs)
    assert sim.degrees_of_freedom == 3 * len(atoms) - system.getNumConstraints()
    sim.run(20 * units.fs)
    x = sim.get_positions()
    pairs = np.array(fix[0].pairs)
    r = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
    assert np.abs(r / np.array(fix[0].bondlengths) - 1).max() < 1e-9
    dropped, _ = from_openmm(system, pos, 1.0, constraints="drop", topology=top)
    assert not dropped.constraints
    assert any("constraints dropped" in n and "no bond term" in n
               for n in dropped.info["openmm_notes"])


def test_from_openmm_files_and_the_step_dict():
    pdb = os.path.join(DATA, "tip3p.pdb")
    atoms, subs = from_openmm_files(pdb, ["amber14/tip3pfb.xml"],
                                    {"NonbondedForce.reciprocal": 2.0, "NonbondedForce": 1.0,
                                     "HarmonicBondForce": 0.5, "HarmonicAngleForce": 0.5},
                                    nonbonded="PME", cutoff_nm=0.8)
    steps = {s.name: s.dt for s in subs}
    # water's exceptions are pure exclusions (no 1-4 pairs): no exceptions subsystem, but
    # their share of the reciprocal sum taken out with the direct part, on its step
    assert steps == {"HarmonicBondForce": 0.5, "HarmonicAngleForce": 0.5,
                     "NonbondedForce.direct": 1.0, "NonbondedForce.reciprocal": 2.0,
                     "NonbondedForce.direct.exclusions": 1.0}
    with pytest.raises(InputError, match="gives no step for 'HarmonicAngleForce'"):
        from_openmm_files(pdb, ["amber14/tip3pfb.xml"], {"HarmonicBondForce": 0.5,
                                                          "NonbondedForce": 1.0})
    with pytest.raises(InputError, match="'Torsions', which is not a part"):
        from_openmm_files(pdb, ["amber14/tip3pfb.xml"], {"Torsions": 1.0})
    with pytest.raises(InputError, match="nonbonded must be one of"):
        from_openmm_files(pdb, ["amber14/tip3pfb.xml"], 1.0, nonbonded="pme")
    # createSystem's switchDistance (CHARMM's usual setting), also from a config
    atoms, subs = from_openmm_files(pdb, ["amber14/tip3pfb.xml"], 1.0, cutoff_nm=0.8,
                                    switch_nm=0.7)
    assert [s.potential.switch for s in subs if s.name == "NonbondedForce.direct"] == \
        [pytest.approx(7.0)]
    with pytest.raises(InputError, match="switch_nm must be a number between 0 and cutoff_nm"):
        from_openmm_files(pdb, ["amber14/tip3pfb.xml"], 1.0, cutoff_nm=0.8, switch_nm=0.9)
    from avimd.config import Config

    cfg = Config.from_string(f"""
[system]
openmm = {{ pdb = "{pdb}", forcefield = ["amber14/tip3pfb.xml"], cutoff_nm = 0.8, \
switch_nm = 0.65, dt_fs = 1.0 }}
""")
    sim, _, _, _ = cfg.prepare()
    assert sim.subsystems[sim.names.index("NonbondedForce.direct")].potential.switch == \
        pytest.approx(6.5)


def test_steps_may_be_openmm_quantities_of_time():
    # an OpenMM user's step (2 * unit.femtosecond), alone or in the dict, is converted to ASE
    # time units; a Quantity that is not a time is refused by the part's name
    pdb = os.path.join(DATA, "tip3p.pdb")
    fs, ps = openmm.unit.femtosecond, openmm.unit.picosecond
    _, subs = from_openmm_files(pdb, ["amber14/tip3pfb.xml"], 0.5 * fs, nonbonded="PME",
                                cutoff_nm=0.8)
    assert {s.dt for s in subs} == {0.5 * units.fs}
    _, subs = from_openmm_files(pdb, ["amber14/tip3pfb.xml"],
                                {"NonbondedForce.reciprocal": 0.004 * ps, "NonbondedForce": 2 * fs,
                                 "HarmonicBondForce": 0.5, "HarmonicAngleForce": 0.5 * fs},
                                nonbonded="PME", cutoff_nm=0.8)
    steps = {s.name: s.dt for s in subs}
    assert steps["NonbondedForce.reciprocal"] == pytest.approx(4 * units.fs, rel=1e-15)
    assert steps["NonbondedForce.direct"] == pytest.approx(2 * units.fs, rel=1e-15)
    assert steps["HarmonicBondForce"] == 0.5  # a plain number is in ASE time units already
    assert steps["HarmonicAngleForce"] == pytest.approx(0.5 * units.fs, rel=1e-15)
    with pytest.raises(InputError, match="step of 'HarmonicBondForce' is 1.0 nm, not a time"):
        from_openmm_files(pdb, ["amber14/tip3pfb.xml"], 1.0 * openmm.unit.nanometer)
    # and so does a Subsystem of one's own, as from_openmm's
    from potentials import HarmonicBond

    bond = HarmonicBond([(0, 1)], k=1.0, r0=1.0)
    assert Subsystem(bond, 0.004 * ps).dt == pytest.approx(4 * units.fs, rel=1e-15)
    with pytest.raises(InputError, match=r"subsystem 'b': dt is 2 nm, not a time"):
        Subsystem(bond, 2 * openmm.unit.nanometer, name="b")


def test_what_cannot_be_represented_is_refused_by_name():
    system = openmm.System()
    for _ in range(3):
        system.addParticle(1.0)
    system.addForce(openmm.CustomBondForce("r^2"))
    with pytest.raises(InputError, match="force #0 is a CustomBondForce"):
        from_openmm(system, np.zeros((3, 3)), 1.0)
    # what OpenMM users add as forces for NVT and NPT: each refused with avimd's route
    for force, hint in ((openmm.AndersenThermostat(300.0, 1.0),
                         r"force #1 is an AndersenThermostat, .*avimd's thermostats "
                         r"\(avimd.Langevin, avimd.Bussi or avimd.NoseHoover"),
                        (openmm.MonteCarloBarostat(1.0, 300.0),
                         r"force #1 is a MonteCarloBarostat, .*ASE's NPT integrators .*"
                         r"PotentialCalculator")):
        system = openmm.System()
        system.addParticle(1.0)
        system.addForce(openmm.CMMotionRemover())
        system.addForce(force)
        with pytest.raises(InputError, match=hint):
            from_openmm(system, np.zeros((1, 3)), 1.0)
    system = openmm.System()  # (TIP4P's kinds of site are placed: tests/test_virtual_sites.py)
    for _ in range(4):
        system.addParticle(1.0)
    system.setVirtualSite(3, openmm.LocalCoordinatesSite(
        0, 1, 2, openmm.Vec3(1, 0, 0), openmm.Vec3(-1, 1, 0), openmm.Vec3(-1, 0, 1),
        openmm.Vec3(0.1, 0.0, 0.0)))
    with pytest.raises(InputError, match="particle 3 is a virtual site of kind "
                                         "LocalCoordinatesSite"):
        from_openmm(system, np.zeros((4, 3)), 1.0)
    system = openmm.System()
    system.addParticle(1.0)
    system.setDefaultPeriodicBoxVectors([2, 0, 0], [0.5, 2, 0], [0, 0, 2])
    nb = openmm.NonbondedForce()
    nb.addParticle(0.0, 0.3, 0.0)
    nb.setNonbondedMethod(openmm.NonbondedForce.PME)
    system.addForce(nb)
    with pytest.raises(InputError, match="not lower triangular"):
        from_openmm(system, np.zeros((1, 3)), 1.0,
                    box_vectors=np.array([[2, 0.5, 0], [0, 2, 0], [0, 0, 2]]))
    nb.setNonbondedMethod(openmm.NonbondedForce.LJPME)
    system.setDefaultPeriodicBoxVectors([2, 0, 0], [0, 2, 0], [0, 0, 2])
    with pytest.raises(InputError, match="LJPME"):
        from_openmm(system, np.zeros((1, 3)), 1.0)
    with pytest.raises(InputError, match="positions have shape"):
        from_openmm(system, np.zeros((2, 3)), 1.0)
    with pytest.raises(InputError, match="constraints must be 'keep' or 'drop'"):
        from_openmm(system, np.zeros((1, 3)), 1.0, constraints="yes")


def test_config_openmm_system_runs_and_compares(tmp_path):
    """[system] openmm = {...}: the force field's parts are the subsystems, named in dt_fs and
    in [compare] plans (velocity Verlet against the reciprocal part on twice the step)."""
    from avimd.compare import compare
    from avimd.config import Config, ConfigError

    pdb = os.path.join(DATA, "tip3p.pdb")
    text = f"""
[system]
openmm = {{ pdb = "{pdb}", forcefield = ["amber14/tip3pfb.xml"], nonbonded = "PME", \
cutoff_nm = 0.8, rigid_water = true, dt_fs = {{ NonbondedForce = 1.0, \
"NonbondedForce.reciprocal" = 2.0 }} }}
[velocities]
temperature_K = 300.0
seed = 2
[run]
duration_ps = 0.01
sync_fs = 2.0
[compare]
duration_ps = 0.01
sample_fs = 2.0
plans = [
  {{ name = "VV 1", dt_fs = {{ "NonbondedForce.direct" = 1.0, \
"NonbondedForce.reciprocal" = 1.0 }} }},
  {{ name = "RESPA 1/2", dt_fs = {{ NonbondedForce = 1.0, \
"NonbondedForce.reciprocal" = 2.0 }} }},
]
"""
    cfg = Config.from_string(text, base=tmp_path)
    sim, duration, _, _ = cfg.prepare()
    # the excluded pairs' erf share with the direct part (OpenMM's split), on its step
    assert sim.names == ["NonbondedForce.direct", "NonbondedForce.reciprocal",
                         "NonbondedForce.direct.exclusions"]
    assert [s.dt / units.fs for s in sim.subsystems] == pytest.approx([1.0, 2.0, 1.0])
    assert sim.constraints and sim.degrees_of_freedom == 3 * len(sim.masses) - 3 * 895
    sim.run(duration)
    assert sim.force_evaluations == {"NonbondedForce.direct": 11,
                                     "NonbondedForce.reciprocal": 6,
                                     "NonbondedForce.direct.exclusions": 11}
    rows = compare(cfg)
    assert [r["plan"] for r in rows] == ["VV 1", "RESPA 1/2"]
    assert rows[1]["force_evaluations"]["NonbondedForce.reciprocal"] < \
        rows[0]["force_evaluations"]["NonbondedForce.reciprocal"]
    assert all(r["energy_std"] < 0.05 for r in rows)
    # a plan keys its steps as [system] openmm's dt_fs does: a force's class sets its parts,
    # the most specific key winning
    assert rows[1]["dt_fs"] == {"NonbondedForce.direct": 1.0, "NonbondedForce.reciprocal": 2.0,
                                "NonbondedForce.direct.exclusions": 1.0}
    for plans, message in (('{ name = "P", dt_fs = { Nonbonded = 1.0 } }',
                            r"plan 'P' names unknown subsystems \['Nonbonded'\].*dotted prefix"),
                           ('{ name = "P", dt_fs = { "NonbondedForce.direct" = 1.0 } }',
                            r"plan 'P' gives no step for NonbondedForce.reciprocal")):
        cut = text[:text.index("plans = [")] + f"plans = [{plans}]\n"
        with pytest.raises(ConfigError, match=message):
            compare(Config.from_string(cut, base=tmp_path))
    bad = text.replace('nonbonded = "PME"', 'nonbonded = "PME", cutof = 1')
    with pytest.raises(ConfigError, match="unknown key system.openmm.cutof"):
        Config.from_string(bad, base=tmp_path).prepare()
    # the excluded pairs' erf share in the reciprocal part instead
    inside = text.replace('nonbonded = "PME"', 'nonbonded = "PME", exclusion_correction = '
                                               '"reciprocal"')
    sim = Config.from_string(inside, base=tmp_path).prepare()[0]
    assert sim.names == ["NonbondedForce.direct", "NonbondedForce.reciprocal"]
    assert [s.dt / units.fs for s in sim.subsystems] == pytest.approx([1.0, 2.0])
    for bad in ("apart", "separate"):
        with pytest.raises(ConfigError, match=rf"system.openmm.exclusion_correction = '{bad}': "
                                              r"expected \"direct\""):
            Config.from_string(inside.replace('"reciprocal"', f'"{bad}"'),
                               base=tmp_path).prepare()


def test_direct_split_parts_sum_to_the_whole(villin_pme):
    """direct_split=(r_in, r_out): NonbondedForce.direct.near + .far equal the unsplit direct
    part to round-off (PME's erfc and the reaction field); the near list reaches r_out only,
    and "NonbondedForce.direct" sets both parts' steps."""
    system, top, pos = villin_pme
    atoms, whole = from_openmm(system, pos, 1.0, topology=top)
    atoms, split = from_openmm(system, pos, {"NonbondedForce.direct": 0.5,
                                             "NonbondedForce": 2.0, "HarmonicBondForce": 0.25,
                                             "HarmonicAngleForce": 0.25,
                                             "PeriodicTorsionForce": 1.0},
                               topology=top, direct_split=(5.0, 7.0))
    steps = {s.name: s.dt for s in split}
    assert steps["NonbondedForce.direct.near"] == steps["NonbondedForce.direct.far"] == 0.5
    assert steps["NonbondedForce.direct.exclusions"] == 0.5  # (the direct space's, as OpenMM)
    assert steps["NonbondedForce.reciprocal"] == 2.0
    x, box = atoms.get_positions(), np.diag(atoms.cell.array).copy()
    e0, f0 = [s for s in whole if s.name == "NonbondedForce.direct"][0].potential.evaluate(x, box)
    near, far = (s.potential for s in split if s.name in ("NonbondedForce.direct.near",
                                                          "NonbondedForce.direct.far"))
    (e1, f1), (e2, f2) = near.evaluate(x, box), far.evaluate(x, box)
    assert abs(e1 + e2 - e0) < 1e-11 * abs(e0)
    assert np.abs(f1 + f2 - f0).max() < 1e-11 * np.abs(f0).max()
    assert abs(e1) > 0.1 * abs(e0) and abs(e2) > 1e-3 * abs(e0)  # both parts carry energy
    import potentials

    for method in ("cutoff", "ewald"):
        kw = dict(method=method, cutoff=9.0, alpha=0.29, exclusions=near.exclusions,
                  coulomb=near.coulomb)
        parts = [potentials.LJCoulomb(near.charges, near.sigma, near.epsilon, split=(5.0, 7.0),
                                      part=p, **kw) for p in ("near", "far")]
        total = potentials.LJCoulomb(near.charges, near.sigma, near.epsilon, **kw)
        e, f = total.evaluate(x, box)
        es, fs = zip(*(p.evaluate(x, box) for p in parts))
        assert abs(sum(es) - e) < 1e-11 * abs(e) and np.abs(sum(fs) - f).max() < 1e-10
    capacity = [p.kernel_arrays(np.arange(len(x)), x, box)[2][1] for p in (parts[0], total)]
    assert capacity[0] < 0.6 * capacity[1]  # the near list: (7 + 1)^3 / (9 + 1)^3 of the pairs
    with pytest.raises(InputError, match="distance split needs"):
        potentials.LJCoulomb(near.charges, near.sigma, near.epsilon, split=(5.0, 12.0),
                             part="near", cutoff=9.0)


def test_checkpoints_continue_imported_systems_bit_for_bit(tmp_path):
    """Every part (bonds, angles, torsions, CMAP, LJCoulomb, exceptions, and PME's reciprocal
    part, which runs in Python: it needed the subsystems passed back before) is rebuilt from a
    checkpoint's data; rebuilt or passed back, the run continues exactly as the uninterrupted
    one."""
    system, top, pos = villin(app.NoCutoff, solvent=False, forcefield=("amber19-all.xml",))
    h = 0.5 * units.fs
    atoms, subs = from_openmm(system, pos, h, topology=top)
    atoms.set_velocities(np.random.default_rng(4).normal(scale=0.003, size=(len(atoms), 3)))
    a = Simulation(atoms.copy(), subs)
    a.run(4 * h)
    path = tmp_path / "peptide.npz"
    a.save_checkpoint(path)
    a.run(4 * h)
    b = Simulation.from_checkpoint(path)  # rebuilt from data
    assert [type(s.potential).__name__ for s in b.subsystems] == \
        [type(s.potential).__name__ for s in subs]
    b.run(4 * h)
    assert np.array_equal(a.get_positions(), b.get_positions())

    system, top, pos = villin(app.PME)
    atoms, subs = from_openmm(system, pos, h, topology=top)
    a = Simulation(atoms.copy(), subs)
    a.run(2 * h)
    path = tmp_path / "villin.npz"
    a.save_checkpoint(path)
    a.run(2 * h)
    rebuilt = Simulation.from_checkpoint(path)
    assert [type(s.potential).__name__ for s in rebuilt.subsystems] == \
        [type(s.potential).__name__ for s in subs]
    assert "EwaldSum" in [type(s.potential).__name__ for s in subs]
    for b in (rebuilt, Simulation.from_checkpoint(path, subsystems=subs)):
        b.run(2 * h)
        assert np.array_equal(a.get_positions(), b.get_positions())
        assert np.array_equal(a.get_velocities(), b.get_velocities())


def test_pme_is_an_ase_calculator_and_a_blown_up_state_stops_with_a_message():
    """PotentialCalculator sums the imported parts, PME included (ASE's energy and forces
    equal OpenMM's); a non-finite position reaching the PME part stops the run with a message
    naming it instead of indexing the grid anywhere, and the state stays as it was."""
    from avimd import SimulationError
    from avimd.calculator import PotentialCalculator

    pdb = app.PDBFile(os.path.join(DATA, "tip3p.pdb"))
    ff = app.ForceField("amber14/tip3pfb.xml")
    system = ff.createSystem(pdb.topology, nonbondedMethod=app.PME,
                             nonbondedCutoff=0.8 * u.nanometer, rigidWater=False)
    atoms, subs = from_openmm(system, pdb.positions, 0.5 * units.fs, topology=pdb.topology)
    calc_atoms = atoms.copy()
    calc_atoms.calc = PotentialCalculator(subs)
    ctx = reference_context(system, pdb.positions)
    s = ctx.getState(getEnergy=True, getForces=True)
    e0 = s.getPotentialEnergy().value_in_unit(u.kilojoule_per_mole) * KJ_PER_MOL
    assert abs(calc_atoms.get_potential_energy() - e0) < 1e-11 * abs(e0)
    f0 = s.getForces(asNumpy=True)._value * FORCE
    assert np.abs(calc_atoms.get_forces() - f0).max() < 1e-11 * np.abs(f0).max()

    recip = [s for s in subs if s.name == "NonbondedForce.reciprocal"][0].potential
    x = atoms.get_positions()
    x[7] = np.nan
    with pytest.raises(FloatingPointError, match="particle 7"):
        recip.evaluate(x, np.diag(atoms.cell.array).copy())
    sim = Simulation(atoms, [s for s in subs if s.name == "NonbondedForce.reciprocal"])
    sim.run(2 * 0.5 * units.fs)
    before = sim.get_positions()
    sim._x[7] = np.nan  # a blown-up particle, as a kernel fault would leave it
    with pytest.raises(SimulationError, match="NonbondedForce.reciprocal"):
        sim.run(2 * 0.5 * units.fs)
    assert np.isfinite(before).all()


def _tip3p(rigid):
    """OpenMM's tip3p.pdb box under PME (tolerance 1e-6) with the LJ switch from 0.7 nm: no
    energy jumps at the cutoff, so finite differences of the energy in the box size are
    smooth; positions on the constraints when rigid."""
    pdb = app.PDBFile(os.path.join(DATA, "tip3p.pdb"))
    system = app.ForceField("amber14/tip3pfb.xml").createSystem(
        pdb.topology, nonbondedMethod=app.PME, nonbondedCutoff=0.8 * u.nanometer,
        rigidWater=rigid, ewaldErrorTolerance=1e-6)
    nb = [f for f in system.getForces() if isinstance(f, openmm.NonbondedForce)][0]
    nb.setUseSwitchingFunction(True)
    nb.setSwitchingDistance(0.7)
    ctx = reference_context(system, pdb.positions)
    ctx.setPeriodicBoxVectors(*pdb.topology.getPeriodicBoxVectors())
    if rigid:
        ctx.applyConstraints(1e-12)
    pos = ctx.getState(getPositions=True).getPositions(asNumpy=True)._value
    return system, ctx, pos, pdb.topology


def _openmm_energy(ctx, x, box):
    """OpenMM's energy [eV] of positions x [Å] in the box of lengths box [Å]."""
    ctx.setPeriodicBoxVectors(*(np.eye(3) * box / 10))
    ctx.setPositions(x / 10)
    return ctx.getState(getEnergy=True).getPotentialEnergy().value_in_unit(
        u.kilojoule_per_mole) * KJ_PER_MOL


def test_stress_and_pressure_of_an_openmm_system_against_openmm():
    """Flexible water: the stress of every imported part (bonds, angles, PME direct,
    reciprocal and exceptions, the dispersion correction) is -(1/V) dE/d eps of OpenMM's own
    energy under each axis's strain. Rigid water: Simulation.pressure, the molecular pressure
    (centres of mass), is -dE/dV of OpenMM's energy scaling the molecules' centres of mass, and
    the same virial about the molecules' geometric centres is OpenMM's
    MonteCarloBarostat.computeCurrentPressure, which scales those (a peer's own number)."""
    from avimd.calculator import PotentialCalculator

    system, ctx, pos, top = _tip3p(rigid=False)
    atoms, subs = from_openmm(system, pos, 1.0 * units.fs, topology=top)
    atoms.calc = PotentialCalculator(subs)
    x, box, volume = atoms.positions, np.diag(atoms.cell.array), atoms.get_volume()
    stress = atoms.get_stress(voigt=False)
    h = 1e-4
    for a in (0,):  # one axis: the full tensor is checked against our energies in a triclinic box
        scale = np.ones(3)
        scale[a] = 1 + h
        e_plus = _openmm_energy(ctx, x * scale, box * scale)
        scale[a] = 1 - h
        e_minus = _openmm_energy(ctx, x * scale, box * scale)
        ref = (e_plus - e_minus) / (2 * h * volume)
        assert abs(stress[a, a] - ref) < 2e-4 * abs(ref), (a, stress[a, a], ref)

    system, ctx, pos, top = _tip3p(rigid=True)
    atoms, subs = from_openmm(system, pos, 1.0 * units.fs, topology=top)
    sim = Simulation(atoms, subs)
    assert sim.molecular_pressure
    x, box, m = sim.get_positions(), sim.box, atoms.get_masses()
    volume = float(np.prod(box))
    molecules = np.arange(len(x)).reshape(-1, 3)
    offsets = x[molecules] - x[molecules[:, :1]]
    offsets -= box * np.round(offsets / box)

    def molecules_scaled(s, weights):
        centres = x[molecules[:, 0]] + np.einsum("ma,mad->md", weights, offsets)
        return (x[molecules[:, :1]] + offsets + (s - 1) * centres[:, None, :]).reshape(-1, 3)

    mass_w = m[molecules] / m[molecules].sum(axis=1, keepdims=True)
    d = 1e-3
    s_plus, s_minus = (1 + d) ** (1 / 3), (1 - d) ** (1 / 3)
    ref = -(_openmm_energy(ctx, molecules_scaled(s_plus, mass_w), box * s_plus) -
            _openmm_energy(ctx, molecules_scaled(s_minus, mass_w), box * s_minus)) / (
                2 * d * volume)
    assert abs(sim.pressure() - ref) < 2e-3 * abs(ref), (sim.pressure() / units.bar,
                                                           ref / units.bar)
    # the geometric-centre virial, from the atomic one, against OpenMM's barostat
    frame = sim.get_atoms()
    frame.set_constraint()
    frame.calc = PotentialCalculator(subs)
    w = -frame.get_stress(voigt=False) * volume
    f = frame.get_forces()
    w_geo = w - np.einsum("mad,mae->de", offsets - offsets.mean(axis=1, keepdims=True),
                          f[molecules])
    barostat = openmm.MonteCarloBarostat(1.0, 300.0)
    system.addForce(barostat)
    ctx = reference_context(system, pos)
    ctx.setPeriodicBoxVectors(*(np.eye(3) * box / 10))
    omm = barostat.computeCurrentPressure(ctx).value_in_unit(u.bar) * units.bar
    assert abs(np.trace(w_geo) / (3 * volume) - omm) < 2e-3 * abs(omm), (
        np.trace(w_geo) / (3 * volume) / units.bar, omm / units.bar)
    assert abs(sim.pressure() - omm) > 0.02 * abs(omm)  # the two centres differ here


def test_triclinic_water_equals_openmm_reference_per_force():
    """tip3p.pdb's molecules in the triclinic box a = (3, 0, 0), b = (1, 3, 0),
    c = (-0.75, 0.6, 3) nm (OpenMM's reduced form), flexible water: PME and the reaction field
    per force against OpenMM's Reference platform (OpenMM has no Ewald sum in a triclinic box;
    ours is checked against our PME there). The box's images overlap some molecules, so no
    dynamics here: tests/test_triclinic.py runs triclinic trajectories against supercells."""
    pdb = app.PDBFile(os.path.join(DATA, "tip3p.pdb"))
    top = pdb.topology
    top.setPeriodicBoxVectors(np.array([[3.0, 0, 0], [1.0, 3.0, 0], [-0.75, 0.6, 3.0]]) *
                              u.nanometer)
    ff = app.ForceField("amber14/tip3pfb.xml")
    for method in (app.PME, app.CutoffPeriodic):
        system = ff.createSystem(top, nonbondedMethod=method,
                                 nonbondedCutoff=0.8 * u.nanometer, rigidWater=False)
        atoms, subs, report = compare(system, top, pdb.positions, energy_rel=1e-11,
                                      force_rel=1e-10)
        assert len(box_lengths(atoms.cell.array, True)) == 6
    # our Ewald sum in the same box against our PME (tolerance 1e-6)
    from potentials import EwaldSum
    from potentials.ewald import ewald_parameters, pme_parameters

    system = ff.createSystem(top, nonbondedMethod=app.PME, nonbondedCutoff=0.8 * u.nanometer,
                             rigidWater=False)
    atoms, subs = from_openmm(system, pdb.positions, 1.0 * units.fs, topology=top)
    x, box = atoms.get_positions(), box_lengths(atoms.cell.array, True)
    pme = [s.potential for s in subs if s.name == "NonbondedForce.reciprocal"][0]
    alpha, grid = pme_parameters(8.0, 1e-6, box[:3])
    _, kmax = ewald_parameters(8.0, 1e-6, box[:3])
    kw = dict(exclusions=pme.exclusions, coulomb=pme.coulomb)
    e_pme, f_pme, w_pme = EwaldSum(pme.charges, alpha, grid=grid, **kw).evaluate_virial(x, box)
    e_ew, f_ew, w_ew = EwaldSum(pme.charges, alpha, method="ewald", kmax=kmax,
                                **kw).evaluate_virial(x, box)
    assert abs(e_pme - e_ew) < 1e-6 * abs(e_ew)
    assert np.abs(f_pme - f_ew).max() < 1e-5 * np.abs(f_ew).max()
    assert np.abs(w_pme - w_ew).max() < 5e-5 * np.abs(w_ew).max()  # measured 1.6e-5


def test_virials_are_minus_the_strain_derivatives_in_a_triclinic_box():
    """Every imported part's virial, shear components included, against finite differences of
    its energy under the strains that keep the cell lower triangular (x_a += e x_b, a < b)
    and the diagonal ones: -dV/de = W_ba. Triclinic tip3p with PME (tolerance 1e-6) and the LJ
    switch from 0.7 nm (no jumps at the cutoff)."""
    pdb = app.PDBFile(os.path.join(DATA, "tip3p.pdb"))
    top = pdb.topology
    top.setPeriodicBoxVectors(np.array([[3.0, 0, 0], [1.0, 3.0, 0], [-0.75, 0.6, 3.0]]) *
                              u.nanometer)
    system = app.ForceField("amber14/tip3pfb.xml").createSystem(
        top, nonbondedMethod=app.PME, nonbondedCutoff=0.8 * u.nanometer, rigidWater=False,
        ewaldErrorTolerance=1e-6)
    nb = [f for f in system.getForces() if isinstance(f, openmm.NonbondedForce)][0]
    nb.setUseSwitchingFunction(True)
    nb.setSwitchingDistance(0.7)
    atoms, subs = from_openmm(system, pdb.positions, 1.0 * units.fs, topology=top)
    x, cell = atoms.positions, atoms.cell.array
    box = box_lengths(cell, True)
    h = 1e-5
    for sub in subs:
        _, _, w = sub.potential.evaluate_virial(x, box)
        for a, b in ((0, 1), (0, 2), (1, 2), (0, 0), (1, 1), (2, 2)):
            energies = []
            for sign in (1, -1):
                strain = np.eye(3)
                strain[a, b] += sign * h
                energies.append(sub.potential.evaluate(
                    x @ strain.T, box_lengths(cell @ strain.T, True))[0])
            ref = -(energies[0] - energies[1]) / (2 * h)
            assert abs(w[b, a] - ref) < 1e-7 * np.abs(w).max(), (sub.name, a, b, w[b, a], ref)


def test_ewald_and_pme_virials():
    """A charged system (net +1 e) with an exclusion and a scaled exception: each part's
    virial diagonal is -dV/d eps by finite differences of its energy, and the whole tensor
    of PME equals the plain Ewald sum's to PME's accuracy, off the diagonal too."""
    n = 40
    q, pos = _charged(n)
    totals = {}
    for method in (openmm.NonbondedForce.PME, openmm.NonbondedForce.Ewald):
        atoms, subs = from_openmm(_charges_system(n, 2.0, q, method, 1e-6), pos, 1.0)
        x, box = atoms.get_positions(), np.diag(atoms.cell.array).copy()
        total = np.zeros((3, 3))
        for sub in subs:
            pot = sub.potential
            _, _, w = pot.evaluate_virial(x, box)
            total += w
            h = 1e-5
            for a in range(3):
                scale = np.ones(3)
                scale[a] = 1 + h
                e_plus = pot.evaluate(x * scale, box * scale)[0]
                scale[a] = 1 - h
                e_minus = pot.evaluate(x * scale, box * scale)[0]
                ref = -(e_plus - e_minus) / (2 * h)
                assert abs(w[a, a] - ref) < 1e-7 * abs(ref) + 1e-9, (sub.name, a, w[a, a], ref)
        totals[method] = total
    pme, ewald = totals[openmm.NonbondedForce.PME], totals[openmm.NonbondedForce.Ewald]
    assert np.abs(pme - pme.T).max() < 1e-12 * np.abs(pme).max()
    assert np.abs(ewald - np.diag(np.diag(ewald))).max() > 1e-3 * np.abs(ewald).max()
    assert np.allclose(pme, ewald, rtol=0, atol=1e-5 * np.abs(ewald).max())


def imported_as_openmm(system, pos, top, kind, potential):
    """The system's two forces of class ``kind`` import as ``potential`` each, with energies
    (1e-12 relative) and forces (1e-10 of the largest) equal to OpenMM Reference's."""
    atoms, subs = from_openmm(system, pos, 1.0 * units.fs, topology=top)
    assert [type(s.potential).__name__ for s in subs if s.name.startswith(kind)] == \
        [potential, potential]
    ref, ours = openmm_parts(system, pos), avimd_parts(atoms, subs)
    for name in (kind, f"{kind}#2"):
        (e, f), (e0, f0) = ours[name], ref[name]
        assert e0 > 1e-3 and np.isclose(e, e0, rtol=1e-12), name
        assert np.abs(f - f0).max() < 1e-10 * np.abs(f0).max(), name


def test_position_and_distance_restraints_equal_openmm_reference():
    """OpenMM's position restraint (CustomExternalForce "k*periodicdistance(x, y, z, x0, y0,
    z0)^2", k global, and with "0.5*" and k per particle) imports as PositionRestraint, a
    distance restraint (CustomBondForce "k*(r-r0)^2", likewise) as HarmonicBond: energies
    and forces equal OpenMM's Reference platform per force, with points a box vector away
    from their atoms (the periodic image counts); other forms refused by name."""
    system, _, pos, top = _tip3p(rigid=False)
    box_nm = np.diag(np.array(top.getPeriodicBoxVectors().value_in_unit(u.nanometer)))
    rng = np.random.default_rng(3)
    held = [0, 4, 17, 30, 301]
    shift = np.array([[0, 0, 0], [1, 0, 0], [0, -1, 0], [0, 0, 1], [-1, 1, 0]]) * box_nm
    points = pos[held] + rng.normal(scale=0.02, size=(5, 3)) + shift
    plain = openmm.CustomExternalForce("k*periodicdistance(x, y, z, x0, y0, z0)^2")
    plain.addGlobalParameter("k", 800.0)  # kJ/mol/nm^2
    half = openmm.CustomExternalForce("0.5 * k * periodicdistance(x,y,z,x0,y0,z0)^2;")
    half.addPerParticleParameter("k")
    for force in (plain, half):
        for name in ("x0", "y0", "z0"):
            force.addPerParticleParameter(name)
    for t, (a, p) in enumerate(zip(held, points)):
        plain.addParticle(a, list(p))
        half.addParticle(a, [500.0 * (t + 1)] + list(p))
    system.addForce(plain)
    system.addForce(half)
    imported_as_openmm(system, pos, top, "CustomExternalForce", "PositionRestraint")
    # distance restraints (CustomBondForce "k*(r-r0)^2"): k global and r0 per bond, and both
    # per bond in the other order, with 0.5
    system, _, pos, top = _tip3p(rigid=False)
    oxygens = np.arange(0, len(pos), 3)
    d = np.linalg.norm(pos[oxygens][:, None] - pos[oxygens][None], axis=2)
    pairs = [(int(oxygens[i]), int(oxygens[j])) for i, j in zip(*np.nonzero(
        (d > 0.25) & (d < 0.45))) if i < j][:6]  # (raw separations: OpenMM's, unwrapped)
    assert len(pairs) == 6
    global_k = openmm.CustomBondForce("k*(r-r0)^2")
    global_k.addGlobalParameter("k", 300.0)
    global_k.addPerBondParameter("r0")
    per_bond = openmm.CustomBondForce("0.5*k*(r - r0)^2")
    per_bond.addPerBondParameter("r0")
    per_bond.addPerBondParameter("k")
    for t, (i, j) in enumerate(pairs):
        global_k.addBond(i, j, [0.3 + 0.01 * t])
        per_bond.addBond(i, j, [0.35, 200.0 * (t + 1)])
    system.addForce(global_k)
    system.addForce(per_bond)
    imported_as_openmm(system, pos, top, "CustomBondForce", "HarmonicBond")
    for expression, why in (("k*((x-x0)^2+(y-y0)^2+(z-z0)^2)", "energy 'k\\*\\(\\(x-x0\\)"),
                            ("k*periodicdistance(x, y, z, x0, y0, z0)^2", "global parameters")):
        other = openmm.System()
        other.addParticle(1.0)
        force = openmm.CustomExternalForce(expression)
        for name in ("x0", "y0", "z0"):
            force.addPerParticleParameter(name)
        if why == "global parameters":  # k given twice: per particle and global
            force.addPerParticleParameter("k")
            force.addGlobalParameter("k", 1.0)
        other.addForce(force)
        with pytest.raises(InputError, match=f"force #0 is a CustomExternalForce with .*{why}"
                                             ".*it compiles position restraints"):
            from_openmm(other, np.zeros((1, 3)), 1.0)
    other = openmm.System()
    for _ in range(2):
        other.addParticle(1.0)
    lone = openmm.CustomBondForce("k*(r-r0)^2")
    lone.addPerBondParameter("k")  # no r0
    lone.addBond(0, 1, [1.0])
    other.addForce(lone)
    with pytest.raises(InputError, match=r"CustomBondForce with per-term parameters \['k'\] and "
                                         r"global parameters \[\] \(it takes k, r0, each per "
                                         r"term or global\)"):
        from_openmm(other, np.zeros((2, 3)), 1.0)
