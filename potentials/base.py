"""Python-side potential objects: they validate parameters and hand arrays to a compiled kernel.

The split follows HOOMD-blue: Python declares and validates; compiled code computes. A potential
object never runs per event. For each subsystem it produces, once, the arrays of the kernel
convention (:mod:`potentials.kernel`): local term indices, parameter rows and workspaces.
"""

import inspect
import os

import numpy as np

from .errors import InputError
from .registry import SpecKernel
from .kernel import KERNEL_SIGNATURE, as_kernel_arrays

#: The kernel convention as a user reads it in error messages.
SIGNATURE_TEXT = ("@njit(potentials.KERNEL_SIGNATURE, cache=True)\n"
                  "def kernel(x, box, idx, params, iwork, fwork, forces) -> float:\n"
                  "    x: float64[:, ::1] (n, 3) [Å]; box: float64[::1] (3,) [Å]; "
                  "idx: int64[:, ::1] (m, arity);\n"
                  "    params: float64[:, ::1] (rows, p); iwork: int64[::1]; "
                  "fwork: float64[::1];\n"
                  "    forces: float64[:, ::1] (n, 3), add -dV/dx [eV/Å]; "
                  "return the energy V [eV] (a float)")

#: Environment switch: AVIMD_CHECK_KERNELS=1 makes every CustomPotential checked (check=True).
CHECK_ENV = "AVIMD_CHECK_KERNELS"

#: What ASE asks of a calculator (the names of ``ase.calculators.calculator.BaseCalculator``
#: and ``Calculator``'s ``results``, ``atoms`` and ``reset``): a potential answers them through
#: its own :class:`potentials.calculator.PotentialCalculator` (:attr:`Potential.calculator`),
#: so that ``atoms.calc = LennardJones(...)`` works as with any ASE calculator.
CALCULATOR_NAMES = frozenset({
    "calculate", "calculate_properties", "calculation_required", "check_state",
    "export_properties", "get_charges", "get_dipole_moment", "get_forces",
    "get_magnetic_moment", "get_magnetic_moments", "get_potential_energies",
    "get_potential_energy", "get_property", "get_stress", "get_stresses",
    "implemented_properties", "name", "todict", "results", "atoms", "reset"})


