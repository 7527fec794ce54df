"""The built-in potentials, one spec each: where the class lives, which kernels it runs, the
columns of its float parameter rows (``params``) and of its integer rows (``idx``), and whether
the event loop calls its kernel directly. Integers (indices, counts, flags) ride in ``idx``,
never in ``params``.

This table is the one place a built-in potential is registered. From it come
:data:`potentials.REGISTRY` (checkpoints and configs rebuild potentials by class name), each
class's default ``kernel`` (:class:`SpecKernel`), and the kernels ``avimd._loop`` calls
directly instead of through a function pointer (:func:`direct_kernels`: cheap kernels on many
small subsystems, where the pointer costs more than the kernel; benchmarks/README.md, "Design
measurements"). Looking a spec up imports nothing; :func:`direct_kernels` imports only the
modules of the direct ones.
"""

import importlib
from typing import NamedTuple


class Spec(NamedTuple):
    """What the loop and the checkpoints need to know about one built-in potential."""

    module: str  #: the submodule of ``potentials`` defining the class and its kernels
    kernels: tuple  #: kernel names in that module, the default first (variants: threads...)
    columns: tuple  #: the columns of a float parameter row, in order
    rows: str = "one"  #: "one" row in all, "per term", or "header + per particle"
    integers: tuple = ()  #: the columns of an integer row (idx), in order
    integer_rows: str = "per term"  #: "per term", "one" (settings) or a layout
    direct: bool = False  #: the event loop calls the default kernel directly
    #: the compiled virial beside each kernel, in the order of ``kernels`` (list potentials;
    #: term potentials share one generic loop: :mod:`potentials.virial`)
    virials: tuple = ()
    #: the triclinic twin of each kernel, in the order of ``kernels`` (compiled on first use;
    #: empty: the kernels take either kind of box themselves)
    triclinic: tuple = ()
    #: the triclinic twin of each virial, in the order of ``virials`` (empty: the virials take
    #: either kind of box themselves)
    triclinic_virials: tuple = ()


_PAIR = ("cutoff", "skin", "p1", "p2", "p3", "energy at the cutoff")
_PAIR_INTEGERS = ("thread blocks", "share", "shares")
_NONBONDED = ("header: cutoff, skin, alpha, k_e, scale14_lj, scale14_coulomb, r_in, r_out, "
              "r_in2, r_out2", "per particle: q, sqrt(eps), sigma / 2")
_NONBONDED_INTEGERS = ("header: part, groups m", "with groups, per particle: centre, next in "
                       "group; per group: centre, -1", "per 1-4 pair: i, j")
_LJ_COULOMB = ("header: cutoff, skin, alpha, k_e, k_rf, c_rf, switch, constant energy, r_in, "
               "r_out",
               "per particle: q, sqrt(eps), sigma / 2",
               "method ewald: the erfc and exp(-x^2) tables, a piece a row")
_NONBONDED_LAYOUT = "header, (per particle, per group,) per 1-4 pair"
_NONBONDED_TRICLINIC = ("nonbonded_kernel_triclinic", "nonbonded_groups_kernel_triclinic")
_NONBONDED_TRICLINIC_VIRIALS = ("nonbonded_virial_triclinic", "nonbonded_groups_virial_triclinic")

