"""OpenMM systems as avimd experiments: every force of an ``openmm.System`` becomes one or more
subsystems, with the units converted and the system's constraints kept.

==========================  ==============================================================
OpenMM force                subsystems (names)
==========================  ==============================================================
HarmonicBondForce           ``HarmonicBondForce``: :class:`potentials.HarmonicBond`
HarmonicAngleForce          ``HarmonicAngleForce``: :class:`potentials.HarmonicAngle`
PeriodicTorsionForce        ``PeriodicTorsionForce``: :class:`potentials.Dihedral`
RBTorsionForce              ``RBTorsionForce``: :class:`potentials.RBTorsion`
CMAPTorsionForce            ``CMAPTorsionForce``: :class:`potentials.CMAPTorsion`
NonbondedForce              ``NonbondedForce.direct``: :class:`potentials.LJCoulomb` (LJ and
                            Coulomb of the method, every exception excluded, the dispersion
                            correction; or ``.direct.near`` and ``.direct.far`` with
                            ``direct_split``); ``NonbondedForce.exceptions``:
                            :class:`potentials.LJCoulombPairs` (the exceptions that interact:
                            scaled 1-4 pairs); ``NonbondedForce.reciprocal`` (Ewald and PME):
                            :class:`potentials.EwaldSum`, and ``NonbondedForce.direct.exclusions``
                            :class:`potentials.EwaldExclusions` (the excluded pairs' share of
                            it taken out, with the direct space as OpenMM computes it; or in
                            the reciprocal part with ``exclusion_correction="reciprocal"``)
CustomTorsionForce          ``CustomTorsionForce``: :class:`potentials.HarmonicImproper`
                            (CHARMM's impropers, ``k*(theta-theta0)^2``)
CustomBondForce             ``CustomBondForce``: :class:`potentials.LJCoulombPairs` without
                            charge (CHARMM's 1-4 LJ, ``4*epsilon*((sigma/r)^12-(sigma/r)^6)``);
                            :class:`potentials.HarmonicBond` (distance restraints,
                            ``k*(r-r0)^2`` with or without ``0.5*``, k and r0 per bond or
                            global)
CustomAngleForce            ``CustomAngleForce``: :class:`potentials.CosineAngle` (GROMOS's
                            angles from GromacsTopFile, ``0.5*k*(cos(theta)-cos(theta0))^2``;
                            its quartic bonds are a CustomBondForce: :class:`QuarticBond`)
CustomNonbondedForce        ``CustomNonbondedForce``: :class:`potentials.TabulatedLJ`
                            (CHARMM's LJ by type pair with NBFIX, ``acoef(type1, type2)/r^12
                            - bcoef(type1, type2)/r^6``, switched as OpenMM, or no cutoff)
CustomExternalForce         ``CustomExternalForce``: :class:`potentials.PositionRestraint`
                            (position restraints, ``k*periodicdistance(x,y,z,x0,y0,z0)^2``
                            with or without ``0.5*``, each parameter per particle or global)
GBSAOBCForce                ``GBSAOBCForce``: :class:`potentials.GeneralizedBorn` (OBC2 Born
                            radii, the ACE surface term)
CustomGBForce               ``CustomGBForce``: :class:`potentials.GeneralizedBorn`, in the forms
                            of OpenMM's ``implicit/hct.xml``, ``obc1.xml``, ``obc2.xml``,
                            ``gbn.xml`` and ``gbn2.xml`` (the neck tables, GBn2's coefficients
                            per atom): salt screening (kappa) and the cutoff included
CMMotionRemover             none: dropped with a note (the AVI conserves momentum itself)
==========================  ==============================================================

A custom force is compiled only in the forms OpenMM's CHARMM, AMBER and GROMACS builders write
(:data:`CUSTOM`: ``charmm36.xml``, ``CharmmPsfFile``, ``AmberPrmtopFile``, ``GromacsTopFile``;
the impropers also as ``k*min(dtheta, 2*pi-dtheta)^2; dtheta = abs(theta-theta0)`` and
GROMACS's harmonic torsion, the LJ table also as ``(a/r6)^2 - b/r6; r6 = r^6; a = acoef(type1,
type2); b = bcoef(type1, type2)`` and as GROMACS's ``A1*A2/r^12-C1*C2/r^6`` with its 1-4 pairs
``-C/r^6+A/r^12``); any other expression is refused with the one it has. The long-range
correction of a CustomNonbondedForce is computed in closed form (OpenMM integrates it
numerically: the two agree to 1e-6 of it).

Bonded terms and exceptions use the minimum image in a periodic box; OpenMM's bonded forces
use raw separations unless they say otherwise. The two agree whenever each term's atoms lie
within half a box of each other (molecules whole or wrapped). A second force of one class gets
the suffix ``#2`` (``HarmonicBondForce#2``). Virtual sites of OpenMM's
``TwoParticleAverageSite`` and ``ThreeParticleAverageSite`` kinds (TIP4P's and OPC's M) are
massless particles of the atoms (Z = 0, mass 0), placed from their parents by every subsystem
acting on them (:class:`potentials.VirtualSites`); so are ``OutOfPlaneSite`` sites (TIP5P's
lone pairs). Any other force, another kind of site (``LocalCoordinatesSite``) or
a NonbondedForce feature avimd does not compute (LJPME, parameter offsets) is refused by name,
never skipped.

Units: nm -> Å (x 10), kJ/mol -> eV with ASE's constants (``ase.units.kJ / ase.units.mol``),
masses Da -> amu with ASE's constants (:data:`DA`, 1 - 2.6e-10: the accelerations are then
OpenMM's exactly); the Coulomb constant is OpenMM's ONE_4PI_EPS0 (138.935457644382 kJ/mol
nm / e²), so the converted force field is OpenMM's to round-off. Method by method:
NoCutoff -> "nocutoff"; CutoffNonPeriodic, CutoffPeriodic -> "cutoff" (reaction field with
OpenMM's dielectric); Ewald, PME -> "ewald" plus the reciprocal part, with alpha and the grid
(or kmax) that OpenMM would choose from ``ewaldErrorTolerance`` unless the force sets them
(:func:`potentials.ewald.pme_parameters`, :func:`~potentials.ewald.ewald_parameters`).

Constraints (``constraints="keep"``, the default) ride on the atoms as ASE's
``FixBondLengths``, which :class:`avimd.Simulation` and :class:`avimd.AVI` map onto
:class:`avimd.BondConstraints` (rigid three-site water by SETTLE); ``"drop"`` leaves them out
and says which constrained pairs then have no bond term.
"""

import logging
import math
import numbers

import numpy as np
from ase import Atoms, units

from .errors import InputError
from .subsystems import by_prefix
from .units import is_quantity, time_from_quantity

log = logging.getLogger("avimd")

#: Where :func:`from_openmm` takes the Ewald excluded pairs' correction out: with the direct
#: space (``NonbondedForce.direct.exclusions``, OpenMM's split) or in the reciprocal part.
EXCLUSION_CORRECTIONS = ("direct", "reciprocal")

#: OpenMM's Coulomb constant ONE_4PI_EPS0 [kJ/mol nm / e^2] (openmm SimTKOpenMMRealType.h).
OPENMM_COULOMB = 138.93545764438198
#: One kJ/mol in eV (ASE's constants).
KJ_PER_MOL = units.kJ / units.mol
#: One nm in Å.
NM = 10.0
#: One Da (g/mol) in amu with ASE's constants (1 - 2.6e-10 with CODATA 2014): OpenMM's kJ/mol
#: and Da are consistent through N_A, ASE's eV and amu through the kg, so masses converted
#: with it give OpenMM's accelerations exactly (1:1 they would differ by 2.6e-10 relative).
DA = 1.0 / (units._amu * units._Nav * 1e3)

SUPPORTED = ("HarmonicBondForce", "HarmonicAngleForce", "PeriodicTorsionForce",
             "RBTorsionForce", "CMAPTorsionForce", "NonbondedForce", "CMMotionRemover",
             "CustomTorsionForce", "CustomBondForce", "CustomAngleForce",
             "CustomNonbondedForce", "CustomExternalForce", "GBSAOBCForce", "CustomGBForce")

#: The harmonic restraints avimd compiles, per class: (what it is, its expression over the
#: text with spaces and a final ";" removed, the group the factor 1/2 or none, its parameters,
#: each per term or global in any order): position restraints as OpenMM's documentation and
#: OpenMM-Setup's scripts write them, and distance restraints.
RESTRAINTS = {
    "CustomExternalForce": ("position restraints, 'k*periodicdistance(x, y, z, x0, y0, z0)^2'",
                            r"(0\.5\*)?k\*periodicdistance\(x,y,z,x0,y0,z0\)\^2",
                            ("k", "x0", "y0", "z0")),
    "CustomBondForce": ("distance restraints, 'k*(r-r0)^2'", r"(0\.5\*)?k\*\(r-r0\)\^2",
                        ("k", "r0")),
}