class Potential:
    """Base class of every potential.

    Subclasses set :attr:`kernel` (a Numba function compiled for
    :data:`potentials.kernel.KERNEL_SIGNATURE`) and implement :meth:`arrays`.

    A potential is also an ASE calculator of its own energy, forces and stress on all the
    atoms it is given (``atoms.calc = LennardJones(0.0104, 3.4, cutoff=8.5)``; ASE's
    optimizers, cell filters, integrators and ``avimd.AVI`` take it): ASE's calculator
    methods (:data:`CALCULATOR_NAMES`) are those of :attr:`calculator`. A forcing (friction, a
    thermostat) and :class:`potentials.ASECalculator` are not (:attr:`not_a_calculator`).

    Attributes
    ----------
    kernel : numba dispatcher or None
        The compiled kernel; ``None`` for potentials evaluated in Python (ASE calculators).
    translation_invariant : bool
        True when V(x + c) = V(x): linear momentum is then conserved exactly.
    rotation_invariant : bool
        True when V(Rx) = V(x) without periodic boundaries: angular momentum is then conserved.
    """

    kernel = SpecKernel()  # a registered potential's default kernel (potentials.registry)
    #: what an event does: "kick" (a force kernel) or "velocity" (a forcing: friction,
    #: thermostats; :mod:`potentials.forcing`)
    action = "kick"
    translation_invariant = True
    rotation_invariant = True
    #: how the virial (stress) is computed: "kernel" (the registry's virial beside the kernel),
    #: "terms" (each term alone) or None (none: :attr:`no_virial_reason` says why);
    #: :mod:`potentials.virial`
    virial_kind = "kernel"
    no_virial_reason = ""
    #: V(R x, R box) = V(x, box) for a rotation R of the whole system, box included (every
    #: built-in interaction; not an external field): PotentialCalculator may then evaluate
    #: it in the frame where a triclinic cell is lower triangular
    frame_independent = True
    #: why this kind of potential is no ASE calculator ("" where it is one)
    not_a_calculator = ""

    @property
    def calculator(self):
        """This potential alone as an ASE calculator: its own
        :class:`potentials.calculator.PotentialCalculator`, made on first use (a copy or a
        pickle of the potential leaves it behind). ``atoms.calc = potential`` asks it."""
        calc = self.__dict__.get("_calculator")
        if calc is None:
            from .calculator import PotentialCalculator

            calc = self.__dict__["_calculator"] = PotentialCalculator(self)
        return calc

    def __getattr__(self, name):
        # (only for names found nowhere else) ASE's calculator interface, answered by the
        # potential's own calculator
        if name in CALCULATOR_NAMES:
            why = type(self).not_a_calculator
            if why:
                raise AttributeError(f"{type(self).__name__} is not an ASE calculator (it has "
                                     f"no {name}): {why}")
            return getattr(self.calculator, name)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def __dir__(self):
        names = set(super().__dir__())
        return sorted(names if self.not_a_calculator else names | CALCULATOR_NAMES)

    def __getstate__(self):
        state = self.__dict__.copy()
        state.pop("_calculator", None)  # (its atoms and workspaces: made again on use)
        return state

    def default_particles(self, n_atoms):
        """Global particle indices used when the subsystem names none (all atoms)."""
        return np.arange(n_atoms, dtype=np.int64)

    def validate(self, particles, n_atoms, box, where):
        """Raise :class:`avimd.errors.InputError` naming ``where`` if the potential cannot act on
        ``particles`` in a box of lengths ``box`` (0 = non-periodic axis)."""

    def arrays(self, particles, positions, box):
        """Return ``(idx, params, iwork, fwork)`` for the kernel (local term indices)."""
        raise NotImplementedError

    def kernel_for(self, box):
        """The kernel to run in ``box``: :attr:`kernel`, or in a triclinic box (6,) its twin
        (:func:`potentials.registry.triclinic_kernel`)."""
        if len(box) == 6:
            from .registry import triclinic_kernel

            return triclinic_kernel(self)
        return self.kernel

    def kernel_arrays(self, particles, positions, box):
        """:meth:`arrays`, coerced to the kernel signature's dtypes and layouts."""
        return as_kernel_arrays(*self.arrays(particles, positions, box))

    def evaluate(self, positions, box, particles=None):
        """Energy [eV] and (n, 3) forces [eV/Å] on all ``positions``, outside any simulation.

        ``box`` holds the periodic lengths (0 = open axis); ``particles`` defaults to
        :meth:`default_particles`. Used by :class:`potentials.calculator.PotentialCalculator`.
        """
        x = np.ascontiguousarray(positions, dtype=np.float64)
        box = np.ascontiguousarray(box, dtype=np.float64)
        p = self.default_particles(len(x)) if particles is None else \
            np.ascontiguousarray(particles, dtype=np.int64)
        idx, params, iw, fw = self.kernel_arrays(p, x, box)
        energy, fl, _, _ = self.run_kernel(np.ascontiguousarray(x[p]), box, idx, params, iw,
                                           fw)
        forces = np.zeros_like(x)
        forces[p] = fl
        return float(energy), forces

    def run_kernel(self, xl, box, idx, params, iwork, fwork):
        """``(energy, forces, iwork, fwork)``: the kernel on its particles' positions ``xl``
        with these arrays, the workspaces grown (and the call repeated) while it reports an
        overflow; the workspaces returned are the ones last used."""
        kernel = self.kernel_for(box)
        while True:
            fl = np.zeros((len(xl), 3))
            energy = kernel(xl, box, idx, params, iwork, fwork, fl)
            if iwork[0] == 0:
                return energy, fl, iwork, fwork
            iwork, fwork = self.grow(iwork, fwork)

    def evaluate_virial(self, positions, box, particles=None):
        """:meth:`evaluate` with the virial: ``(energy [eV], forces [eV/Å], W [eV])``, W the
        3x3 tensor -dV/d(strain) (:mod:`potentials.virial`; ASE's stress is -W / volume).
        Fresh workspaces, as :meth:`evaluate`."""
        from .virial import evaluate_virial

        return evaluate_virial(self, positions, box, particles)

    def workspace_key(self):
        """An object shared by potentials that read one workspace (a neighbour list split into
        shares), or None for a workspace of its own."""
        return None

    def grow(self, iwork, fwork):
        """Return larger workspaces after the kernel reported :data:`STATUS_OVERFLOW`."""
        raise RuntimeError(f"{type(self).__name__} reported a workspace overflow but cannot grow")

    def parameters(self):
        """The constructor arguments, as plain data (used by checkpoints)."""
        return {}

    def check_workspace(self, iwork, fwork, fresh_iwork, fresh_fwork):
        """Why a stored workspace (a checkpoint's) cannot be trusted against a fresh one of
        this potential, or None. The default asks for the same sizes, a clear status word and
        finite floats; potentials with structured workspaces check more."""
        if len(iwork) != len(fresh_iwork) or len(fwork) != len(fresh_fwork):
            return (f"its workspace sizes ({len(iwork)}, {len(fwork)}) differ from this "
                    f"potential's ({len(fresh_iwork)}, {len(fresh_fwork)})")
        if iwork[0] != 0:
            return f"its status word is {int(iwork[0])}"
        if not np.isfinite(fwork).all():
            return "its float workspace holds non-finite values"
        return None

    def __repr__(self):
        args = ", ".join(f"{k}={_short(v)}" for k, v in self.parameters().items())
        return f"{type(self).__name__}({args})"