SPECS = {
    "HarmonicBond": Spec("bonded", ("harmonic_bond_kernel",), ("k", "r0"), "per term",
                         ("i", "j"), direct=True,
                         triclinic=("harmonic_bond_kernel_triclinic",)),
    "HarmonicAngle": Spec("bonded", ("harmonic_angle_kernel",), ("k", "theta0"), "per term",
                          ("i", "j", "k"), direct=True,
                          triclinic=("harmonic_angle_kernel_triclinic",)),
    "QuarticBond": Spec("bonded", ("quartic_bond_kernel",), ("k", "r0"), "per term", ("i", "j")),
    "FlatBottomBond": Spec("bonded", ("flat_bottom_bond_kernel",), ("k", "r0"), "per term",
                           ("i", "j")),
    "CosineAngle": Spec("bonded", ("cosine_angle_kernel",), ("k", "cos theta0"), "per term",
                        ("i", "j", "k")),
    "Dihedral": Spec("bonded", ("periodic_torsion_kernel",), ("k", "phi0"), "per term",
                     ("i", "j", "k", "l", "n"),
                     triclinic=("periodic_torsion_kernel_triclinic",)),
    "RBTorsion": Spec("bonded", ("rb_torsion_kernel",), ("c0", "c1", "c2", "c3", "c4", "c5"),
                      "per term", ("i", "j", "k", "l")),
    "HarmonicImproper": Spec("bonded", ("harmonic_improper_kernel",), ("k", "phi0", "wrap_at"),
                             "per term", ("i", "j", "k", "l")),
    "CMAPTorsion": Spec("bonded", ("cmap_kernel",), tuple(f"c{p}{q} (u^{p} v^{q})" for p in
                                                          range(4) for q in range(4)),
                        "per patch", ("a1", "a2", "a3", "a4", "b1", "b2", "b3", "b4",
                                      "map size", "first patch row")),
    # one kernel per method (cutoff, ewald, nocutoff): a run compiles only its own
    "LJCoulomb": Spec("lj_coulomb", ("lj_coulomb_kernel", "lj_coulomb_ewald_kernel",
                                     "lj_coulomb_nocutoff_kernel"), _LJ_COULOMB,
                      "header + per particle", ("method", "part"), "one",
                      virials=("lj_coulomb_virial", "lj_coulomb_ewald_virial",
                               "lj_coulomb_nocutoff_virial"),
                      triclinic_virials=("lj_coulomb_virial_triclinic",
                                         "lj_coulomb_ewald_virial_triclinic",
                                         "lj_coulomb_nocutoff_virial"),
                      triclinic=("lj_coulomb_kernel_triclinic",
                                 "lj_coulomb_ewald_kernel_triclinic",
                                 "lj_coulomb_nocutoff_kernel")),
    "TabulatedLJ": Spec("lj_coulomb", ("tabulated_lj_kernel", "tabulated_lj_nocutoff_kernel"),
                        ("header: cutoff, skin, switch, constant energy",
                         "per type pair a T + b: A, B"),
                        "header + per type pair", ("header: T", "per particle: type"),
                        "header + per particle",
                        virials=("tabulated_lj_virial", "tabulated_lj_nocutoff_virial"),
                        triclinic=("tabulated_lj_kernel_triclinic",
                                   "tabulated_lj_nocutoff_kernel"),
                        triclinic_virials=("tabulated_lj_virial_triclinic",
                                           "tabulated_lj_nocutoff_virial")),
    "LJCoulombPairs": Spec("lj_coulomb", ("lj_coulomb_pairs_kernel",),
                           ("k_e qq", "sigma", "epsilon"), "per term", ("i", "j")),
    "EwaldExclusions": Spec("ewald", ("ewald_exclusions_kernel",), ("k_e qq", "alpha"),
                            "per term", ("i", "j")),
    "LennardJones": Spec("pair", ("lj_kernel", "lj_kernel_threads", "lj_mdf_kernel",
                                  "lj_mdf_kernel_threads"), _PAIR, "one", _PAIR_INTEGERS, "one",
                         virials=("lj_virial", "lj_virial", "lj_mdf_virial", "lj_mdf_virial"),
                         triclinic_virials=("lj_virial_triclinic", "lj_virial_triclinic",
                                            "lj_mdf_virial_triclinic",
                                            "lj_mdf_virial_triclinic"),
                         triclinic=("lj_kernel_triclinic", "lj_kernel_triclinic",
                                    "lj_mdf_kernel_triclinic", "lj_mdf_kernel_triclinic")),
    "Morse": Spec("pair", ("morse_kernel", "morse_kernel_threads"), _PAIR, "one", _PAIR_INTEGERS,
                  "one", virials=("morse_virial", "morse_virial"),
                  triclinic_virials=("morse_virial_triclinic", "morse_virial_triclinic"),
                  triclinic=("morse_kernel_triclinic", "morse_kernel_triclinic")),
    "NonBonded": Spec("nonbonded", ("nonbonded_kernel", "nonbonded_groups_kernel"), _NONBONDED,
                      "header + per particle", _NONBONDED_INTEGERS, _NONBONDED_LAYOUT,
                      virials=("nonbonded_virial", "nonbonded_groups_virial"),
                      triclinic=_NONBONDED_TRICLINIC,
                      triclinic_virials=_NONBONDED_TRICLINIC_VIRIALS),
    "DSFCoulomb": Spec("nonbonded", ("nonbonded_kernel", "nonbonded_groups_kernel"), _NONBONDED,
                       "header + per particle", _NONBONDED_INTEGERS, _NONBONDED_LAYOUT,
                       virials=("nonbonded_virial", "nonbonded_groups_virial"),
                       triclinic=_NONBONDED_TRICLINIC,
                       triclinic_virials=_NONBONDED_TRICLINIC_VIRIALS),
    "UniformField": Spec("field", ("uniform_field_kernel",), ("fx", "fy", "fz"),
                         "one or per particle"),
    "PositionRestraint": Spec("field", ("position_restraint_kernel",),
                              ("k", "x0", "y0", "z0", "r0"), "per term", ("i",)),
    "PlaneWall": Spec("field", ("plane_wall_kernel",), ("k", "nx", "ny", "nz", "c"), "per term",
                      ("i",)),
    "GeneralizedBorn": Spec("implicit_solvent", ("generalized_born_kernel",
                                                 "generalized_born_kernel_threads"),
                            ("header: cutoff, k_e, 1/eps_solute, 1/eps_solvent, kappa, offset, "
                             "4 pi surface energy, probe radius, neck scale, neck cutoff",
                             "per particle: q, offset radius, scaled offset radius, alpha, "
                             "beta, gamma, radius", "per neck type pair: m0, d0"),
                            "header + per particle + per type pair",
                            ("header: model, inside, neck types T, thread blocks",
                             "per particle: neck type"),
                            "header + per particle",
                            virials=("generalized_born_virial", "generalized_born_virial")),
    "LinearDamping": Spec("forcing", ("damping_kernel",), ("friction",)),
    "OrnsteinUhlenbeck": Spec("forcing", ("ornstein_uhlenbeck_kernel",), ("friction", "kT")),
    "StochasticRescaling": Spec("forcing", ("stochastic_rescaling_kernel",),
                                ("tau", "kT", "degrees of freedom")),
    "NoseHooverChain": Spec("forcing", ("nose_hoover_chain_kernel",),
                            ("tau", "kT", "degrees of freedom"), integers=("chain", "loops"),
                            integer_rows="one"),
    "PairwiseOrnsteinUhlenbeck": Spec("forcing", ("pairwise_ou_kernel",),
                                      ("cutoff", "skin", "friction", "kT")),
}