#: The custom forces avimd compiles: per class, its forms as (name, expression as a regular
#: expression over the text with spaces and a final ";" removed, the per-term parameters in
#: order). These are the forms OpenMM's CHARMM, AMBER and GROMACS builders write: charmm36.xml's
#: (ForceField), CharmmPsfFile's and AmberPrmtopFile's (harmonic impropers, Lennard-Jones by
#: type pair with NBFIX), the 1-4 Lennard-Jones pairs of charmm36.xml, and GromacsTopFile's
#: (combination rules 1 and 3: Lennard-Jones from per-atom C6, C12 roots and its 1-4 pairs;
#: harmonic torsions).
_NUMBER = r"([0-9]+\.?[0-9]*(?:[eE][-+]?[0-9]+)?)"
CUSTOM = {
    "CustomTorsionForce": [
        ("improper", r"k\*\(theta-theta0\)\^2", ("k", "theta0")),
        ("improper, folded at pi",
         r"k\*min\(dtheta,2\*(?:pi|" + _NUMBER + r")-dtheta\)\^2;dtheta=abs\(theta-theta0\)"
         r"(?:;pi=" + _NUMBER + r")?", ("k", "theta0")),
        ("harmonic torsion (GROMACS type 2)",
         r"0\.5\*k\*\(thetap-theta0\)\^2;thetap=step\(-\(theta-theta0\+pi\)\)\*2\*pi\+theta"
         r"\+step\(theta-theta0-pi\)\*\(-2\*pi\);pi=" + _NUMBER, ("theta0", "k")),
    ],
    "CustomBondForce": [
        ("1-4 Lennard-Jones", r"4\*epsilon\*\(\(sigma/r\)\^12-\(sigma/r\)\^6\)",
         ("sigma", "epsilon")),
        ("1-4 A/r^12 - C/r^6 (GROMACS)", r"-C/r\^6\+A/r\^12", ("C", "A")),
        ("GROMOS bond", r"0\.25\*k\*\(r\^2-r0\^2\)\^2", ("r0", "k")),
    ],
    "CustomAngleForce": [
        ("GROMOS angle", r"0\.5\*k\*\(cos\(theta\)-cos\(theta0\)\)\^2", ("theta0", "k")),
    ],
    "CustomNonbondedForce": [
        ("A/r^12 - B/r^6 by type", r"acoef\(type1,type2\)/r\^12-bcoef\(type1,type2\)/r\^6",
         ("type",)),
        ("(a/r^6)^2 - b/r^6 by type",
         r"\(a/r6\)\^2-b/r6;r6=r\^6;a=acoef\(type1,type2\);b=bcoef\(type1,type2\)",
         ("type",)),
        ("A1 A2/r^12 - C1 C2/r^6 (GROMACS rules 1 and 3)", r"A1\*A2/r\^12-C1\*C2/r\^6",
         ("C", "A")),
    ],
}


def _openmm():
    try:
        import openmm
    except ImportError as err:
        raise InputError("avimd.forcefield needs OpenMM: python -m pip install openmm") from err
    return openmm