def _short(value):
    a = np.asarray(value)
    if a.ndim == 0:
        return repr(value)
    return f"<{a.dtype} array {a.shape}>"


def check_finite(arr, what):
    """Raise naming the first particle whose row of ``arr`` is not finite."""
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        a = bad[0]
        raise InputError(f"particle {a} has a non-finite {what} {arr[a].tolist()}")


def numeric_array(value, name, owner):
    """``value`` as a float64 array, refusing strings, booleans and objects (``k="2.0"`` or
    ``skin=True`` are mistakes, not numbers)."""
    raw = np.asarray(value)
    if raw.dtype.kind not in "iuf":
        raise InputError(f"{owner}: {name} must be a number or an array of numbers, got "
                         f"{value!r}")
    return raw.astype(np.float64)


def number(value, name, owner, minimum=None, positive=False, maximum=None, unit=""):
    """One finite number, strictly typed: ``minimum`` (inclusive), ``positive`` (> 0) and
    ``maximum`` (inclusive) are checked and named in the message."""
    a = numeric_array(value, name, owner)
    if a.ndim != 0:
        raise InputError(f"{owner}: {name} must be one number, got shape {a.shape}")
    v = float(a)
    _check_range(np.array([v]), name, owner, minimum, positive, maximum, unit, scalar=True)
    return v


def _check_range(a, name, owner, minimum, positive, maximum, unit, scalar=False):
    def label(i):
        return name if scalar else f"{name}[{i}]"

    bad = np.flatnonzero(~np.isfinite(a))
    if bad.size:
        raise InputError(f"{owner}: {label(bad[0])} = {a[bad[0]]} is not finite")
    u = f" {unit}" if unit else ""
    if positive:
        bad = np.flatnonzero(a <= 0)
        if bad.size:
            raise InputError(f"{owner}: {label(bad[0])} = {a[bad[0]]:g}{u} must be > 0")
    if minimum is not None:
        bad = np.flatnonzero(a < minimum)
        if bad.size:
            raise InputError(f"{owner}: {label(bad[0])} = {a[bad[0]]:g}{u} must be >= "
                             f"{minimum:g}")
    if maximum is not None:
        bad = np.flatnonzero(a > maximum)
        if bad.size:
            raise InputError(f"{owner}: {label(bad[0])} = {a[bad[0]]:g}{u} must be <= "
                             f"{maximum:g}")