#: How many kernels the event loop can call directly (its code paths 1..2). Each is compiled
#: into the loop whether a run uses it or not: the torsions' (2.3 s of compilation on a cold
#: cache, against 12-18 ns an event saved) went through a pointer from 2026-12-23 on.
DIRECT_SLOTS = 2


def kernel(name, which=0):
    """Kernel ``which`` (an index into the spec's kernels, or a kernel name) of potential
    ``name``."""
    spec = SPECS[name]
    fn = spec.kernels[which] if isinstance(which, int) else which
    if fn not in spec.kernels:
        raise KeyError(f"{name} has no kernel {fn!r}; its kernels are {spec.kernels}")
    return getattr(importlib.import_module(f"potentials.{spec.module}"), fn)


def potential_class(name):
    """The class of the registered potential ``name``."""
    return getattr(importlib.import_module(f"potentials.{SPECS[name].module}"), name)


def registry():
    """``{name: class}`` of every registered potential (imports their modules)."""
    return {name: potential_class(name) for name in SPECS}


#: Built-in potentials evaluated in Python (no kernel, so no spec above and not in REGISTRY),
#: which a checkpoint rebuilds from their ``parameters()`` all the same: {class name: submodule}
PYTHON_POTENTIALS = {"EwaldSum": "ewald"}

#: Built-in wrappers of another potential (its class and parameters ride in theirs), which a
#: checkpoint rebuilds as well: {class name: submodule}
WRAPPERS = {"VirtualSites": "virtual_sites"}


def rebuildable(name):
    """The class a checkpoint rebuilds a potential called ``name`` with (registered, in
    :data:`PYTHON_POTENTIALS` or in :data:`WRAPPERS`), or None."""
    if name in SPECS:
        return potential_class(name)
    for table in (PYTHON_POTENTIALS, WRAPPERS):
        if name in table:
            return getattr(importlib.import_module(f"potentials.{table[name]}"), name)
    return None


def direct_kernels():
    """The kernels the event loop calls directly, in its code order (code i + 1 is entry i);
    unused slots hold ``potentials.kernel.null_kernel``."""
    from .kernel import null_kernel

    chosen = [kernel(name) for name, spec in SPECS.items() if spec.direct]
    if len(chosen) > DIRECT_SLOTS:
        raise RuntimeError(f"{len(chosen)} kernels are marked direct; the loop has "
                           f"{DIRECT_SLOTS} direct slots")
    return tuple(chosen + [null_kernel] * (DIRECT_SLOTS - len(chosen)))


def triclinic_kernel(potential):
    """The kernel ``potential`` runs in a triclinic box: its registered kernel's triclinic
    twin (compiled for the kernel signature on first use, then cached), or its own kernel
    where it has no twin (kernels that take either kind of box, a user's kernel)."""
    from .kernel import KERNEL_SIGNATURE

    for base in type(potential).__mro__:
        spec = SPECS.get(base.__name__)
        if spec is None or base.__module__ != f"potentials.{spec.module}" or not spec.triclinic:
            continue
        module = importlib.import_module(base.__module__)
        for name, twin in zip(spec.kernels, spec.triclinic):
            if getattr(module, name) is potential.kernel:
                fn = getattr(module, twin)
                if not any(tuple(s.args) == tuple(KERNEL_SIGNATURE.args)
                           for s in fn.nopython_signatures):
                    fn.compile(KERNEL_SIGNATURE)
                return fn
    return potential.kernel


class SpecKernel:
    """The class attribute ``kernel`` of a registered potential: its spec's default kernel
    (an instance may choose a variant by assigning ``self.kernel``)."""

    def __get__(self, obj, cls):
        for base in cls.__mro__:  # a user's subclass of a built-in inherits its kernel
            spec = SPECS.get(base.__name__)
            if spec is not None and base.__module__ == f"potentials.{spec.module}":
                return kernel(base.__name__)
        return None