def _strip(value, unit_name):
    """A plain float array from an OpenMM Quantity in ``unit_name``, a list of them (box
    vectors), or a plain array (taken to be in that unit already)."""
    openmm = _openmm()
    unit = _unit(unit_name)

    def plain(v):
        if isinstance(v, openmm.unit.Quantity):
            v = v.value_in_unit(unit)
        if isinstance(v, (list, tuple)) or (hasattr(v, "__len__") and not isinstance(
                v, np.ndarray)):
            return [plain(e) for e in v]
        return v

    try:
        return np.asarray(plain(value), dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise InputError(f"from_openmm: could not read {value!r:.80} as numbers in "
                         f"{unit_name}: {err}") from None


_UNITS = {}


def _unit(expression):
    """An openmm.unit unit from our own expression ("kilojoule_per_mole/nanometer**2")."""
    if expression not in _UNITS:
        _UNITS[expression] = eval(expression, {}, vars(_openmm().unit))  # noqa: S307
    return _UNITS[expression]


def _value(quantity, unit_name):
    """A float in ``unit_name`` from an OpenMM Quantity (a plain number is already in it)."""
    if hasattr(quantity, "value_in_unit"):
        return float(quantity.value_in_unit(_unit(unit_name)))
    return float(quantity)


def _box(system, box_vectors):
    """(3, 3) box [Å] or None for an open system; a triclinic box must be in OpenMM's form (a
    along x, b in the xy plane: lower triangular, as OpenMM requires of box vectors)."""
    if box_vectors is None:
        if not system.usesPeriodicBoundaryConditions():
            return None
        box_vectors = system.getDefaultPeriodicBoxVectors()
    box = _strip(box_vectors, "nanometer") * NM
    if box.shape != (3, 3):
        raise InputError(f"from_openmm: box_vectors must be three vectors (3, 3) in nm, got "
                         f"shape {box.shape}")
    if np.abs(box[np.triu_indices(3, 1)]).max() > 0.0:
        raise InputError(f"from_openmm: the box vectors {box.round(6).tolist()} Å are not "
                         "lower triangular (OpenMM's form: a along x, b in the xy plane)")
    return box


def _numbers(system, topology):
    """Atomic numbers: from the topology's elements, else the element nearest in mass."""
    from ase.data import atomic_masses

    n = system.getNumParticles()
    if topology is not None:
        atoms = list(topology.atoms())
        if len(atoms) != n:
            raise InputError(f"from_openmm: the topology has {len(atoms)} atoms, the system "
                             f"{n} particles")
        return np.array([a.element.atomic_number if a.element is not None else 0
                         for a in atoms], np.int64)
    masses = np.array([_value(system.getParticleMass(i), "dalton") for i in range(n)])
    return np.array([int(np.argmin(np.abs(atomic_masses[1:] - m))) + 1 if m > 0 else 0
                     for m in masses], np.int64)


def _step(value, name):
    """A step in ASE time units: an OpenMM Quantity of time converted, anything else as it is
    (a number in ASE time units; Subsystem checks it)."""
    if not is_quantity(value):
        return value
    return time_from_quantity(value, f"from_openmm: the step of {name!r}")


def _steps(dt, names):
    """{subsystem name: step} from one step or a dict keyed by name, by a part's prefix
    ("NonbondedForce.direct" for its near and far parts) or by force class; a step may be an
    OpenMM Quantity of time."""
    if isinstance(dt, dict):
        found, unknown = by_prefix(dt, names)
        if unknown:
            raise InputError(f"from_openmm: dt names {unknown[0]!r}, which is not a part of this "
                             f"system; its parts are {', '.join(names)} (a force's class name "
                             "sets all its parts)")
        for name in names:
            if name not in found:
                raise InputError(f"from_openmm: dt gives no step for {name!r} (give it, or its "
                                 f"force's class {name.split('.')[0]!r})")
        return {name: _step(found[name], name) for name in names}
    return {name: _step(dt, name) for name in names}


def _has_reciprocal(force):
    """Whether a NonbondedForce has a reciprocal part (methods Ewald and PME)."""
    nbf = _openmm().NonbondedForce
    return force.getNonbondedMethod() in (nbf.Ewald, nbf.PME)


def _nonbonded(force, n, box, skin, notes, direct_split=None, exclusion_correction="direct",
               x=None):
    """The parts of a NonbondedForce: [(suffix, potential)]."""
    import potentials
    from potentials.ewald import ewald_parameters, pme_parameters

    openmm = _openmm()
    nbf = openmm.NonbondedForce
    method = force.getNonbondedMethod()
    names = {nbf.NoCutoff: "NoCutoff", nbf.CutoffNonPeriodic: "CutoffNonPeriodic",
             nbf.CutoffPeriodic: "CutoffPeriodic", nbf.Ewald: "Ewald", nbf.PME: "PME",
             nbf.LJPME: "LJPME"}
    label = names.get(method, str(method))
    if method == nbf.LJPME:
        raise InputError("from_openmm: NonbondedForce method LJPME is not supported (avimd has "
                         "no dispersion PME); use PME with the dispersion correction")
    if force.getNumParticleParameterOffsets() or force.getNumExceptionParameterOffsets():
        raise InputError("from_openmm: NonbondedForce has parameter offsets (global "
                         "parameters that shift charges or LJ); avimd does not support them")
    q = np.zeros(n)
    sigma = np.zeros(n)
    eps = np.zeros(n)
    for i in range(n):
        qi, si, ei = force.getParticleParameters(i)
        q[i] = _value(qi, "elementary_charge")
        sigma[i] = _value(si, "nanometer") * NM
        eps[i] = _value(ei, "kilojoule_per_mole") * KJ_PER_MOL
    m = force.getNumExceptions()
    pairs = np.zeros((m, 2), np.int64)
    qq = np.zeros(m)
    ex_sigma = np.zeros(m)
    ex_eps = np.zeros(m)
    for k in range(m):
        i, j, c, s, e = force.getExceptionParameters(k)
        pairs[k] = (i, j)
        qq[k] = _value(c, "elementary_charge**2")
        ex_sigma[k] = _value(s, "nanometer") * NM
        ex_eps[k] = _value(e, "kilojoule_per_mole") * KJ_PER_MOL
    ke = OPENMM_COULOMB * KJ_PER_MOL * NM
    cutoff = _value(force.getCutoffDistance(), "nanometer") * NM
    switch = _value(force.getSwitchingDistance(), "nanometer") * NM \
        if force.getUseSwitchingFunction() and method != nbf.NoCutoff else None  # (ignored)
    periodic = method in (nbf.CutoffPeriodic, nbf.Ewald, nbf.PME)
    if periodic and box is None:
        raise InputError(f"from_openmm: NonbondedForce method {label} needs a periodic box "
                         "(give box_vectors or set the system's default box)")
    kind = {nbf.NoCutoff: "nocutoff", nbf.CutoffNonPeriodic: "cutoff",
            nbf.CutoffPeriodic: "cutoff", nbf.Ewald: "ewald", nbf.PME: "ewald"}[method]
    alpha = 0.0
    recip = None
    if _has_reciprocal(force):
        lengths = np.diag(box) / NM  # OpenMM's rule reads nm
        tol = force.getEwaldErrorTolerance()
        if method == nbf.PME:
            a, nx, ny, nz = force.getPMEParameters()
            a = _value(a, "nanometer**-1")
            if a > 0.0:
                grid = (nx, ny, nz)
            else:
                a, grid = pme_parameters(cutoff / NM, tol, lengths)
            recip = dict(method="pme", grid=tuple(int(g) for g in grid))
            notes.append(f"PME: alpha {a:.6g} / nm, grid {grid}, order 5 (ewaldErrorTolerance "
                         f"{tol:g})")
        else:
            a, kmax = ewald_parameters(cutoff / NM, tol, lengths)
            recip = dict(method="ewald", kmax=kmax)
            notes.append(f"Ewald: alpha {a:.6g} / nm, kmax {kmax} (ewaldErrorTolerance {tol:g})")
        alpha = a / NM
    common = dict(method=kind, cutoff=cutoff if kind != "nocutoff" else 1.0, coulomb=ke,
                  alpha=alpha, dielectric=force.getReactionFieldDielectric(), switch=switch,
                  dispersion_correction=bool(force.getUseDispersionCorrection() and periodic),
                  exclusions=pairs, skin=skin)
    if direct_split is None:
        parts = [("direct", potentials.LJCoulomb(q, sigma, eps, **common))]
    else:
        if kind == "nocutoff":
            raise InputError("from_openmm: direct_split needs a cutoff; NonbondedForce method "
                             f"{label} has none")
        parts = [(f"direct.{p}", potentials.LJCoulomb(q, sigma, eps, split=direct_split,
                                                       part=p, **common))
                 for p in ("near", "far")]
    if periodic and m and x is not None and not force.getExceptionsUsePeriodicBoundaryConditions():
        _exceptions_across_the_box(x, box, pairs, notes)
    live = np.flatnonzero((qq != 0.0) | (ex_eps != 0.0))
    if live.size:
        parts.append(("exceptions", potentials.LJCoulombPairs(
            pairs[live], qq[live], ex_sigma[live], ex_eps[live], coulomb=ke)))
    if recip is not None:
        apart = exclusion_correction == "direct" and len(pairs) > 0
        parts.append(("reciprocal", potentials.EwaldSum(q, alpha, exclusions=None if apart
                                                         else pairs, coulomb=ke, order=5,
                                                         **recip)))
        if apart:  # the excluded pairs' erf share with the direct space (OpenMM's split)
            parts.append(("direct.exclusions", potentials.EwaldExclusions(
                pairs, q[pairs[:, 0]] * q[pairs[:, 1]], alpha, coulomb=ke)))
    return parts


def _exceptions_across_the_box(x, box, pairs, notes):
    """Note the first exception whose atoms lie farther apart than half the box: OpenMM takes
    exceptions without periodic images unless told otherwise
    (``setExceptionsUsePeriodicBoundaryConditions``), avimd at the minimum image; the two agree
    for whole molecules, not for one wrapped into the box atom by atom."""
    d = x[pairs[:, 0]] - x[pairs[:, 1]]
    raw = np.linalg.norm(d, axis=1)
    half = 0.5 * np.min(np.linalg.norm(box, axis=1))
    far = np.flatnonzero(raw > half)
    if far.size:
        i, j = (int(v) for v in pairs[far[0]])
        notes.append(f"{far.size} exceptions span more than half the box as positioned (first "
                     f"({i}, {j}), {raw[far[0]]:.3g} Å apart): avimd takes them at the minimum "
                     "image, OpenMM without periodic images unless "
                     "setExceptionsUsePeriodicBoundaryConditions(True); make the molecules "
                     "whole to compare the two")


def _bonded(force, name):
    import potentials

    if name == "CMAPTorsionForce":
        return _cmap(force)
    n_terms = getattr(force, {"HarmonicBondForce": "getNumBonds",
                              "HarmonicAngleForce": "getNumAngles",
                              "PeriodicTorsionForce": "getNumTorsions",
                              "RBTorsionForce": "getNumTorsions"}[name])()
    if n_terms == 0:
        return None
    rows = []
    if name == "HarmonicBondForce":
        for t in range(n_terms):
            i, j, r0, k = force.getBondParameters(t)
            rows.append((i, j, _value(r0, "nanometer") * NM,
                         _value(k, "kilojoule_per_mole/nanometer**2") * KJ_PER_MOL / NM ** 2))
        a = np.array(rows, dtype=object)
        return potentials.HarmonicBond(a[:, :2].astype(np.int64), k=a[:, 3].astype(float),
                                       r0=a[:, 2].astype(float))
    if name == "HarmonicAngleForce":
        for t in range(n_terms):
            i, j, k, th, kth = force.getAngleParameters(t)
            rows.append((i, j, k, _value(th, "radian"),
                         _value(kth, "kilojoule_per_mole/radian**2") * KJ_PER_MOL))
        a = np.array(rows, dtype=object)
        return potentials.HarmonicAngle(a[:, :3].astype(np.int64), k=a[:, 4].astype(float),
                                        theta0=a[:, 3].astype(float))
    if name == "PeriodicTorsionForce":
        for t in range(n_terms):
            i, j, k, l, per, phase, kd = force.getTorsionParameters(t)  # noqa: E741
            rows.append((i, j, k, l, per, _value(phase, "radian"),
                         _value(kd, "kilojoule_per_mole") * KJ_PER_MOL))
        a = np.array(rows, dtype=object)
        return potentials.Dihedral(a[:, :4].astype(np.int64), k=a[:, 6].astype(float),
                                   n=a[:, 4].astype(np.int64), phi0=a[:, 5].astype(float))
    for t in range(n_terms):
        p = force.getTorsionParameters(t)
        rows.append(tuple(p[:4]) + tuple(_value(c, "kilojoule_per_mole") * KJ_PER_MOL
                                         for c in p[4:]))
    a = np.array(rows, dtype=object)
    c = a[:, 4:].astype(float)
    return potentials.RBTorsion(a[:, :4].astype(np.int64), *c.T)


def _custom_form(force, name, f_index):
    """``(form, numbers)``: which of :data:`CUSTOM`'s forms of class ``name`` the force is, and
    the numbers its expression writes (the pi of a folded improper); refuses, naming what it
    has, a force avimd does not compile."""
    import re

    got = _expression(force)
    per = _per_term_names(force, name)
    problem = f"energy {force.getEnergyFunction()!r}"
    for form, pattern, wanted in CUSTOM[name]:
        match = re.fullmatch(pattern, got)
        if match is None:
            continue
        if tuple(per) != wanted:
            problem = f"per-term parameters {per} (its form {form!r} takes {list(wanted)})"
        elif force.getNumGlobalParameters():
            problem = f"{force.getNumGlobalParameters()} global parameters"
        else:
            return form, [float(v) for v in match.groups() if v is not None]
        break
    forms = "; ".join([f"{c}: {f!r}" for c, fs in CUSTOM.items() for f, _, _ in fs] +
                      [f"{c}: {w}" for c, (w, _, _) in RESTRAINTS.items()])
    _cannot_compile(f_index, name, problem, "the custom forms OpenMM's CHARMM, AMBER and "
                                            f"GROMACS builders write: {forms}")


#: OpenMM's methods counting and naming a custom force's per-term parameters, by class.
_PER_TERM_NAMES = {
    "CustomNonbondedForce": ("getNumPerParticleParameters", "getPerParticleParameterName"),
    "CustomExternalForce": ("getNumPerParticleParameters", "getPerParticleParameterName"),
    "CustomBondForce": ("getNumPerBondParameters", "getPerBondParameterName"),
    "CustomAngleForce": ("getNumPerAngleParameters", "getPerAngleParameterName"),
    "CustomTorsionForce": ("getNumPerTorsionParameters", "getPerTorsionParameterName")}


def _per_term_names(force, name):
    """The names of a custom force's (class ``name``) per-term parameters, in order."""
    count, get = _PER_TERM_NAMES[name]
    return [getattr(force, get)(i) for i in range(getattr(force, count)())]


def _expression(force):
    """A custom force's energy expression as :data:`CUSTOM` and :data:`RESTRAINTS` match it:
    spaces and a final ";" removed."""
    import re

    return re.sub(r"\s+", "", force.getEnergyFunction()).rstrip(";")


def _cannot_compile(f_index, name, problem, compiled):
    """Refuse custom force #f_index (class ``name``) for ``problem`` (what it has), naming what
    avimd ``compiled`` of its kind."""
    raise InputError(f"from_openmm: force #{f_index} is {_article(name)} {name} with {problem}, "
                     f"which avimd cannot compile (it compiles {compiled}); remove it from the "
                     "system or replace it")


def _article(word):
    """"a" or "an" before ``word`` (a force's class name)."""
    return "an" if word[:1].upper() in "AEIOU" else "a"


def _instead(name):
    """What to do about a force avimd cannot represent: thermostats and barostats (which
    OpenMM adds as forces) have avimd's own route."""
    if "Thermostat" in name:
        return ("remove it from the system and add one of avimd's thermostats (avimd.Langevin, "
                "avimd.Bussi or avimd.NoseHoover, a subsystem of its own) to the subsystems")
    if "Barostat" in name:
        return ("remove it from the system: avimd has no barostat of its own, but ASE's NPT "
                "integrators (NPTBerendsen, MTKNPT) can drive the imported subsystems through "
                "avimd.PotentialCalculator(subsystems), which gives the stress")
    return "remove it from the system or replace it"


#: OpenMM's methods counting and reading the terms of its custom bonded forces, by arity.
_TERM_METHODS = {2: ("getNumBonds", "getBondParameters"),
                 3: ("getNumAngles", "getAngleParameters"),
                 4: ("getNumTorsions", "getTorsionParameters")}


def _custom_terms(force, name, f_index, arity):
    """``(form, numbers, atoms, parameters)`` of a custom bonded force of ``arity`` atoms a
    term in one of the :data:`CUSTOM` forms (:func:`_custom_form`): its terms' atoms (m,
    arity) and per-term parameters (m, p) as OpenMM holds them; None when it has no terms."""
    form, numbers = _custom_form(force, name, f_index)
    count, get = _TERM_METHODS[arity]
    m = getattr(force, count)()
    if m == 0:
        return None
    rows = [getattr(force, get)(t) for t in range(m)]
    return (form, numbers, np.array([r[:arity] for r in rows], np.int64),
            np.array([r[arity] for r in rows], float))


def _custom_torsions(force, name, f_index):
    import potentials

    terms = _custom_terms(force, name, f_index, 4)
    if terms is None:
        return None
    form, numbers, quads, p = terms  # p: k [kJ/mol/rad^2], theta0 [rad]
    wrap_at = 0.0 if form == "improper" else (numbers[0] if numbers else math.pi)
    if form.startswith("harmonic torsion"):  # 1/2 k (theta - theta0)^2 wrapped to (-pi, pi]
        return potentials.HarmonicImproper(quads, k=0.5 * p[:, 1] * KJ_PER_MOL, phi0=p[:, 0],
                                           wrap_at=wrap_at)
    return potentials.HarmonicImproper(quads, k=p[:, 0] * KJ_PER_MOL, phi0=p[:, 1],
                                       wrap_at=wrap_at)


def _custom_bonds(force, name, f_index):
    import re

    import potentials

    if re.fullmatch(RESTRAINTS[name][1], _expression(force)):  # a distance restraint
        restraint = _restraint(force, name, f_index, 2, "getNumBonds", "getBondParameters")
        if restraint is None:
            return None
        k, p, pairs = restraint  # r0 [nm]
        return potentials.HarmonicBond(pairs, k=k, r0=p["r0"] * NM)
    terms = _custom_terms(force, name, f_index, 2)
    if terms is None:
        return None
    form, _, pairs, p = terms
    if form == "GROMOS bond":  # r0 [nm], k [kJ/mol/nm^4]
        return potentials.QuarticBond(pairs, k=p[:, 1] * KJ_PER_MOL / NM ** 4, r0=p[:, 0] * NM)
    if form == "1-4 Lennard-Jones":  # sigma [nm], epsilon [kJ/mol]
        return potentials.LJCoulombPairs(pairs, 0.0, p[:, 0] * NM, p[:, 1] * KJ_PER_MOL)
    # A/r^12 - C/r^6 [kJ/mol nm^12, nm^6] as 4 eps ((s/r)^12 - (s/r)^6): s^6 = A/C, eps =
    # C^2/(4A) (the same pair energy to round-off); a pair with only one of them has no sigma
    c6, c12 = p[:, 0] * KJ_PER_MOL * NM ** 6, p[:, 1] * KJ_PER_MOL * NM ** 12
    live = (c6 != 0.0) | (c12 != 0.0)
    bad = np.flatnonzero(live & ((c6 <= 0.0) | (c12 <= 0.0)))
    if bad.size:
        k = int(bad[0])
        raise InputError(f"from_openmm: force #{f_index} {name}: pair {k} "
                         f"{tuple(pairs[k].tolist())} has C = {p[k, 0]:g}, A = {p[k, 1]:g}: "
                         "avimd takes such pairs with both C6 and C12 positive (or both zero)")
    if not live.any():
        return None
    sigma = (c12[live] / c6[live]) ** (1.0 / 6.0)
    return potentials.LJCoulombPairs(pairs[live], 0.0, sigma, c6[live] ** 2 / (4.0 * c12[live]))


def _custom_angles(force, name, f_index):
    import potentials

    terms = _custom_terms(force, name, f_index, 3)
    if terms is None:
        return None
    _, _, triples, p = terms  # p: theta0 [rad], k [kJ/mol]
    return potentials.CosineAngle(triples, k=p[:, 1] * KJ_PER_MOL, theta0=p[:, 0])


def _restraint(force, name, f_index, terms, count, get):
    """``(k, values, atoms)`` of a harmonic restraint in :data:`RESTRAINTS`' form for class
    ``name`` (k [eV/Å²] for avimd's 1/2 k d^2; the other parameters by name, per term, in
    OpenMM's units; the terms' atoms (m, terms)), or None when it has no terms; refuses,
    naming what it has, any other expression or parameters. ``count`` and ``get`` name the
    force's methods counting and reading its terms."""
    import re

    what, pattern, wanted = RESTRAINTS[name]
    match = re.fullmatch(pattern, _expression(force))
    per = _per_term_names(force, name)
    named = {force.getGlobalParameterName(i): force.getGlobalParameterDefaultValue(i)
             for i in range(force.getNumGlobalParameters())}
    problem = None
    if match is None:
        problem = f"energy {force.getEnergyFunction()!r}"
    elif sorted(per + list(named)) != sorted(wanted):
        problem = (f"per-term parameters {per} and global parameters {sorted(named)} (it takes "
                   f"{', '.join(wanted)}, each per term or global)")
    if problem is not None:
        _cannot_compile(f_index, name, problem, f"{what} with or without '0.5*'")
    m = getattr(force, count)()
    if m == 0:
        return None
    rows = [getattr(force, get)(t) for t in range(m)]
    atoms = np.array([r[:terms] for r in rows], np.int64)
    given = np.array([list(r[terms]) for r in rows], float).reshape(m, len(per))
    values = {p: given[:, per.index(p)] if p in per else np.full(m, float(named[p]))
              for p in wanted}
    # avimd's 1/2 k d^2: OpenMM's k d^2 is twice its k
    k = values.pop("k") * KJ_PER_MOL / NM ** 2 * (1.0 if match.group(1) else 2.0)
    return k, values, atoms


def _position_restraints(force, name, f_index):
    """A CustomExternalForce position restraint (:data:`RESTRAINTS`) as
    :class:`potentials.PositionRestraint`."""
    import potentials

    restraint = _restraint(force, name, f_index, 1, "getNumParticles", "getParticleParameters")
    if restraint is None:
        return None
    k, p, atoms = restraint  # x0, y0, z0 [nm]
    return potentials.PositionRestraint(atoms[:, 0], k=k, x0=p["x0"] * NM, y0=p["y0"] * NM,
                                        z0=p["z0"] * NM)


def _custom_nonbonded(force, name, f_index, n, box, skin):
    """A Lennard-Jones CustomNonbondedForce (:data:`CUSTOM`: CHARMM's by type pair, GROMACS's
    from per-atom roots of C6 and C12) as :class:`potentials.TabulatedLJ`."""
    import potentials

    openmm = _openmm()
    form, _ = _custom_form(force, name, f_index)
    cutoff = _cutoff_of(force, f_index, name, box, openmm.CustomNonbondedForce)
    where = f"from_openmm: force #{f_index} {name}"
    if force.getNumInteractionGroups():
        raise InputError(f"{where} has interaction groups, which avimd does not compile")
    if getattr(force, "getNumComputedValues", lambda: 0)():  # (OpenMM 8.1 on)
        raise InputError(f"{where} has computed values, which avimd does not compile")
    if form.startswith("A1 A2"):  # per-atom roots of C6 and C12: a type per distinct pair
        per_atom = np.array([force.getParticleParameters(i) for i in range(n)], float)
        roots, types = np.unique(per_atom, axis=0, return_inverse=True)
        c, a = roots[:, 0], roots[:, 1]
        acoef, bcoef = np.outer(a, a), np.outer(c, c)
    else:
        tables = _type_tables(force, where)
        types = np.array([force.getParticleParameters(i)[0] for i in range(n)])
        if not np.array_equal(types, np.round(types)):
            raise InputError(f"{where}: the per-particle types are not whole numbers")
        acoef = tables["acoef"] if form.startswith("A/r^12") else tables["acoef"] ** 2
        bcoef = tables["bcoef"]  # (the second form's table holds sqrt(A): (a/r^6)^2)
    pairs = np.array([force.getExclusionParticles(k) for k in range(force.getNumExclusions())],
                     np.int64).reshape(-1, 2)
    switch = _value(force.getSwitchingDistance(), "nanometer") * NM \
        if force.getUseSwitchingFunction() and cutoff is not None else None
    return potentials.TabulatedLJ(types.reshape(-1).astype(np.int64),
                                  acoef * KJ_PER_MOL * NM ** 12, bcoef * KJ_PER_MOL * NM ** 6,
                                  cutoff, switch=switch, exclusions=pairs, skin=skin,
                                  dispersion_correction=bool(force.getUseLongRangeCorrection()
                                                             and cutoff is not None))


def _gbsa_obc(force, f_index, n, box):
    """OpenMM's GBSAOBCForce (OBC2 radii, the ACE surface term, its Coulomb constant) as
    :class:`potentials.GeneralizedBorn`."""
    import potentials

    rows = [force.getParticleParameters(i) for i in range(n)]
    q = np.array([_value(r[0], "elementary_charge") for r in rows])
    radii = np.array([_value(r[1], "nanometer") for r in rows]) * NM
    scales = np.array([float(r[2]) for r in rows])
    cutoff = _cutoff_of(force, f_index, "GBSAOBCForce", box, _openmm().GBSAOBCForce)
    return potentials.GeneralizedBorn(
        q, radii, scales, model="OBC2", solute_dielectric=force.getSoluteDielectric(),
        solvent_dielectric=force.getSolventDielectric(),
        surface_energy=_value(force.getSurfaceAreaEnergy(), "kilojoule_per_mole/nanometer**2")
        * KJ_PER_MOL / NM ** 2, probe_radius=0.14 * NM, offset=GB_OFFSET_NM * NM,
        cutoff=cutoff, coulomb=OPENMM_COULOMB * KJ_PER_MOL * NM, inside=True)


def _cutoff_of(force, f_index, name, box, cls):
    """The cutoff [Å] of a CustomNonbondedForce or a GB force (of class ``cls``: its method
    constants), None without one; its periodicity checked against the system's."""
    method = force.getNonbondedMethod()
    where = f"from_openmm: force #{f_index} {name}"
    if method == cls.CutoffPeriodic and box is None:
        raise InputError(f"{where} is periodic but the system has no box")
    if method != cls.CutoffPeriodic and box is not None:
        raise InputError(f"{where} is not periodic (method {method}) in a periodic system; "
                         "avimd evaluates every part in the system's box")
    if method == cls.NoCutoff:
        return None
    return _value(force.getCutoffDistance(), "nanometer") * NM


#: OpenMM's dielectric offset of the Born radii [nm] (GBSAOBCForce's; the implicit/*.xml
#: forms write theirs, which is checked)
GB_OFFSET_NM = 0.009

#: The pieces of OpenMM's implicit-solvent CustomGBForce forms (openmm.app's
#: ``internal/customgbforces.py``: implicit/hct.xml, obc1.xml, obc2.xml, gbn.xml, gbn2.xml),
#: spaces removed: the descreening sum I (the HCT integral and its definitions, GBn's neck
#: integral added by neck type), the Born radius B (HCT, or OBC's tanh of a cubic in psi =
#: I or, the coefficients per atom in GBn2), and the energy terms: self, ACE surface
#: (optional), pair; each with its definitions after ";".
_GB_VDW = ("select(step(r+sr2-or1),0.5*(1/L-1/U+0.25*(r-sr2^2/r)*(1/(U^2)-1/(L^2))+"
           "0.5*log(L/U)/r),0)")
_GB_VDW_DEFS = {"U": "r+sr2", "L": "max(or1,D)", "D": "abs(r-sr2)"}
_GB_NECK = ("step(radius1+radius2+neckCut-r)*getm0(radindex1,radindex2)/(1+100*(r-getd0("
            "radindex1,radindex2))^2+0.3*1000000*(r-getd0(radindex1,radindex2))^6)")
_GB_NECK_DEFS = dict(_GB_VDW_DEFS, Ivdw=_GB_VDW, Ineck=_GB_NECK, radius1="or1+offset",
                     radius2="or2+offset")
_GB_OBC = (r"1/\(1/or-tanh\((?:" + _NUMBER + r"\*)?psi(?:-" + _NUMBER + r"\*psi\^2)?\+"
           + _NUMBER + r"\*psi\^3\)/radius\)")
_GB_OBC_PER_ATOM = "1/(1/or-tanh(alpha*psi-beta*psi^2+gamma*psi^3)/radius)"
_GB_SCREEN = r"\(1/soluteDielectric-(1|exp\(-kappa\*{}\))/solventDielectric\)"
_GB_SELF = r"-0\.5\*" + _NUMBER + r"\*" + _GB_SCREEN.format("B") + r"\*charge\^2/B"
_GB_SURFACE = _NUMBER + r"\*\(radius\+" + _NUMBER + r"\)\^2\*\(radius/B\)\^6"
_GB_PAIR = (r"-" + _NUMBER + r"\*" + _GB_SCREEN.format("f") + r"\*charge1\*charge2(?:/f|"
            r"\*\(1/f-" + _NUMBER + r"\))")
_GB_F = "sqrt(r^2+B1*B2*exp(-r^2/(4*B1*B2)))"


def _gb_pieces(expression):
    """``(main, {name: definition})`` of one CustomGBForce expression, spaces removed."""
    import re

    main, *defs = re.sub(r"\s+", "", expression).rstrip(";").split(";")
    table = {}
    for d in defs:
        key, _, value = d.partition("=")
        table[key] = value
    return main, table


def _custom_gb(force, f_index, n, box):
    """An implicit-solvent CustomGBForce in the forms of OpenMM's implicit/hct.xml, obc1.xml,
    obc2.xml, gbn.xml and gbn2.xml (:data:`_GB_VDW` ...) as
    :class:`potentials.GeneralizedBorn`; refuses any other form naming what it has."""
    import re

    import potentials

    openmm = _openmm()
    cgb = openmm.CustomGBForce
    name = "CustomGBForce"
    compiled = ("the generalized Born forms of OpenMM's implicit/hct.xml, obc1.xml, obc2.xml, "
                "gbn.xml and gbn2.xml (HCT, OBC1, OBC2, GBn, GBn2)")

    def refuse(problem):
        _cannot_compile(f_index, name, problem, compiled)

    per = [force.getPerParticleParameterName(i)
           for i in range(force.getNumPerParticleParameters())]
    if sorted(per) not in (["charge", "or", "sr"], ["charge", "or", "radindex", "sr"],
                           ["alpha", "beta", "charge", "gamma", "or", "radindex", "sr"]):
        refuse(f"per-particle parameters {per}")
    for what, count in (("global parameters", force.getNumGlobalParameters()),
                        ("exclusions", force.getNumExclusions())):
        if count:
            refuse(f"{count} {what}")
    values = [force.getComputedValueParameters(i) for i in range(force.getNumComputedValues())]
    if len(values) != 2 or values[0][0] != "I" or values[1][0] != "B":
        refuse(f"computed values {[v[0] for v in values]} (the forms compute I, then B)")
    if values[0][2] != cgb.ParticlePairNoExclusions or values[1][2] != cgb.SingleParticle:
        refuse("computed values of other kinds (the forms: I over pairs, B per particle)")
    i_main, i_defs = _gb_pieces(values[0][1])
    neck = None
    if i_main == _GB_VDW and i_defs == _GB_VDW_DEFS:
        offset_i = None
    elif i_main == "Ivdw+neckScale*Ineck" and \
            {k: i_defs.get(k) for k in _GB_NECK_DEFS} == _GB_NECK_DEFS and \
            set(i_defs) == set(_GB_NECK_DEFS) | {"neckScale", "neckCut", "offset"} and \
            "radindex" in per:
        try:
            neck = (float(i_defs["neckScale"]), float(i_defs["neckCut"]))
            offset_i = float(i_defs["offset"])
        except ValueError:
            refuse(f"the descreening sum I = {values[0][1]!r}")
    else:
        refuse(f"the descreening sum I = {values[0][1]!r}")
    if ("radindex" in per) != (neck is not None):
        refuse("neck types (radindex) without the neck integral in I, or the reverse")
    b_main, b_defs = _gb_pieces(values[1][1])
    offset = None
    per_atom_abc = "alpha" in per
    if b_main == "1/(1/or-I)" and not b_defs and not per_atom_abc:
        model = "HCT"
    else:
        match = None if per_atom_abc else re.fullmatch(_GB_OBC, b_main)
        if (match is None and not (per_atom_abc and b_main == _GB_OBC_PER_ATOM)) or \
                b_defs.get("psi") != "I*or" or b_defs.get("radius") != "or+offset" or \
                set(b_defs) != {"psi", "radius", "offset"}:
            refuse(f"the Born radius B = {values[1][1]!r}")
        if per_atom_abc:
            model = None  # (read per atom below)
        else:
            a, b, c = match.groups()
            model = (1.0 if a is None else float(a), 0.0 if b is None else float(b), float(c))
        offset = float(b_defs["offset"])
    terms = [force.getEnergyTermParameters(i) for i in range(force.getNumEnergyTerms())]
    kinds = [t[1] for t in terms]
    if kinds not in ([cgb.SingleParticle, cgb.SingleParticle, cgb.ParticlePairNoExclusions],
                     [cgb.SingleParticle, cgb.ParticlePairNoExclusions]):
        refuse(f"energy terms of kinds {kinds} (the forms: self, surface (optional), pair)")
    pieces = [_gb_pieces(t[0]) for t in terms]
    settings = {}
    for main, defs in pieces:
        for key in ("solventDielectric", "soluteDielectric", "kappa", "offset", "cutoff"):
            if key in defs:
                if settings.setdefault(key, defs[key]) != defs[key]:
                    refuse(f"energy terms disagreeing on {key}")
    self_match = re.fullmatch(_GB_SELF, pieces[0][0])
    pair_main, pair_defs = pieces[-1]
    pair_match = re.fullmatch(_GB_PAIR, pair_main)
    if self_match is None:
        refuse(f"the energy term {terms[0][0]!r}")
    if pair_match is None or pair_defs.get("f") != _GB_F:
        refuse(f"the energy term {terms[-1][0]!r}")
    surface = 0.0
    probe = 0.14
    if len(pieces) == 3:
        main, defs = pieces[1]
        match = re.fullmatch(_GB_SURFACE, main)
        if match is None or defs.get("radius") != "or+offset":
            refuse(f"the energy term {terms[1][0]!r}")
        surface = float(match.group(1)) / (4.0 * math.pi)
        probe = float(match.group(2))
    k_self, screen_self = float(self_match.group(1)), self_match.group(2)
    k_pair, screen_pair, shift = (float(pair_match.group(1)), pair_match.group(2),
                                  pair_match.group(3))
    try:
        solvent = float(settings["solventDielectric"])
        solute = float(settings["soluteDielectric"])
        kappa = float(settings.get("kappa", 0.0))
        offset_e = float(settings.get("offset", GB_OFFSET_NM if offset is None else offset))
    except (KeyError, ValueError):
        refuse(f"energy terms without numeric dielectrics ({settings})")
    if k_self != k_pair or (screen_self == "1") != (screen_pair == "1") or \
            (screen_self != "1") != (kappa > 0.0):
        refuse("self and pair terms of different constants or screening")
    for other in (offset, offset_i):
        if other is not None and abs(other - offset_e) > 1e-12:
            refuse(f"offsets {other} and {offset_e} in I or B and the energy")
    cutoff = _cutoff_of(force, f_index, name, box, cgb)
    if (shift is None) != (cutoff is None) or (
            cutoff is not None and abs(float(shift) - NM / cutoff) > 1e-9 * NM / cutoff):
        refuse(f"a pair term shifted by {shift} with the cutoff "
               f"{None if cutoff is None else cutoff / NM} nm (the forms shift by 1/cutoff)")
    if cutoff is not None and kappa > 0.0:
        refuse("salt screening with a cutoff")
    if force.getNumTabulatedFunctions() and neck is None:
        refuse(f"{force.getNumTabulatedFunctions()} tabulated functions")
    rows = np.array([force.getParticleParameters(i) for i in range(n)], float)
    column = {key: rows[:, per.index(key)] for key in per}
    q, rho, s = column["charge"], column["or"], column["sr"]
    if (rho <= 0.0).any():
        refuse(f"offset radius {rho[rho <= 0.0][0]} nm at atom {int(np.argmax(rho <= 0.0))}")
    if model is None:
        model = (column["alpha"], column["beta"], column["gamma"])
    extra = {}
    if neck is not None:
        tables = _type_tables(force, f"from_openmm: force #{f_index} {name}",
                              ("getm0", "getd0"), "a neck table")
        if len({t.shape for t in tables.values()} | {(len(tables["getm0"]),) * 2}) != 1:
            refuse(f"neck tables of shapes {[t.shape for t in tables.values()]} (square)")
        types = column["radindex"]
        if not np.array_equal(types, np.round(types)) or (types < 0).any() or \
                types.max() >= len(tables["getm0"]):
            refuse(f"neck types (radindex) that are not whole numbers below the tables' "
                   f"{len(tables['getm0'])}")
        extra = dict(neck_types=types.astype(np.int64), neck_m0=tables["getm0"] / NM,
                     neck_d0=tables["getd0"] * NM, neck_scale=neck[0], neck_cutoff=neck[1] * NM)
    return potentials.GeneralizedBorn(
        q, (rho + offset_e) * NM, s / rho, model=model, solute_dielectric=solute,
        solvent_dielectric=solvent, surface_energy=surface * KJ_PER_MOL / NM ** 2,
        probe_radius=probe * NM, offset=offset_e * NM, kappa=kappa / NM, cutoff=cutoff,
        coulomb=k_self * KJ_PER_MOL * NM, inside=False, **extra)


def _type_tables(force, where, names=("acoef", "bcoef"), what="a type-pair table"):
    """{name: table}: a custom force's Discrete2DFunction tables by (first index, second
    index), f(a, b) = values[a + nx b]: the type-pair Lennard-Jones's acoef and bcoef, or GBn's
    neck tables getm0 and getd0 (square)."""
    openmm = _openmm()
    tables = {}
    for k in range(force.getNumTabulatedFunctions()):
        fn = force.getTabulatedFunction(k)
        label = force.getTabulatedFunctionName(k)
        if not isinstance(fn, openmm.Discrete2DFunction):
            raise InputError(f"{where}: its function {label!r} is a {type(fn).__name__}, not "
                             f"the Discrete2DFunction of {what}")
        nx, ny, values = fn.getFunctionParameters()
        tables[label] = np.array(values, float).reshape(ny, nx).T  # values[a + nx b]
    if sorted(tables) != sorted(names):
        raise InputError(f"{where}: its tables are {sorted(tables)}, not "
                         f"{' and '.join(names)}")
    return tables


def _cmap(force):
    import potentials

    if force.getNumTorsions() == 0:
        return None
    maps = []
    for k in range(force.getNumMaps()):
        size, energy = force.getMapParameters(k)
        flat = np.array([_value(e, "kilojoule_per_mole") for e in energy]) * KJ_PER_MOL
        maps.append(flat.reshape(size, size).T)  # OpenMM: energy[i + size j] at (phi_i, psi_j)
    rows = [force.getTorsionParameters(t) for t in range(force.getNumTorsions())]
    a = np.array(rows, dtype=np.int64)
    return potentials.CMAPTorsion(a[:, 1:9], maps, a[:, 0])


def _virtual_sites(system, openmm):
    """``(sites, parents, weights, cross)`` of the system's virtual sites (OpenMM's
    TwoParticleAverageSite and ThreeParticleAverageSite, TIP4P's and OPC's M, and
    OutOfPlaneSite, TIP5P's lone pairs: its cross weight from 1/nm to 1/Å), or None; other
    kinds are refused by name."""
    rows = []
    for i in range(system.getNumParticles()):
        if not system.isVirtualSite(i):
            continue
        site = system.getVirtualSite(i)
        kind = type(site).__name__
        parents = [site.getParticle(j) for j in range(site.getNumParticles())]
        if kind == "OutOfPlaneSite":
            w12, w13 = site.getWeight12(), site.getWeight13()
            weights, cross = [1.0 - w12 - w13, w12, w13], site.getWeightCross() / NM
        elif kind in ("TwoParticleAverageSite", "ThreeParticleAverageSite"):
            weights = [site.getWeight(j) for j in range(len(parents))]
            weights += [0.0] * (3 - len(weights))
            cross = 0.0
            if abs(sum(weights) - 1.0) > 1e-12:
                raise InputError(f"from_openmm: virtual site {i}'s weights {weights} do not "
                                 "sum to 1: the site would not move with its molecule")
        else:
            raise InputError(f"from_openmm: particle {i} is a virtual site of kind {kind}, "
                             "which avimd does not place (it places TwoParticleAverageSite, "
                             "ThreeParticleAverageSite and OutOfPlaneSite sites: TIP4P's, "
                             "OPC's and TIP5P's)")
        rows.append((i, parents + [-1] * (3 - len(parents)), weights, cross))
    if not rows:
        return None
    return tuple(np.array([r[k] for r in rows]) for k in range(4))


def _on_sites(pot, sites, n):
    """``pot`` wrapped in potentials.VirtualSites where its particles hold sites."""
    import potentials

    inside = np.isin(sites[0], pot.default_particles(n))
    if not inside.any():
        return pot
    return potentials.VirtualSites(pot, sites[0][inside], sites[1][inside], sites[2][inside],
                                   sites[3][inside])


def _labelled(system):
    """``(index, force, class name, label)`` of each force of an OpenMM system: the label its
    subsystems' names start with (the class name, a second force of a class ``Class#2``), None
    for the CMMotionRemover avimd drops."""
    seen = {}
    for f_index, force in enumerate(system.getForces()):
        name = type(force).__name__
        if name == "CMMotionRemover":
            yield f_index, force, name, None
            continue
        seen[name] = seen.get(name, 0) + 1
        yield f_index, force, name, name if seen[name] == 1 else f"{name}#{seen[name]}"


def _without_terms(force):
    """Whether a bonded or custom bonded force has no terms (no subsystem: from_openmm notes
    it and goes on)."""
    for count in ("getNumBonds", "getNumAngles", "getNumTorsions"):
        if hasattr(force, count):
            return getattr(force, count)() == 0
    return False


def mts_steps(system, dt, groups):
    """The steps of OpenMM's ``MTSIntegrator(dt, groups)`` for :func:`from_openmm`'s ``dt``:
    ``{name: step}`` for the forces of ``system`` by their force groups (a NonbondedForce's
    reciprocal part by its reciprocal-space group), each group on ``dt`` divided by its
    substeps, so that an OpenMM script's nested plan runs here with its steps.

    OpenMM computes each exception's share of the reciprocal sum, -k_e q_i q_j erf(alpha r)
    / r, with the direct space (the NonbondedForce's own group), as :func:`from_openmm` does
    by default (``NonbondedForce.direct.exclusions``, which the NonbondedForce's step here
    covers): OpenMM's plan to round-off (``tests/test_forcefield.py``: 2.1e-14 Å after 20
    outer steps, against 4.1e-7 Å with ``exclusion_correction="reciprocal"``, whose
    reciprocal part holds it).

    Parameters
    ----------
    system : openmm.System
    dt : float or openmm Quantity
        The outer step [ASE time units, or a Quantity of time: ``4 * unit.femtosecond``].
    groups : list of (int, int)
        ``(force group, substeps)`` as MTSIntegrator takes them: ``[(1, 1), (0, 2)]`` puts
        group 1 on dt and group 0 on dt / 2. Every group a force is in must be listed (OpenMM
        would not evaluate the others; avimd runs every force).
    """
    openmm = _openmm()
    if not isinstance(system, openmm.System):
        raise InputError(f"mts_steps: system must be an openmm.System, got "
                         f"{type(system).__name__}")
    outer = time_from_quantity(dt, "mts_steps: dt") if is_quantity(dt) else dt
    if isinstance(outer, bool) or not isinstance(outer, (int, float, np.integer, np.floating)) \
            or not math.isfinite(outer) or outer <= 0:
        raise InputError(f"mts_steps: dt (the outer step) must be a number > 0 [ASE time "
                         f"units] or an OpenMM Quantity of time, got {dt!r}")
    try:
        pairs = [(g, k) for g, k in groups]
    except (TypeError, ValueError):
        raise InputError(f"mts_steps: groups must be (force group, substeps) pairs, as "
                         f"MTSIntegrator takes them, got {groups!r}") from None
    substeps = {}
    for g, k in pairs:
        for value, what in ((g, "force group"), (k, "substeps")):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
                raise InputError(f"mts_steps: {what} {value!r} in {groups!r} is not an integer")
        if not 0 <= g <= 31 or k < 1:
            raise InputError(f"mts_steps: ({g}, {k}): force groups are 0-31 and substeps >= 1")
        if g in substeps:
            raise InputError(f"mts_steps: force group {g} is listed twice in {groups!r}")
        substeps[int(g)] = int(k)

    def step(f_index, name, group, what=""):
        if group not in substeps:
            raise InputError(f"mts_steps: force #{f_index} {name}{what} is in force group "
                             f"{group}, which groups {pairs} does not list (MTSIntegrator would "
                             "not evaluate it; avimd runs every force)")
        return outer / substeps[group]

    steps = {}
    for f_index, force, name, label in _labelled(system):
        if label is None or _without_terms(force):  # (from_openmm makes no subsystem of it)
            continue
        group = force.getForceGroup()
        steps[label] = step(f_index, name, group)
        if name == "NonbondedForce" and _has_reciprocal(force):
            reciprocal = force.getReciprocalSpaceForceGroup()
            steps[f"{label}.reciprocal"] = step(f_index, name, group if reciprocal < 0 else
                                                reciprocal, "'s reciprocal space")
    return steps


def from_openmm(system, positions, dt, box_vectors=None, constraints="keep", topology=None,
                skin=1.0, direct_split=None, exclusion_correction="direct"):
    """``(atoms, subsystems)`` of an OpenMM ``System`` (module docstring).

    Parameters
    ----------
    system : openmm.System
    positions : openmm Quantity or array_like, shape (n, 3)
        Positions; a plain array is read in nm.
    dt : float, openmm Quantity or dict
        The step of every part [ASE time units, or an OpenMM Quantity of time:
        ``2 * unit.femtosecond``], or a dict ``{name: step}`` keyed by subsystem name
        (``"NonbondedForce.reciprocal"``) or force class (``"NonbondedForce"``, all its
        parts).
    box_vectors : openmm Quantity or (3, 3) array_like, optional
        The periodic box [nm]; default the system's default box when it is periodic.
    constraints : {"keep", "drop"}
        Keep the system's constraints (as ASE FixBondLengths on the atoms) or drop them.
    topology : openmm.app.Topology, optional
        For the chemical elements (otherwise guessed from the masses).
    skin : float
        Verlet-list skin [Å] of the non-bonded direct part.
    direct_split : (float, float), optional
        (r_in, r_out) [Å]: the direct part as two subsystems, ``NonbondedForce.direct.near``
        (switched off from r_in to r_out, over a list reaching r_out only) and
        ``NonbondedForce.direct.far`` (the smooth remainder), for r-RESPA's distance split
        (:class:`potentials.LJCoulomb`'s ``split``). ``dt`` may give both as
        ``"NonbondedForce.direct"``.
    exclusion_correction : {"direct", "reciprocal"}
        Where the Ewald and PME excluded pairs' share of the reciprocal sum, -k_e q_i q_j
        erf(alpha r) / r, is taken out: with the direct space, as OpenMM computes it (in the
        NonbondedForce's own force group), in ``NonbondedForce.direct.exclusions``
        (:class:`potentials.EwaldExclusions`; default: a ``dt`` key
        ``"NonbondedForce.direct"`` steps it with the direct part), or in
        ``NonbondedForce.reciprocal``. The totals are the same; a multiple-time-step plan
        with the reciprocal part on a long step is not: the correction is a pair force along
        the bonds of each molecule, and a slow step's impulses excite the stiff modes they
        push along (on villin with flexible water, everything else at 0.5 fs, PME at 4 or 6
        fs: std E 0.41 and 1.09 eV with the correction on the direct step, 1.48 and 4.17 eV
        with it in the reciprocal part; benchmarks/README.md, "Where the excluded pairs'
        correction goes").

    Returns
    -------
    atoms : ase.Atoms
        Positions [Å], masses [amu], the box as its cell (pbc when periodic), the constraints,
        and ``info["openmm_notes"]``: what the import decided (PME parameters, dropped forces).
    subsystems : list of avimd.Subsystem
    """
    from .subsystems import Subsystem

    openmm = _openmm()
    if not isinstance(system, openmm.System):
        raise InputError(f"from_openmm: system must be an openmm.System, got "
                         f"{type(system).__name__}")
    if exclusion_correction not in EXCLUSION_CORRECTIONS:
        raise InputError(f"from_openmm: exclusion_correction must be 'direct' or "
                         f"'reciprocal', got {exclusion_correction!r}")
    if constraints not in ("keep", "drop"):
        raise InputError(f"from_openmm: constraints must be 'keep' or 'drop', got "
                         f"{constraints!r}")
    n = system.getNumParticles()
    x = _strip(positions, "nanometer") * NM
    if x.shape != (n, 3):
        raise InputError(f"from_openmm: positions have shape {x.shape}, the system has {n} "
                         "particles: give (n, 3) positions in nm")
    if not np.isfinite(x).all():
        raise InputError("from_openmm: positions are not all finite")
    sites = _virtual_sites(system, openmm)
    box = _box(system, box_vectors)
    masses = np.array([_value(system.getParticleMass(i), "dalton") for i in range(n)])
    notes = []
    parts = []
    for f_index, force, name, label in _labelled(system):
        if name not in SUPPORTED:
            raise InputError(f"from_openmm: force #{f_index} is {_article(name)} {name}, which "
                             f"avimd cannot represent (it imports {', '.join(SUPPORTED)}); "
                             f"{_instead(name)}")
        if label is None:
            notes.append(f"force #{f_index} CMMotionRemover dropped: the AVI conserves the "
                         "total momentum itself (PME to its interpolation error)")
            continue
        if name == "NonbondedForce":
            for suffix, pot in _nonbonded(force, n, box, skin, notes, direct_split,
                                          exclusion_correction, x):
                parts.append((f"{label}.{suffix}", pot))
        else:
            if name == "CustomNonbondedForce":
                pot = _custom_nonbonded(force, name, f_index, n, box, skin)
            elif name == "CustomTorsionForce":
                pot = _custom_torsions(force, name, f_index)
            elif name == "CustomBondForce":
                pot = _custom_bonds(force, name, f_index)
            elif name == "CustomAngleForce":
                pot = _custom_angles(force, name, f_index)
            elif name == "CustomExternalForce":
                pot = _position_restraints(force, name, f_index)
            elif name == "GBSAOBCForce":
                pot = _gbsa_obc(force, f_index, n, box)
            elif name == "CustomGBForce":
                pot = _custom_gb(force, f_index, n, box)
            else:
                pot = _bonded(force, name)
            if pot is not None:
                parts.append((label, pot))
            else:
                notes.append(f"force #{f_index} {name} has no terms: no subsystem")
    if not parts:
        raise InputError("from_openmm: the system has no forces avimd can run")
    if sites is not None:  # the potentials acting on sites place them and fold their forces
        parts = [(name, _on_sites(pot, sites, n)) for name, pot in parts]
        notes.append(f"{len(sites[0])} virtual sites, placed from their parent atoms in each "
                     "subsystem acting on them (potentials.VirtualSites)")
    steps = _steps(dt, [p[0] for p in parts])
    subsystems = [Subsystem(pot, steps[name], name=name) for name, pot in parts]
    site_mask = np.zeros(n, bool)
    if sites is not None:
        site_mask[sites[0]] = True
    # massless particles that are not sites: FixAtoms (a site's mass stays 0)
    frozen = np.flatnonzero((masses == 0.0) & ~site_mask)
    atoms = Atoms(numbers=_numbers(system, topology), positions=x,
                  cell=box if box is not None else np.zeros((3, 3)),
                  pbc=box is not None)
    safe = masses * DA
    safe[frozen] = 1.0  # massless particles are immobile in OpenMM: FixAtoms here
    safe[site_mask] = 0.0
    atoms.set_masses(safe)
    fixes = []
    if frozen.size:
        from ase.constraints import FixAtoms

        fixes.append(FixAtoms(indices=frozen))
        notes.append(f"{frozen.size} massless particles are fixed (FixAtoms), as OpenMM "
                     "holds them")
    m = system.getNumConstraints()
    if m:
        pairs = np.zeros((m, 2), np.int64)
        lengths = np.zeros(m)
        for k in range(m):
            i, j, d = system.getConstraintParameters(k)
            pairs[k] = (i, j)
            lengths[k] = _value(d, "nanometer") * NM
        if constraints == "keep":
            from ase.constraints import FixBondLengths

            fixes.append(FixBondLengths(pairs, bondlengths=lengths, tolerance=1e-10))
            notes.append(f"{m} constraints kept (FixBondLengths: SHAKE/RATTLE, SETTLE for "
                         "rigid water)")
        else:
            bonded = set()
            for name, pot in parts:
                if name.startswith("HarmonicBondForce"):
                    bonded |= set(map(tuple, np.sort(pot.terms, axis=1).tolist()))
            loose = [tuple(p) for p in np.sort(pairs, axis=1).tolist() if tuple(p) not in bonded]
            notes.append(f"{m} constraints dropped; {len(loose)} of those pairs have no bond "
                         "term" + (f" (first {loose[0]})" if loose else ""))
    if fixes:
        atoms.set_constraint(fixes)
    atoms.info["openmm_notes"] = notes
    for note in notes:
        log.info("from_openmm: %s", note)
    return atoms, subsystems


def from_openmm_files(pdb, forcefield_xmls, dt, nonbonded="PME", cutoff_nm=0.9,
                      constraints=None, rigid_water=False, ewald_error_tolerance=5e-4,
                      keep_constraints="keep", skin=1.0, direct_split=None, switch_nm=None,
                      exclusion_correction="direct", kappa_per_nm=None):
    """``(atoms, subsystems)`` from a PDB file and OpenMM force-field XML files, through
    ``openmm.app.ForceField.createSystem``.

    Parameters
    ----------
    pdb : str or path
    forcefield_xmls : list of str
        e.g. ``["amber14-all.xml", "amber14/tip3pfb.xml"]``.
    dt : float, openmm Quantity or dict
        As for :func:`from_openmm`.
    nonbonded : {"NoCutoff", "CutoffNonPeriodic", "CutoffPeriodic", "Ewald", "PME"}
    cutoff_nm : float
        The non-bonded cutoff [nm].
    switch_nm : float, optional
        Where the Lennard-Jones switch begins [nm] (createSystem's switchDistance, below the
        cutoff; CHARMM force fields are usually run with one).
    constraints : {None, "HBonds", "AllBonds", "HAngles"}
        OpenMM's createSystem constraints; ``rigid_water`` its rigidWater.
    ewald_error_tolerance : float
    kappa_per_nm : float, optional
        The Debye screening of an implicit solvent's salt [1/nm] (createSystem's
        implicitSolventKappa for ``implicit/*.xml``'s generalized Born; 367.434915
        sqrt(c / (eps_solvent T)) for c in mol/L, as AmberPrmtopFile converts: 0.93 / nm for
        0.15 M at 300 K).
    keep_constraints, skin, direct_split, exclusion_correction
        :func:`from_openmm`'s ``constraints``, ``skin``, ``direct_split`` and
        ``exclusion_correction``.
    """
    openmm = _openmm()
    from openmm import app

    methods = ("NoCutoff", "CutoffNonPeriodic", "CutoffPeriodic", "Ewald", "PME")
    if nonbonded not in methods:
        raise InputError(f"from_openmm_files: nonbonded must be one of {methods}, got "
                         f"{nonbonded!r}")
    kinds = {None: None, "HBonds": app.HBonds, "AllBonds": app.AllBonds,
             "HAngles": app.HAngles}
    if constraints not in kinds:
        raise InputError(f"from_openmm_files: constraints must be one of {list(kinds)}, got "
                         f"{constraints!r}")
    if not (isinstance(cutoff_nm, numbers.Real) and math.isfinite(cutoff_nm) and cutoff_nm > 0):
        raise InputError(f"from_openmm_files: cutoff_nm must be a number > 0, got "
                         f"{cutoff_nm!r}")
    options = {}  # createSystem's optional arguments
    if switch_nm is not None:
        if not (isinstance(switch_nm, numbers.Real) and 0 < switch_nm < cutoff_nm):
            raise InputError(f"from_openmm_files: switch_nm must be a number between 0 and "
                             f"cutoff_nm ({cutoff_nm:g} nm), got {switch_nm!r}")
        options["switchDistance"] = switch_nm * openmm.unit.nanometer
    if kappa_per_nm is not None:
        if isinstance(kappa_per_nm, bool) or not isinstance(kappa_per_nm, numbers.Real) or \
                not math.isfinite(kappa_per_nm) or kappa_per_nm < 0:
            raise InputError(f"from_openmm_files: kappa_per_nm must be a number >= 0 [1/nm], "
                             f"got {kappa_per_nm!r}")
        options["implicitSolventKappa"] = kappa_per_nm / openmm.unit.nanometer
    try:
        structure = app.PDBFile(str(pdb))
    except Exception as err:
        raise InputError(f"from_openmm_files: cannot read PDB {str(pdb)!r}: {err}") from err
    try:
        ff = app.ForceField(*forcefield_xmls)
    except Exception as err:
        raise InputError(f"from_openmm_files: cannot load force field {forcefield_xmls!r}: "
                         f"{err}") from err
    try:
        # the force field's extra particles (TIP4P's and OPC's M sites) where the PDB has none:
        # OpenMM's Modeller adds them (a no-op for force fields without them)
        structure = app.Modeller(structure.topology, structure.positions)
        structure.addExtraParticles(ff)
        system = ff.createSystem(structure.topology, nonbondedMethod=getattr(app, nonbonded),
                                 nonbondedCutoff=cutoff_nm * openmm.unit.nanometer,
                                 constraints=kinds[constraints], rigidWater=rigid_water,
                                 ewaldErrorTolerance=ewald_error_tolerance, **options)
    except Exception as err:
        raise InputError(f"from_openmm_files: OpenMM could not build the system: {err}") \
            from err
    return from_openmm(system, structure.positions, dt, constraints=keep_constraints,
                       topology=structure.topology, skin=skin, direct_split=direct_split,
                       exclusion_correction=exclusion_correction)


__all__ = ["from_openmm", "from_openmm_files", "mts_steps", "OPENMM_COULOMB", "KJ_PER_MOL"]