def is_flag(value):
    """True for a real boolean only (the string "false" and the number 1 are not)."""
    return isinstance(value, (bool, np.bool_))


def flag(value, name, owner):
    """A strict boolean (``threads="no"`` or ``overwrite="false"`` is a mistake, not True): the
    one check behind every boolean option, in potentials, writers and configs."""
    if not is_flag(value):
        raise InputError(f"{owner}: {name} must be True or False (a boolean), got {value!r}")
    return bool(value)


def index_array(value, name, owner, columns):
    """An (m, columns) int64 array of atom indices: integers only (floats are not truncated),
    no value that wraps in int64, none negative."""
    a = np.asarray(value)
    if a.size == 0:
        return np.zeros((0, columns), np.int64)
    if a.dtype.kind not in "iu":
        raise InputError(f"{owner}: {name} must be integer atom indices, got {a.dtype} values "
                         f"such as {a.ravel()[0].item()!r}")
    if a.dtype.kind == "u" and a.max() > np.iinfo(np.int64).max:
        raise InputError(f"{owner}: {name} holds {a.max()}, too large for an atom index")
    if a.ndim == 1 and columns > 1 and a.size % columns:
        raise InputError(f"{owner}: {name} has {a.size} indices, not a whole number of "
                         f"{columns}-atom entries")
    a = a.reshape(-1, columns) if a.ndim == 1 else a
    if a.ndim != 2 or a.shape[1] != columns:
        raise InputError(f"{owner}: {name} must have shape (m, {columns}), got {a.shape}")
    a = a.astype(np.int64)
    bad = np.flatnonzero(a.ravel() < 0)
    if bad.size:
        m, c = divmod(int(bad[0]), columns)
        raise InputError(f"{owner}: {name}[{m}] = {a[m].tolist()} has a negative index")
    return np.ascontiguousarray(a)


def per_term(value, n_terms, name, owner, minimum=None, positive=False, maximum=None, unit=""):
    """Broadcast a scalar or per-term parameter to shape (n_terms,), checking it is a finite
    number in range."""
    a = numeric_array(value, name, owner)
    if a.ndim == 0:
        a = np.full(n_terms, float(a))
    elif a.shape != (n_terms,):
        raise InputError(f"{owner}: {name} must be a scalar or have one value per term "
                         f"({n_terms}), got shape {a.shape}")
    _check_range(a, name, owner, minimum, positive, maximum, unit)
    return a


def per_atom_values(owner, charges, **values):
    """Per-atom parameters as a charged potential takes them: ``charges`` (1-D, one per atom
    of the system) and each of ``values`` (a number or one per atom, broadcast), all finite;
    returns ``(charges, {name: array})``."""
    q = np.atleast_1d(numeric_array(charges, "charges", owner))
    if q.ndim != 1:
        raise InputError(f"{owner}: charges must be one number per atom (1-D), got shape "
                         f"{q.shape}")
    n = len(q)
    out = {}
    for key, value in values.items():
        a = numeric_array(value, key, owner)
        if a.ndim > 1 or (a.ndim == 1 and len(a) != n):
            raise InputError(f"{owner}: {key} must be one number or one per atom ({n}, as the "
                             f"charges), got shape {a.shape}")
        out[key] = np.broadcast_to(a, (n,)).copy()
    for key, arr in (("charges", q), *out.items()):
        bad = np.flatnonzero(~np.isfinite(arr))
        if bad.size:
            raise InputError(f"{owner}: {key}[{bad[0]}] = {arr[bad[0]]} is not finite")
    return q, out


def check_charge_count(potential, n_atoms, where):
    """A charged potential's charges must be one per atom of the system."""
    if len(potential.charges) != n_atoms:
        raise InputError(f"{where}: {type(potential).__name__} has {len(potential.charges)} "
                         f"charges for {n_atoms} atoms (give one per atom of the system)")


def to_local(terms, particles):
    """Global atom indices in ``terms`` as positions in ``particles`` (all must be present)."""
    order = np.argsort(particles, kind="stable")
    return order[np.searchsorted(particles[order], terms)].astype(np.int64)


class TermPotential(Potential):
    """A potential that is a sum over explicit terms (bonds, angles, dihedrals) of global atoms.

    Its subsystem acts on the atoms its terms reference (unless the subsystem names a superset).
    """

    arity = 0
    terms_name = "terms"  # the constructor argument holding the terms (for checkpoints)
    virial_kind = "terms"
    #: params row t is term t's (CMAP's rows are patches, which its terms index)
    per_term_params = True

    #: per parameter name: the keyword arguments of :func:`per_term` (its allowed range)
    ranges = {}

    #: parameters that are whole numbers (a torsion's multiplicity): the kernel reads them as
    #: integer columns of ``idx`` after the atoms, not from ``params``
    integer_params = ()

    def __init__(self, terms, **params):
        owner = type(self).__name__
        t = np.asarray(terms)
        if t.size == 0:  # no terms ([] reads as float64): an empty integer table
            t = np.zeros((0, self.arity), np.int64)
        if t.ndim != 2 or t.shape[1] != self.arity:
            raise InputError(f"{owner}: terms must have shape (m, {self.arity}), got {t.shape}")
        if not np.issubdtype(t.dtype, np.integer):
            raise InputError(f"{owner}: term indices must be integers, got dtype {t.dtype}")
        self.terms = index_array(t, self.terms_name, owner, self.arity)
        for row in range(self.arity):
            for other in range(row + 1, self.arity):
                same = np.flatnonzero(self.terms[:, row] == self.terms[:, other])
                if same.size:
                    m = same[0]
                    term = tuple(self.terms[m].tolist())
                    raise InputError(f"{owner}: term {m} {term} is degenerate "
                                     f"(atom {self.terms[m, row]} appears twice)")
        self._params = {k: per_term(v, len(self.terms), k, owner, **self.ranges.get(k, {}))
                        for k, v in params.items()}
        self._atoms = np.unique(self.terms)

    def default_particles(self, n_atoms):
        return self._atoms

    def validate(self, particles, n_atoms, box, where):
        if self.terms.size:
            bad = np.flatnonzero((self.terms < 0) | (self.terms >= n_atoms))
            if bad.size:
                m, c = divmod(bad[0], self.arity)
                term = tuple(self.terms[m].tolist())
                raise InputError(f"{where}: {type(self).__name__} term {m} {term} has atom "
                                 f"index {self.terms[m, c]} out of range for {n_atoms} atoms")
            missing = [] if particles is self._atoms else np.setdiff1d(self._atoms, particles)
            if len(missing):
                raise InputError(f"{where}: {type(self).__name__} terms reference atom "
                                 f"{missing[0]}, which is not among the subsystem's particles")

    def arrays(self, particles, positions, box):
        ints = [k for k in self._params if k in self.integer_params]
        floats = [k for k in self._params if k not in self.integer_params]
        m = len(self.terms)
        local = to_local(self.terms, particles) if m else np.zeros((0, self.arity), np.int64)
        idx = np.column_stack([local] + [np.rint(self._params[k]).astype(np.int64)
                                         for k in ints]) if ints else local
        params = np.column_stack([self._params[k] for k in floats]) if m else \
            np.zeros((0, len(floats)))
        return idx, params, np.zeros(1, np.int64), np.zeros(0)

    def parameters(self):
        return {self.terms_name: self.terms, **self._params}


class CoulombPairs(TermPotential):
    """Listed pairs (i, j) whose first per-term parameter is a charge product qq [e²], handed
    to the kernel as k_e qq (:class:`potentials.LJCoulombPairs`,
    :class:`potentials.EwaldExclusions`); ``coulomb`` is k_e [eV Å / e²], by default
    :data:`potentials.nonbonded.COULOMB`."""

    arity = 2
    terms_name = "pairs"

    def __init__(self, pairs, coulomb=None, **params):
        from .nonbonded import COULOMB

        self.coulomb = COULOMB if coulomb is None else number(coulomb, "coulomb",
                                                              type(self).__name__, positive=True)
        super().__init__(pairs, **params)

    def arrays(self, particles, positions, box):
        idx, params, iwork, fwork = super().arrays(particles, positions, box)
        params = params.copy()
        if len(params):
            params[:, 0] *= self.coulomb
        return idx, params, iwork, fwork

    def parameters(self):
        return {**super().parameters(), "coulomb": self.coulomb}


class CustomPotential(Potential):
    """A potential whose kernel is the user's own Numba function.

    Parameters
    ----------
    kernel : numba dispatcher
        ``@njit`` function following :mod:`potentials.kernel` (it is compiled for
        :data:`~potentials.kernel.KERNEL_SIGNATURE` if it was not already).
    params : array_like, optional
        Parameter rows handed to the kernel as ``params`` (2-D; a 1-D array becomes one row).
    terms : array_like of int, optional
        (m, arity) terms in *global* atom indices; handed to the kernel in local indices. With
        terms, the subsystem acts on the atoms they reference by default.
    iwork_size, fwork_size : int
        Sizes of the integer and float workspaces (``iwork[0]`` is the status word).
    translation_invariant, rotation_invariant : bool
        Declare the symmetries, used by diagnostics to decide what is conserved.
    triclinic : bool
        The kernel handles a triclinic box (the (6,) ``box`` of :mod:`potentials.kernel`,
        separations by :func:`potentials.kernel.image`); without it a triclinic system is
        refused at ``Simulation(...)``.
    check : bool, optional
        Run the kernel with Numba's bounds checking (an index past an array raises IndexError,
        reported as a SimulationError naming the subsystem) and validate its output once when
        the simulation is built (finite energy and forces, forces = -dV/dx by finite
        differences, zero net force if translation invariant, purity). Slower: for developing a
        kernel. Default: the environment variable ``AVIMD_CHECK_KERNELS=1``, else False.

    Examples
    --------
    >>> from numba import njit
    >>> from potentials import KERNEL_SIGNATURE, CustomPotential
    >>> @njit(KERNEL_SIGNATURE, cache=True)
    ... def trap(x, box, idx, params, iwork, fwork, forces):
    ...     k = params[0, 0]
    ...     energy = 0.0
    ...     for i in range(x.shape[0]):
    ...         for d in range(3):
    ...             energy += 0.5 * k * x[i, d] ** 2
    ...             forces[i, d] -= k * x[i, d]
    ...     return energy
    >>> pot = CustomPotential(trap, params=[[0.5]], translation_invariant=False)
    """

    virial_kind = None
    no_virial_reason = ("a user's kernel does not say what its terms are; evaluate the "
                        "virial in the kernel's own terms or leave the stress out")

    def __init__(self, kernel, params=None, terms=None, iwork_size=1, fwork_size=0,
                 translation_invariant=True, rotation_invariant=True, name=None, check=None,
                 triclinic=False):
        if not hasattr(kernel, "py_func"):
            raise InputError(f"CustomPotential: kernel {kernel!r} is not a Numba @njit function; "
                             f"write it as\n{SIGNATURE_TEXT}")
        self.name = name or kernel.__name__
        owner = f"CustomPotential {self.name!r}"
        _compile_for_convention(kernel, owner)
        if check is None:
            check = os.environ.get(CHECK_ENV, "").strip().lower() in ("1", "true", "yes", "on")
        self.check = flag(check, "check", owner)
        self.triclinic = flag(triclinic, "triclinic", owner)
        self.user_kernel = kernel
        self.kernel = _bounds_checked(kernel) if self.check else kernel
        try:
            p = np.zeros((1, 0)) if params is None else np.asarray(params, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError(f"{owner}: params must be a numeric array, got {params!r}") from None
        if p.ndim > 2:
            raise InputError(f"{owner}: params must be 1-D or 2-D, got shape {p.shape}")
        self._params_array = p.reshape(1, -1) if p.ndim <= 1 else p
        if terms is not None:
            t = np.asarray(terms)
            if t.ndim != 2 or (t.size and not np.issubdtype(t.dtype, np.integer)):
                raise InputError(f"{owner}: terms must be a 2-D array of integer atom indices, "
                                 f"got {t.dtype} array of shape {t.shape}")
            self.terms = np.ascontiguousarray(t, dtype=np.int64)
        else:
            self.terms = None
        for value, what in ((iwork_size, "iwork_size"), (fwork_size, "fwork_size")):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 0:
                raise InputError(f"{owner}: {what} must be an integer >= 0, got {value!r}")
        self.iwork_size = max(int(iwork_size), 1)
        self.fwork_size = int(fwork_size)
        self.translation_invariant = bool(translation_invariant)
        self.rotation_invariant = bool(rotation_invariant)
        self.frame_independent = self.rotation_invariant

    def self_check(self, particles, positions, box, where):
        """With ``check=True``: run the kernel once, bounds-checked, on the subsystem's own
        arrays and validate what it returns (a finite energy, finite forces summing to zero
        when translation invariant, forces equal to -dV/dx by central differences, the same
        result on a second call). Raises :class:`InputError` naming ``where``."""
        if not self.check:
            return
        owner = f"{where}: custom kernel {self.name!r} (check=True)"
        idx, params, iw, fw = self.kernel_arrays(particles, positions, box)
        x = np.ascontiguousarray(positions[particles], dtype=np.float64)

        def call(xx):
            f = np.zeros_like(xx)
            try:
                e = self.kernel(xx, box, idx, params, iw.copy(), fw.copy(), f)
            except Exception as err:
                hint = (" (no params were given: params is an empty (1, 0) array)"
                        if params.size == 0 else f" (params has shape {params.shape})")
                raise InputError(f"{owner} failed: {type(err).__name__}: {err}{hint}; idx has "
                                 f"shape {idx.shape}, x and forces {x.shape}, iwork "
                                 f"{iw.shape}, fwork {fw.shape}") from err
            return e, f

        energy, forces = call(x)
        if not np.isfinite(energy):
            raise InputError(f"{owner} returned a non-finite energy {energy!r}")
        bad = np.flatnonzero(~np.isfinite(forces).all(axis=1))
        if bad.size:
            raise InputError(f"{owner} returned a non-finite force on local particle {bad[0]} "
                             f"(global {particles[bad[0]]}): {forces[bad[0]].tolist()}")
        again, forces2 = call(x)
        if again != energy or not np.array_equal(forces, forces2):
            raise InputError(f"{owner} is not a pure function of x: two calls gave energies "
                             f"{energy!r} and {again!r}")
        scale = np.abs(forces).sum() + 1e-300
        if self.translation_invariant and np.abs(forces.sum(axis=0)).max() > 1e-8 * scale:
            raise InputError(f"{owner}: declared translation_invariant but its forces sum to "
                             f"{forces.sum(axis=0).tolist()} eV/Å (pass "
                             "translation_invariant=False if it is not)")
        rng = np.random.default_rng(0)
        for _ in range(min(6, x.size)):
            i, d = int(rng.integers(len(x))), int(rng.integers(3))
            h = 1e-5 * max(1.0, abs(x[i, d]))
            xp, xm = x.copy(), x.copy()
            xp[i, d] += h
            xm[i, d] -= h
            fd = -(call(xp)[0] - call(xm)[0]) / (2 * h)
            tol = 1e-4 * max(abs(fd), abs(forces[i, d])) + 1e-6 * scale / x.size + 1e-9
            if abs(fd - forces[i, d]) > tol:
                raise InputError(f"{owner}: the force on local particle {i}, axis {d}, is "
                                 f"{forces[i, d]:.6g} eV/Å but -dV/dx by central differences "
                                 f"is {fd:.6g}: forces must be -dV/dx (added into forces)")

    def default_particles(self, n_atoms):
        if self.terms is not None:
            return np.unique(self.terms)
        return super().default_particles(n_atoms)

    def validate(self, particles, n_atoms, box, where):
        if len(box) == 6 and not self.triclinic:
            raise InputError(f"{where}: custom potential {self.name!r} in a triclinic box: "
                             "its kernel gets the box as six numbers (potentials.kernel); "
                             "take separations with potentials.kernel.image and pass "
                             "triclinic=True")
        if self.terms is not None and self.terms.size:
            if self.terms.min() < 0 or self.terms.max() >= n_atoms:
                raise InputError(f"{where}: custom potential {self.name!r} has term indices "
                                 f"outside 0..{n_atoms - 1}")
            if np.setdiff1d(self.terms, particles).size:
                raise InputError(f"{where}: custom potential {self.name!r} terms reference atoms "
                                 "outside the subsystem's particles")

    def arrays(self, particles, positions, box):
        if self.terms is not None:
            idx = to_local(self.terms, particles)
        else:
            idx = np.zeros((0, 0), np.int64)
        return idx, self._params_array, np.zeros(self.iwork_size, np.int64), \
            np.zeros(self.fwork_size)

    def parameters(self):
        out = {"params": self._params_array}
        if self.terms is not None:
            out["terms"] = self.terms
        return out


def _compile_for_convention(kernel, owner):
    """Compile ``kernel`` for KERNEL_SIGNATURE, or raise an InputError that shows the
    convention (not a raw Numba typing error later, at Simulation(...))."""
    try:
        n_args = len(inspect.signature(kernel.py_func).parameters)
    except (TypeError, ValueError):
        n_args = 7
    if n_args != 7:
        raise InputError(f"{owner}: the kernel takes {n_args} arguments, the convention has 7; "
                         f"write it as\n{SIGNATURE_TEXT}")
    sig = KERNEL_SIGNATURE
    compiled = [s for s in kernel.nopython_signatures if tuple(s.args) == tuple(sig.args)]
    if not compiled:
        try:
            kernel.compile(sig)
        except Exception as err:
            first = str(err).strip().splitlines()
            detail = " ".join(line.strip() for line in first[:6] if line.strip())
            raise InputError(f"{owner}: the kernel does not compile for the kernel convention "
                             f"({type(err).__name__}: {detail[:600]}); it must read\n"
                             f"{SIGNATURE_TEXT}") from None
        compiled = [s for s in kernel.nopython_signatures if tuple(s.args) == tuple(sig.args)]
    ret = compiled[0].return_type
    if ret != sig.return_type:
        raise InputError(f"{owner}: the kernel returns {ret}, the convention returns the energy "
                         f"as float64 (return energy); it must read\n{SIGNATURE_TEXT}")


_CHECKED = {}


def _bounds_checked(kernel):
    """The same Python function compiled with Numba's bounds checking (an out-of-range index
    raises IndexError instead of reading or writing past an array)."""
    from numba import njit

    key = kernel.py_func
    if key not in _CHECKED:
        _CHECKED[key] = njit(KERNEL_SIGNATURE, boundscheck=True)(kernel.py_func)
    return _CHECKED[key]
