"""``avimd run CONFIG``: a TOML description of a run, validated whole before anything starts.

Example (every key is listed in :data:`SCHEMA`)::

    [system]
    builder = "water_box"                 # or structure = "water.pdb" (ase.io or MDAnalysis)
    options = { n_molecules = 64, seed = 0 }
    # repeat = [2, 2, 2]                  # copies along the cell vectors (LAMMPS replicate)
    # a LAMMPS data file (.data, .lmp, or format = "lammps-data"): types = { 1 = "O", 2 = "H" }
    # names its numeric types where its Masses do not (topology = the same file: its bonds)
    # or an OpenMM force field (avimd.forcefield): its forces become the subsystems
    # openmm = { pdb = "protein.pdb", forcefield = ["amber14-all.xml", "amber14/tip3pfb.xml"],
    #            nonbonded = "PME", cutoff_nm = 0.9, switch_nm = 0.8 (optional: the LJ
    #            switch, createSystem's switchDistance), constraints = "HBonds",
    #            rigid_water = true, direct_split = [5.0, 7.0],  # [Å]: .direct.near/.far
    #            exclusion_correction = "reciprocal",  # PME's erf share (default "direct")
    #            kappa_per_nm = 0.93,  # implicit solvent's salt screening (implicit/*.xml)
    #            dt_fs = { NonbondedForce = 2.0,
    #            "NonbondedForce.reciprocal" = 4.0, HarmonicAngleForce = 1.0, ... } }

    [velocities]
    temperature_K = 300.0
    seed = 1
    zero_momentum = true

    [water]                               # the bonds / angles / non-bonded split
    dt_fs = { bonds = 0.25, angles = 0.5, nonbonded = 1.0 }
    cutoff = 6.0
    # split = [4.0, 5.5]                  # near/far non-bonded: dt_fs names near and far
    #                                     # ([r_in, r_out, r_in2, r_out2]: near, mid and far)
    # near_skin = 0.5                     # the near list's skin [Å] (default: skin)
    # split_by = "molecule"               # switch on O-O distances (default "atom")

    [[subsystems]]                        # any other potential, on its own step
    potential = "UniformField"
    dt_fs = 2.0                           # or "auto" (avimd.auto_steps), here and in [water]
    select = { element = "O" }            # or "all", { range = [0, 30] }, { mdanalysis = "..." }
    parameters = { force = [0.0, 0.0, -0.001] }

    [[constraints]]                       # optional: constrained bonds or rigid bodies
    bonds = "hydrogen"                    # every topology bond to H (or pairs = [[i, j], ...],
    tol = 1e-10                           #   lengths = [...]); or rigid = "molecules" (or
                                          #   groups = [[...]]) with rotation = "no_squish"
                                          # ([water] model = "spc/e" / "tip3p" brings its own)
                                          # or freeze = { mdanalysis = "prop z < 4" } (any
                                          # selection: ASE's FixAtoms), or confine = {...}
                                          # with plane_normal = [0, 0, 1] or line = [1, 0, 0]
                                          # (avimd.LinearConstraints: FixedPlane, FixedLine)

    [thermostat]                          # optional: Langevin on its own step and phase
    kind = "langevin"                     # or "pairwise_langevin" (conserves momentum;
    temperature_K = 300.0                 #   needs cutoff = ... [Å]), "bussi" (velocity
    friction_per_ps = 1.0                 #   rescaling: tau_ps = 0.1 instead of friction)
                                          #   or "nose_hoover" (tau_ps; chain = 3, loops = 1)
    dt_fs = 2.0
    # phase = 0.5                         # events at (j + phase) dt (0.5: BAOAB with a
    # seed = 0                            #   force on the same step)

    [run]
    duration_ps = 1.0
    sync_fs = 5.0                         # sampling interval (the run is a whole number of them)
    # max_displacement = 5.0              # [Å] a drift longer than this in one event stops
    # runaway_factor = 1e4                # the run; so does kinetic energy growing this much
    #                                     # (false switches either off)
    # device = "cpu"                      # or "cuda": the state and events on a GPU
    #                                     #   (avimd.device; not every potential has a kernel)

    [output]
    traj = "run.traj"
    h5md = "run.h5md"
    interval_fs = 50.0
    checkpoint = "run.npz"
    checkpoint_interval_fs = 500.0
    overwrite = true

A ``[[subsystems]]`` entry may also be a forcing: ``potential = "langevin"`` (parameters
``temperature_K``, ``friction_per_ps``, ``seed``), ``"damping"`` (``friction_per_ps``),
``"pairwise_langevin"`` (also ``cutoff``, ``skin``), ``"bussi"`` (``temperature_K``,
``tau_ps``, ``seed``) or ``"nose_hoover"`` (``temperature_K``, ``tau_ps``, ``chain``,
``loops``); any entry takes ``phase`` (default 0, 0.5 for the thermostats).

Parameters may name topology data instead of giving arrays: ``"bonds"``, ``"angles"``,
``"dihedrals"``, ``"exclusions"`` (1-2 and 1-3 pairs), ``"pairs14"``, and ``"charges"`` (the
atoms' charges).
"""

import math
import sys
import time as wallclock
import tomllib
from pathlib import Path

import numpy as np

from .errors import InputError
from .io.paths import check_distinct, check_format_name
from .system import refuse_frame_dependent, standard_frame_rotation, turned
from .units import BAR, FS, PS, whole_multiple

#: Structure files read as LAMMPS data files (ase.io's "lammps-data") by their suffix.
LAMMPS_DATA_SUFFIXES = (".data", ".lmp", ".lammps")

SCHEMA = {
    "system": {"builder", "options", "structure", "topology", "guess_bonds", "format", "types",
               "openmm", "repeat"},
    "velocities": {"temperature_K", "seed", "zero_momentum", "zero_rotation"},
    "water": {"dt_fs", "cutoff", "alpha", "model", "skin", "split", "near_skin",
              "split_by"},
    "subsystems": {"name", "potential", "dt_fs", "select", "parameters", "phase"},
    "constraints": {"bonds", "pairs", "lengths", "tol", "rigid", "groups", "rotation",
                    "freeze", "confine", "plane_normal", "line"},
    "thermostat": {"kind", "temperature_K", "friction_per_ps", "tau_ps", "dt_fs", "seed",
                   "phase", "cutoff", "skin", "select", "name", "chain", "loops"},
    "run": {"duration_ps", "sync_fs", "max_displacement", "runaway_factor", "device"},
    "output": {"traj", "h5md", "interval_fs", "checkpoint", "checkpoint_interval_fs",
               "overwrite"},
    "compare": {"duration_ps", "sample_fs", "plans", "scan", "search"},
}
TOPOLOGY_WORDS = ("bonds", "angles", "dihedrals", "exclusions", "pairs14")
#: Forcing subsystems by their config name, with the parameters each takes (friction in 1/ps,
#: as OpenMM's LangevinMiddleIntegrator; temperatures in K; cutoff and skin in Å).
FORCINGS = {"langevin": ("Langevin", {"temperature_K", "friction_per_ps", "seed"}),
            "damping": ("Damping", {"friction_per_ps"}),
            "pairwise_langevin": ("PairwiseLangevin", {"temperature_K", "friction_per_ps",
                                                       "cutoff", "skin", "seed"}),
            "bussi": ("Bussi", {"temperature_K", "tau_ps", "seed"}),
            "nose_hoover": ("NoseHoover", {"temperature_K", "tau_ps", "chain", "loops"})}


class ConfigError(InputError):
    """A bad configuration: names the key, the value and what was expected."""


class Config:
    """A parsed, validated configuration ready to :meth:`build` and :meth:`run`."""

    def __init__(self, data, source="<config>", base=Path(".")):
        self.source = source
        self.base = Path(base)
        self.data = data
        self._openmm_subsystems = []  # made by build_atoms from [system] openmm
        self._check_keys()

    @classmethod
    def from_file(cls, path):
        path = Path(path)
        if not path.is_file():
            raise ConfigError(f"config {str(path)!r} does not exist")
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except UnicodeDecodeError as err:
            raise ConfigError(f"config {str(path)!r} is not a text (UTF-8 TOML) file: "
                              f"{err}") from None
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"config {str(path)!r} is not valid TOML: {err}") from err
        return cls(data, str(path), path.parent)

    @classmethod
    def from_string(cls, text, source="<embedded>", base="."):
        """From TOML text; relative file paths are taken from ``base``."""
        return cls(tomllib.loads(text), source, Path(base))

    # ------------------------------------------------------------- checking
    def error(self, key, value, expected):
        return ConfigError(f"config {self.source}: {key} = {value!r}: expected {expected}")

    def _check_keys(self):
        unknown = set(self.data) - set(SCHEMA)
        if unknown:
            k = sorted(unknown)[0]
            raise ConfigError(f"config {self.source}: unknown section [{k}]; known sections: "
                              f"{', '.join(SCHEMA)}")
        for section, allowed in SCHEMA.items():
            arrays = ("subsystems", "constraints")
            entries = self.data.get(section, [] if section in arrays else {})
            if section in arrays:
                if not isinstance(entries, list):
                    raise self.error(section, entries, f"an array of tables ([[{section}]])")
                tables = [(f"{section}[{i}]", e) for i, e in enumerate(entries)]
            else:
                tables = [(section, entries)]
            for label, table in tables:
                if not isinstance(table, dict):
                    raise self.error(label, table, "a table")
                bad = set(table) - allowed
                if bad:
                    k = sorted(bad)[0]
                    raise ConfigError(f"config {self.source}: unknown key {label}.{k}; allowed: "
                                      f"{', '.join(sorted(allowed))}")
        if "system" not in self.data:
            raise ConfigError(f"config {self.source}: missing section [system]")
        if not self.data.get("subsystems") and "water" not in self.data and \
                "openmm" not in self.data.get("system", {}):
            raise ConfigError(f"config {self.source}: no subsystems: add [[subsystems]] tables "
                              "or a [water] section")

    def keys_of(self, label, table, allowed, required=()):
        """Refuse a key of ``table`` (the config's ``label``) not in ``allowed``, and a missing
        one of ``required``."""
        bad = sorted(set(table) - set(allowed))
        if bad:
            raise ConfigError(f"config {self.source}: unknown key {label}.{bad[0]}; "
                              f"allowed: {', '.join(sorted(allowed))}")
        for key in required:
            if key not in table:
                raise ConfigError(f"config {self.source}: missing key {label}.{key}")

    def number(self, key, value, positive=True, allow_zero=False):
        if isinstance(value, bool) or not isinstance(value, (int, float)) or \
                not math.isfinite(value):
            raise self.error(key, value, "a finite number")
        if positive and (value < 0 or (value == 0 and not allow_zero)):
            raise self.error(key, value, "a number > 0" if not allow_zero else "a number >= 0")
        return float(value)

    def path(self, key, value, must_exist=True):
        if not isinstance(value, str):
            raise self.error(key, value, "a file path (string)")
        p = Path(value) if Path(value).is_absolute() else self.base / value
        if must_exist and not p.is_file():
            raise self.error(key, value, f"an existing file (no such file {str(p)!r})")
        return p

    # ------------------------------------------------------------- building
    def build_atoms(self):
        """``(atoms, topology or None, universe or None)`` from [system]."""
        from .build import bead_spring_melt, polymer_cluster, water_box
        from .topology import Topology

        builders = {"water_box": water_box, "polymer_cluster": polymer_cluster,
                    "bead_spring_melt": bead_spring_melt}
        sys_ = self.data["system"]
        universe = None
        self._openmm_subsystems = []
        self._build_notes = []  # what building did that a run reports (prepare's notes)
        given = [k for k in ("builder", "structure", "openmm") if k in sys_]
        if len(given) > 1:
            raise ConfigError(f"config {self.source}: [system] takes one of builder, structure "
                              f"and openmm, not {' and '.join(given)}")
        if "openmm" in sys_:
            if "repeat" in sys_:
                raise self.error("system.repeat", sys_["repeat"], "no repeat with openmm (the "
                                 "system is built from its pdb: OpenMM's Modeller can add "
                                 "solvent or copies to it)")
            atoms, self._openmm_subsystems = self._openmm(sys_["openmm"])
            return atoms, None, None
        if "builder" in sys_:
            name = sys_["builder"]
            if name not in builders:
                raise self.error("system.builder", name, f"one of {sorted(builders)}")
            options = sys_.get("options", {})
            if not isinstance(options, dict):
                raise self.error("system.options", options, "a table of builder arguments")
            try:
                result = builders[name](**options)
            except TypeError as err:
                raise ConfigError(f"config {self.source}: system.options {options!r} do not fit "
                                  f"the {name} builder: {err}") from err
            atoms = result[0] if isinstance(result, tuple) else result
        elif "structure" in sys_:
            structure = self.path("system.structure", sys_["structure"])
            topology_file = sys_.get("topology")
            if topology_file is not None or sys_.get("guess_bonds"):
                atoms, universe = self._read_mdanalysis(structure, topology_file)
            else:
                import ase.io

                fmt = sys_.get("format")
                lammps = fmt == "lammps-data" or (
                    fmt is None and Path(structure).suffix.lower() in LAMMPS_DATA_SUFFIXES)
                if "types" in sys_ and not lammps:
                    raise self.error("system.types", sys_["types"],
                                     "no types table: it maps the numeric atom types of a "
                                     "LAMMPS data file (or of a file read with topology = "
                                     "...); this structure is read by ase.io, with its elements")
                try:
                    atoms = ase.io.read(structure, format="lammps-data" if lammps else fmt)
                except Exception as err:
                    hint = "" if fmt is not None else \
                        "; name its format with [system] format = \"...\" (ase.io's names)"
                    raise self.error("system.structure", sys_["structure"],
                                     f"a structure ase.io.read can read ({type(err).__name__}"
                                     f"{': ' + str(err) if str(err) else ''}{hint})") from err
                if lammps:
                    self._lammps_elements(atoms)
        else:
            raise ConfigError(f"config {self.source}: [system] needs builder or structure")
        if "repeat" in sys_:
            atoms, universe = self._repeated(sys_["repeat"], atoms, universe)
        # a triclinic cell in another orientation runs in its standard form (a along x, b in
        # the xy plane: what the kernels take); the outputs are in that frame (prepare says so)
        self._turned = standard_frame_rotation(atoms.cell.array, atoms.pbc,
                                               f"config {self.source}: [system]")
        if self._turned is not None:
            atoms = turned(atoms, self._turned)
        topology = None
        if universe is not None:
            try:
                topology = Topology.from_universe(universe,
                                                  guess_bonds=bool(sys_.get("guess_bonds")))
            except InputError:
                topology = None  # no bonds in the file: [water] builds its own, and a
                # parameter naming topology data says the system has no bonds
        elif "bonds" in atoms.info:
            topology = Topology.from_atoms(atoms)
        return atoms, topology, universe

    #: The keys of [system] openmm = {...} (avimd.forcefield.from_openmm_files).
    OPENMM_KEYS = {"pdb", "forcefield", "nonbonded", "cutoff_nm", "switch_nm", "constraints",
                   "rigid_water", "ewald_error_tolerance", "dt_fs", "skin", "direct_split",
                   "exclusion_correction", "kappa_per_nm"}

    def _openmm(self, table):
        """``[system] openmm = { pdb = ..., forcefield = [...], nonbonded = "PME", cutoff_nm =
        0.9, dt_fs = 1.0 or { part = step } }``: the system and its subsystems through
        :func:`avimd.forcefield.from_openmm_files` (force-field files are OpenMM's own names
        or paths from the config's folder)."""
        from .forcefield import EXCLUSION_CORRECTIONS, from_openmm_files

        if not isinstance(table, dict):
            raise self.error("system.openmm", table, "a table { pdb = ..., forcefield = [...] }")
        self.keys_of("system.openmm", table, self.OPENMM_KEYS, ("pdb", "forcefield", "dt_fs"))
        pdb = self.path("system.openmm.pdb", table["pdb"])
        xmls = table["forcefield"]
        if not isinstance(xmls, list) or not xmls or not all(isinstance(x, str) for x in xmls):
            raise self.error("system.openmm.forcefield", xmls,
                             'a list of force-field files, e.g. ["amber14-all.xml", '
                             '"amber14/tip3pfb.xml"]')
        xmls = [str(self.base / x) if (self.base / x).is_file() else x for x in xmls]
        dt = table["dt_fs"]
        if isinstance(dt, dict):
            steps = {k: self.number(f"system.openmm.dt_fs.{k}", v) * FS for k, v in dt.items()}
        else:
            steps = self.number("system.openmm.dt_fs", dt) * FS
        kwargs = {}
        for key in ("nonbonded", "constraints"):
            if key in table:
                kwargs[key] = table[key]
        for key in ("cutoff_nm", "switch_nm", "ewald_error_tolerance", "skin", "kappa_per_nm"):
            if key in table:
                kwargs[key] = self.number(f"system.openmm.{key}", table[key])
        if "direct_split" in table:
            split = table["direct_split"]
            if not (isinstance(split, list) and len(split) == 2):
                raise self.error("system.openmm.direct_split", split, "[r_in, r_out] in Å")
            kwargs["direct_split"] = tuple(self.number(f"system.openmm.direct_split[{i}]", v)
                                           for i, v in enumerate(split))
        if "rigid_water" in table:
            kwargs["rigid_water"] = self.flag("system.openmm.rigid_water", table["rigid_water"])
        if "exclusion_correction" in table:
            where = table["exclusion_correction"]
            if where not in EXCLUSION_CORRECTIONS:
                raise self.error("system.openmm.exclusion_correction", where,
                                 '"direct" (NonbondedForce.direct.exclusions, OpenMM\'s split) '
                                 'or "reciprocal"')
            kwargs["exclusion_correction"] = where
        try:
            return from_openmm_files(pdb, xmls, steps, **kwargs)
        except ConfigError:
            raise
        except InputError as err:
            raise ConfigError(f"config {self.source}: system.openmm: {err}") from err

    def _repeated(self, rep, atoms, universe):
        """[system] repeat = [nx, ny, nz] (or n): the system copied along its cell vectors, as
        LAMMPS's ``replicate`` (:func:`avimd.build.repeated`: bonds, angles and molecule tags
        with it); a structure read by MDAnalysis gets its universe copied the same way, each
        copy's residues numbered after the previous copy's (``resid`` selections name one
        copy)."""
        from .build import repeat_counts, repeated

        try:
            counts = repeat_counts(rep, atoms.cell.array)
        except ValueError as err:
            raise self.error("system.repeat", rep, str(err)) from None
        out = repeated(atoms, counts)
        if universe is not None:
            import MDAnalysis as mda

            copies = int(np.prod(counts))
            merged = mda.Merge(*(universe.atoms for _ in range(copies)))
            merged.atoms.positions = out.positions
            merged.dimensions = out.cell.cellpar()
            if hasattr(universe.residues, "resids") and len(universe.residues):
                resids = universe.residues.resids
                merged.residues.resids = (resids[None, :] + int(resids.max()) *
                                          np.arange(copies)[:, None]).ravel()
            universe = merged
        lengths = ", ".join(f"{v:.6g}" for v in out.cell.lengths())
        self._build_notes.append(f"[system] repeat {list(counts)}: {len(out)} atoms, "
                                 f"{len(atoms)} in each of {int(np.prod(counts))} copies; cell "
                                 f"lengths {lengths} Å")
        return out, universe

    def _read_mdanalysis(self, structure, topology_file):
        import MDAnalysis as mda
        from ase import Atoms

        args = [str(self.path("system.topology", topology_file))] if topology_file else []
        try:
            u = mda.Universe(*args, str(structure))
        except Exception as err:
            raise self.error("system.structure", str(structure),
                             f"a file MDAnalysis can read ({err})") from err
        symbols = self._symbols(u)
        dims = u.dimensions
        atoms = Atoms(symbols, positions=u.atoms.positions,
                      cell=dims[:3] if dims is not None else None, pbc=dims is not None)
        if hasattr(u.atoms, "masses") and (u.atoms.masses > 0).all():
            atoms.set_masses(u.atoms.masses)  # the file's own (a LAMMPS data file's Masses)
        if hasattr(u.atoms, "charges"):
            atoms.set_initial_charges(u.atoms.charges)
        return atoms, u

    def _symbols(self, u):
        """Element symbols of a universe's atoms: its elements, else each atom type through
        [system] types = { 1 = "O", ... }, else the type itself when it is an element, else
        the element whose mass the type's mass is (LAMMPS data files have numeric types)."""
        from ase.data import chemical_symbols

        table = self._types_table()
        if hasattr(u.atoms, "elements") and not table:
            elements = [str(e).capitalize() for e in u.atoms.elements]
            if all(e in chemical_symbols[1:] for e in elements):
                return elements
        types = [str(t) for t in u.atoms.types]
        masses = u.atoms.masses if hasattr(u.atoms, "masses") else None
        return self._elements_of_types(types, table, masses)

    def _types_table(self):
        """[system] types = { 1 = "O", ... }, checked."""
        from ase.data import chemical_symbols

        table = self.data["system"].get("types", {})
        if not isinstance(table, dict) or not all(v in chemical_symbols[1:]
                                                  for v in table.values()):
            raise self.error("system.types", table, 'a table of atom types to element symbols, '
                             'e.g. { 1 = "O", 2 = "H" }')
        return table

    def _elements_of_types(self, types, table, masses):
        """The element of each atom type (strings): the types table's, else the type itself
        when it is an element, else the element whose mass the type's mass [amu] is (masses
        per atom, None or 0 where the file has none); refused by name otherwise."""
        from ase.data import atomic_masses, chemical_symbols

        out, cache = [], {}
        for i, t in enumerate(types):
            if t not in cache:
                if t in table:
                    cache[t] = table[t]
                elif t.capitalize() in chemical_symbols[1:]:
                    cache[t] = t.capitalize()
                elif masses is not None and masses[i] > 0:
                    z = int(np.argmin(np.abs(atomic_masses[1:] - masses[i]))) + 1
                    if abs(atomic_masses[z] - masses[i]) > 0.1:
                        raise self.error("system.types", table, f"an element for atom type "
                                         f"{t!r} (mass {masses[i]:g} amu matches no element: "
                                         f"give [system] types = {{ {t} = \"X\" }})")
                    cache[t] = chemical_symbols[z]
                else:
                    raise self.error("system.types", table, f"an element for atom type {t!r} "
                                     f"(the file gives it no mass: give [system] types = "
                                     f"{{ {t} = \"O\", ... }})")
            out.append(cache[t])
        return out

    def _lammps_elements(self, atoms):
        """The elements of a LAMMPS data file read by ase.io (which makes type n element Z = n
        where the file has no Masses): from [system] types or the file's masses, which are
        kept (:meth:`_elements_of_types`)."""
        types, masses = atoms.arrays.get("type"), atoms.arrays.get("masses")
        if types is None:  # (an ase.io without the types: its elements stand)
            return
        symbols = self._elements_of_types([str(t) for t in types], self._types_table(), masses)
        atoms.set_chemical_symbols(symbols)
        if masses is not None:
            atoms.set_masses(masses)  # the file's own
        else:
            atoms.set_masses()  # the elements' (set_chemical_symbols keeps no masses array)

    def select(self, key, spec, atoms, universe):
        n = len(atoms)
        if spec is None or spec == "all":
            return None
        if isinstance(spec, dict) and len(spec) == 1:
            (kind, value), = spec.items()
            if kind == "range":
                if not (isinstance(value, list) and len(value) == 2
                        and all(isinstance(v, int) and not isinstance(v, bool)
                                for v in value)):
                    raise self.error(f"{key}.range", value, "[start, stop] integers")
                if not 0 <= value[0] < value[1] <= n:
                    raise self.error(f"{key}.range", value, f"[start, stop] with 0 <= start < "
                                     f"stop <= {n} (the system has {n} atoms)")
                idx = np.arange(n)[value[0]:value[1]]
            elif kind == "element":
                idx = np.flatnonzero(np.array(atoms.get_chemical_symbols()) == value)
            elif kind == "mdanalysis":
                if universe is None:
                    import MDAnalysis as mda

                    universe = mda.Universe.empty(n, trajectory=True)
                    universe.add_TopologyAttr("elements", atoms.get_chemical_symbols())
                    universe.add_TopologyAttr("names", atoms.get_chemical_symbols())
                    universe.atoms.positions = atoms.positions
                try:
                    idx = universe.select_atoms(value).indices
                except Exception as err:
                    raise self.error(f"{key}.mdanalysis", value,
                                     f"a valid MDAnalysis selection ({err})") from err
            else:
                raise self.error(key, spec, "\"all\" or a table with one of range, element, "
                                 "mdanalysis")
            if len(idx) == 0:
                raise self.error(key, spec, "a selection matching at least one atom")
            return np.asarray(idx, dtype=np.int64)
        raise self.error(key, spec, "\"all\" or a table with one of range, element, mdanalysis")

    def subsystems(self, atoms, topology, universe):
        from potentials import REGISTRY

        from .build import SPLIT_BY, split_parts, water_subsystems
        from .subsystems import Subsystem

        subs = list(self._openmm_subsystems)
        self.constraints = []  # of a rigid water model; the simulation takes them
        if "water" in self.data:
            w = self.data["water"]
            from .build import WATER_MODELS

            model = w.get("model", atoms.info.get("water_model", "spc/fw"))
            rigid = WATER_MODELS.get(str(model).lower(), {}).get("rigid", False)
            dt = w.get("dt_fs")
            split = w.get("split")
            keys = (set() if rigid else {"bonds", "angles"}) | set(split_parts(split) or
                                                                   ("nonbonded",))
            if not isinstance(dt, dict) or set(dt) != keys:
                raise self.error("water.dt_fs", dt, f"a table with {', '.join(sorted(keys))}"
                                 + ("" if split is None else " (water.split is set)")
                                 + (f" (the rigid model {model!r} has no bonds or angles: "
                                    "constraints hold them)" if rigid else ""))
            steps = {k: self.step(f"water.dt_fs.{k}", v) for k, v in dt.items()}
            kwargs = {k: self.number(f"water.{k}", w[k], allow_zero=(k == "alpha"))
                      for k in ("cutoff", "alpha", "skin", "near_skin") if k in w}
            if split is not None:
                if not (isinstance(split, list) and len(split) in (2, 4)):
                    raise self.error("water.split", split,
                                     "[r_in, r_out] or [r_in, r_out, r_in2, r_out2] in Å")
                kwargs["split"] = tuple(self.number(f"water.split[{i}]", v)
                                        for i, v in enumerate(split))
            if "model" in w:
                kwargs["model"] = w["model"]
            if split is None and ("near_skin" in w or "split_by" in w):
                key = "near_skin" if "near_skin" in w else "split_by"
                hint = (" (this config's [compare] plans give the splits: it is for avimd "
                        "compare)" if "compare" in self.data else "")
                raise ConfigError(f"config {self.source}: water.{key} needs water.split{hint}")
            if "split_by" in w:
                if split is None:
                    raise ConfigError(f"config {self.source}: water.split_by needs water.split")
                if w["split_by"] not in SPLIT_BY:
                    raise self.error("water.split_by", w["split_by"],
                                     " or ".join(f'"{v}"' for v in SPLIT_BY))
                kwargs["split_by"] = w["split_by"]
            _water_cutoff_fits(self, atoms, kwargs.get("cutoff"))
            made = water_subsystems(atoms, steps, **kwargs)
            if rigid:  # the non-bonded subsystems and the constraints (SETTLE)
                made, self.constraints = made
            subs += made
        for i, entry in enumerate(self.data.get("subsystems", [])):
            key = f"subsystems[{i}]"
            name = entry.get("potential")
            if name not in REGISTRY and name not in FORCINGS:
                raise self.error(f"{key}.potential", name,
                                 f"one of {sorted(REGISTRY) + sorted(FORCINGS)}")
            if "dt_fs" not in entry:
                raise ConfigError(f"config {self.source}: missing key {key}.dt_fs")
            dt = self.step(f"{key}.dt_fs", entry["dt_fs"], auto=name not in FORCINGS)
            phase = entry.get("phase", 0.5 if name in FORCINGS and name != "damping" else 0.0)
            if name in FORCINGS:
                particles = self.select(f"{key}.select", entry.get("select"), atoms, universe)
                subs.append(self.forcing(key, name, entry.get("parameters", {}), dt, particles,
                                         entry.get("name"), phase))
                continue
            params = {}
            for k, v in entry.get("parameters", {}).items():
                params[k] = self._parameter(f"{key}.parameters.{k}", v, atoms, topology)
            particles = self.select(f"{key}.select", entry.get("select"), atoms, universe)
            try:
                pot = REGISTRY[name](**params)
            except TypeError as err:
                raise ConfigError(f"config {self.source}: {key}.parameters do not fit {name}: "
                                  f"{err}") from err
            except InputError as err:
                raise ConfigError(f"config {self.source}: {key}: {err}") from err
            try:
                subs.append(Subsystem(pot, dt, particles=particles, name=entry.get("name"),
                                      phase=phase))
            except InputError as err:
                raise ConfigError(f"config {self.source}: {key}: {err}") from err
        if "thermostat" in self.data:
            t = dict(self.data["thermostat"])
            kind = t.pop("kind", "langevin")
            if kind not in ("langevin", "pairwise_langevin", "bussi", "nose_hoover"):
                raise self.error("thermostat.kind", kind,
                                 '"langevin", "pairwise_langevin", "bussi" or "nose_hoover"')
            if "dt_fs" not in t:
                raise ConfigError(f"config {self.source}: missing key thermostat.dt_fs")
            dt = self.number("thermostat.dt_fs", t.pop("dt_fs")) * FS
            particles = self.select("thermostat.select", t.pop("select", None), atoms, universe)
            name, phase = t.pop("name", "thermostat"), t.pop("phase", 0.5)
            subs.append(self.forcing("thermostat", kind, t, dt, particles, name, phase))
        for i, entry in enumerate(self.data.get("constraints", [])):
            made = self.constraint(f"constraints[{i}]", entry, atoms, topology, universe)
            if made is not None:  # (freeze: ASE's FixAtoms, put on the atoms)
                self.constraints.append(made)
        return subs

    def constraint(self, key, entry, atoms, topology, universe=None):
        """One [[constraints]] table: bond constraints (``bonds = "hydrogen"``: every bond of
        the topology to a hydrogen, or ``pairs`` with optional ``lengths``; ``tol``), rigid
        bodies (``rigid = "molecules"``: each molecule of the topology, or ``groups``;
        ``rotation``), frozen atoms (``freeze = <selection>``: ASE's FixAtoms added to the
        atoms; returns None) or confined ones (``confine = <selection>`` with ``plane_normal``
        or ``line``: :class:`avimd.holonomic.LinearConstraints`)."""
        from .holonomic import BondConstraints, LinearConstraints, RigidBodies

        families = {"bond constraints (bonds or pairs)": {"bonds", "pairs", "lengths", "tol"},
                    "rigid bodies (rigid or groups)": {"rigid", "groups", "rotation"},
                    "frozen atoms (freeze)": {"freeze"},
                    "confined atoms (confine)": {"confine", "plane_normal", "line"}}
        given = [name for name, keys in families.items() if keys & set(entry)]
        if len(given) != 1:
            raise ConfigError(f"config {self.source}: {key} must give one of "
                              f"{', '.join(families)}, not "
                              f"{' and '.join(given) if given else 'none'}")
        bonded = "bonds" in given[0]
        if given[0].startswith("frozen"):
            from ase.constraints import FixAtoms

            idx = self.select(f"{key}.freeze", entry["freeze"], atoms, universe)
            idx = np.arange(len(atoms)) if idx is None else idx
            atoms.set_constraint(list(atoms.constraints) + [FixAtoms(indices=idx)])
            return None
        if given[0].startswith("confined"):
            if "confine" not in entry or ("plane_normal" in entry) == ("line" in entry):
                raise ConfigError(f"config {self.source}: {key} needs confine = <selection> "
                                  "and one of plane_normal = [x, y, z] (a plane) and line = "
                                  "[x, y, z] (a line)")
            idx = self.select(f"{key}.confine", entry["confine"], atoms, universe)
            idx = np.arange(len(atoms)) if idx is None else idx
            which = "plane_normal" if "plane_normal" in entry else "line"
            d = entry[which]
            if not (isinstance(d, list) and len(d) == 3 and all(
                    isinstance(c, (int, float)) and not isinstance(c, bool) for c in d)):
                raise self.error(f"{key}.{which}", d, "three numbers [x, y, z]")
            d = np.asarray(d, dtype=np.float64)
            if which == "line":  # the two directions across it
                if not np.abs(d).max() > 0.0:
                    raise self.error(f"{key}.line", entry["line"], "a nonzero direction")
                across = np.linalg.svd(d.reshape(1, 3))[2][1:]
                atoms_, dirs = np.repeat(idx, 2), np.tile(across, (len(idx), 1))
            else:
                atoms_, dirs = idx, np.tile(d, (len(idx), 1))
            try:
                return LinearConstraints(atoms_, dirs, name=f"{key} ({which})")
            except InputError as err:
                raise ConfigError(f"config {self.source}: {key}: {err}") from err
        try:
            if bonded:
                if ("bonds" in entry) == ("pairs" in entry):
                    raise ConfigError(f"config {self.source}: {key} needs one of bonds = "
                                      '"hydrogen" and pairs = [[i, j], ...]')
                if "bonds" in entry:
                    if entry["bonds"] != "hydrogen":
                        raise self.error(f"{key}.bonds", entry["bonds"], '"hydrogen"')
                    pairs = self._topology_bonds(key, topology)
                    pairs = pairs[(atoms.numbers[pairs] == 1).any(axis=1)]
                    if not len(pairs):
                        raise ConfigError(f"config {self.source}: {key}: the topology has no "
                                          "bond to a hydrogen")
                else:
                    pairs = entry["pairs"]
                tol = self.number(f"{key}.tol", entry["tol"]) if "tol" in entry else 1e-10
                return BondConstraints(pairs, lengths=entry.get("lengths"), tol=tol)
            if ("rigid" in entry) == ("groups" in entry):
                raise ConfigError(f"config {self.source}: {key} needs one of rigid = "
                                  '"molecules" and groups = [[i, j, ...], ...]')
            if "rigid" in entry:
                if entry["rigid"] != "molecules":
                    raise self.error(f"{key}.rigid", entry["rigid"], '"molecules"')
                groups = self._molecules(key, atoms, topology)
            else:
                groups = entry["groups"]
            return RigidBodies(groups, rotation=entry.get("rotation", "no_squish"))
        except ConfigError:
            raise
        except InputError as err:
            raise ConfigError(f"config {self.source}: {key}: {err}") from err

    def _topology_bonds(self, key, topology):
        if topology is None or not len(topology.bonds):
            raise ConfigError(f"config {self.source}: {key}: the system has no bonds to take "
                              "(give [system] topology or a structure with bonds, or pairs)")
        return np.asarray(topology.bonds, np.int64)

    def _molecules(self, key, atoms, topology):
        """Each molecule's atoms: the connected parts of the topology's bonds."""
        from .holonomic import bond_components

        pairs = self._topology_bonds(key, topology)
        return [list(a) for a, _ in bond_components(pairs, len(atoms)) if len(a) > 1]

    def forcing(self, key, kind, params, dt, particles, name, phase):
        """A Damping, Langevin, PairwiseLangevin, Bussi or NoseHoover subsystem from config
        parameters."""
        from . import thermostats

        cls_name, allowed = FORCINGS[kind]
        if not isinstance(params, dict):
            raise self.error(f"{key}.parameters", params, "a table")
        unknown = sorted(set(params) - allowed)
        if unknown:
            raise self.error(f"{key}.{unknown[0]}", params[unknown[0]],
                             f"one of {sorted(allowed)} for {kind}")
        missing = sorted(allowed - set(params) - {"seed", "skin", "chain", "loops"})
        if missing:
            raise ConfigError(f"config {self.source}: {key} ({kind}) needs {missing[0]}")
        kwargs = {}
        for k, v in params.items():
            if k in ("seed", "chain", "loops"):
                if isinstance(v, bool) or not isinstance(v, int):
                    raise self.error(f"{key}.{k}", v, "an integer")
                kwargs[k] = v
            elif k == "friction_per_ps":
                kwargs["friction"] = self.number(f"{key}.friction_per_ps", v,
                                                 allow_zero=True) / PS
            elif k == "tau_ps":
                kwargs["tau"] = self.number(f"{key}.tau_ps", v) * PS
            else:
                kwargs[k] = self.number(f"{key}.{k}", v, allow_zero=(k == "temperature_K"))
        try:
            return getattr(thermostats, cls_name)(dt=dt, particles=particles, name=name,
                                                  phase=phase, **kwargs)
        except InputError as err:
            raise ConfigError(f"config {self.source}: {key}: {err}") from err

    def _parameter(self, key, value, atoms, topology):
        if isinstance(value, str) and value in TOPOLOGY_WORDS:
            if topology is None:
                raise self.error(key, value, "topology data, but the system has no bonds")
            return {"bonds": topology.bonds, "angles": topology.angles,
                    "dihedrals": topology.dihedrals, "exclusions": topology.exclusions(),
                    "pairs14": topology.pairs14()}[value]
        if value == "charges":
            if "initial_charges" not in atoms.arrays:
                raise self.error(key, value, "charges carried by the atoms, but the system has "
                                 "none (a builder that sets them, or a structure with charges)")
            return atoms.get_initial_charges()
        if isinstance(value, str):
            raise self.error(key, value, f"a number, an array, 'charges' or one of "
                             f"{TOPOLOGY_WORDS}")
        return value

    def velocities(self, atoms):
        v = self.data.get("velocities")
        if v is None:
            return
        temp = self.number("velocities.temperature_K", v.get("temperature_K", 0.0),
                           allow_zero=True)
        seed = v.get("seed", 0)
        if not isinstance(seed, int):
            raise self.error("velocities.seed", seed, "an integer")
        from .system import maxwell_boltzmann

        zero = self.flag("velocities.zero_momentum", v.get("zero_momentum", True))
        # the drawn velocities go onto the constraints in the simulation's set-up (exactly, as
        # its positions); ASE's FixBondLengths would project them first, in Python, bond by
        # bond and iteration by iteration (about 30 s for villin in water), so it is detached
        fixes, atoms.constraints = atoms.constraints, []
        try:
            atoms.set_momenta(maxwell_boltzmann(atoms.get_masses(), temp,
                                                np.random.default_rng(seed),
                                                zero_momentum=zero))
            if v.get("zero_rotation", False):
                from ase.md.velocitydistribution import ZeroRotation

                ZeroRotation(atoms)
        finally:
            atoms.constraints = fixes

    def flag(self, key, value):
        """A TOML boolean, strictly: the string "false" is an error, not True."""
        from potentials.base import is_flag

        if not is_flag(value):
            raise self.error(key, value, "true or false (a TOML boolean, unquoted)")
        return value

    def step(self, key, value, auto=True):
        """A step [ASE time] from ``value`` fs, or "auto" (avimd.auto_steps) where allowed."""
        if auto and value == "auto":
            return "auto"
        return self.number(key, value) * FS

    def device(self):
        """``[run] device``: "cpu" (default) or "cuda" (:mod:`avimd.device`)."""
        from .device import DEVICES

        value = self.data.get("run", {}).get("device", "cpu")
        if value not in DEVICES:
            raise self.error("run.device", value, " or ".join(f'"{d}"' for d in DEVICES))
        return value

    def run_settings(self):
        """``(duration, sync, outputs)``, every key and every combination checked."""
        r = self.data.get("run", {})
        duration = self.number("run.duration_ps", r.get("duration_ps", 1.0)) * 1000 * FS
        sync = self.number("run.sync_fs", r.get("sync_fs", 10.0)) * FS
        # a user who never set it is told it is a default, and what to set
        default = "" if "sync_fs" in r else " (the default: set [run] sync_fs)"
        if sync > duration * (1 + 1e-12):
            raise self.error("run.sync_fs", sync / FS, f"at most run.duration_ps = "
                             f"{duration / (1000 * FS):g} ps (one sample interval is longer "
                             "than the run)")
        n_sync = duration / sync
        if not whole_multiple(n_sync):
            lo, hi = math.floor(n_sync) * sync, math.ceil(n_sync) * sync
            raise self.error("run.duration_ps", duration / (1000 * FS),
                             f"a whole number of run.sync_fs = {sync / FS:g} fs intervals"
                             f"{default} (e.g. {lo / (1000 * FS):g} or {hi / (1000 * FS):g} "
                             "ps); the run is sampled at its sync points")
        o = self.data.get("output", {})
        out = {"overwrite": self.flag("output.overwrite", o.get("overwrite", False))}
        for key in ("traj", "h5md", "checkpoint"):
            if key in o:
                out[key] = self.path(f"output.{key}", o[key], must_exist=False)
        try:
            check_distinct({f"output.{k}": out.get(k) for k in ("traj", "h5md", "checkpoint")})
            check_format_name(out.get("traj"), "output.traj", "traj",
                              "for an H5MD file set output.h5md = {name!r}")
            check_format_name(out.get("h5md"), "output.h5md", "h5md",
                              "for ASE's format set output.traj = {name!r}")
        except InputError as err:
            raise ConfigError(f"config {self.source}: {err}") from None
        if "checkpoint_interval_fs" in o and "checkpoint" not in o:
            raise ConfigError(f"config {self.source}: output.checkpoint_interval_fs needs "
                              "output.checkpoint (the file to write)")
        if "interval_fs" in o and "traj" not in o and "h5md" not in o:
            raise ConfigError(f"config {self.source}: output.interval_fs needs output.traj or "
                              "output.h5md (a trajectory to write)")
        for key in ("interval_fs", "checkpoint_interval_fs"):
            value = o.get(key)
            if value is not None:
                every = self.number(f"output.{key}", value) * FS
                ratio = every / sync
                if not whole_multiple(ratio):
                    raise self.error(f"output.{key}", value,
                                     f"a multiple of run.sync_fs = {sync / FS:g} fs{default}")
                if every > duration * (1 + 1e-12):
                    raise self.error(f"output.{key}", value,
                                     f"at most the run, {duration / FS:g} fs")
                out[key] = int(round(ratio))
        return duration, sync, out

    def check_frame(self, subsystems):
        """Whether :meth:`build_atoms` turned the structure's cell into its standard form;
        a ConfigError when one of ``subsystems`` depends on the frame, which the turn would
        change."""
        if getattr(self, "_turned", None) is None:
            return False
        refuse_frame_dependent((s.potential for s in subsystems),
                               f"config {self.source}: the structure's triclinic cell",
                               ConfigError)
        return True

    # --------------------------------------------------------------- running
    def prepare(self, restart=None):
        """Build everything (atoms, subsystems, simulation, writers) or raise: nothing is
        written or run before this succeeds. With ``restart`` (a checkpoint of this config's
        run), the simulation continues from it and the trajectories are appended to."""
        from .io.paths import check_output_path
        from .simulation import Simulation

        atoms, topology, universe = self.build_atoms()
        if len(atoms) == 0:
            raise ConfigError(f"config {self.source}: [system] has no atoms")
        self.velocities(atoms)
        subs = self.subsystems(atoms, topology, universe)
        turned_cell = self.check_frame(subs)
        duration, sync, out = self.run_settings()
        for key in ("traj", "h5md", "checkpoint"):
            if key in out:
                appended = restart is not None and key != "checkpoint"
                check_output_path(out[key], f"output.{key}",
                                  overwrite=out["overwrite"] or appended or
                                  (restart is not None and key == "checkpoint"))
        if restart is not None:
            if not Path(restart).is_file():  # a command-line path: from the current folder
                raise ConfigError(f"--restart {str(restart)!r}: no such checkpoint file")
            sim = Simulation.from_checkpoint(restart, subsystems=subs, atoms=atoms,
                                             device=self.device())
            done = sim.time / sync
            if abs(done - round(done)) > 1e-6 or sim.time > duration * (1 + 1e-12):
                raise ConfigError(f"config {self.source}: checkpoint {str(restart)!r} is at "
                                  f"t = {sim.time / FS:g} fs, not at a sync point of this run "
                                  f"(run.sync_fs = {sync / FS:g}) within its "
                                  f"{duration / FS:g} fs")
        else:
            sim = Simulation(atoms, subs, constraints=self.constraints, device=self.device())
        run = self.data.get("run", {})
        limits = {}
        for key in ("max_displacement", "runaway_factor"):
            if key in run:
                value = run[key]
                limits[key] = None if value is False else self.number(f"run.{key}", value)
        if limits:
            sim.set_runaway_limits(limits.get("max_displacement", sim._max_dx2 ** 0.5),
                                   limits.get("runaway_factor", sim._runaway_factor))
        self.notes = self._build_notes + [
            f"run.sync_fs = {sync / FS:g} fs is not a multiple of the step of {name} "
            f"({s.dt / FS:g} fs): the samples fall between its ticks, where energies follow "
            "the reported-state rule (not velocity Verlet's)"
            for name, s in zip(sim.names, sim.subsystems)
            if abs(sync / s.dt - round(sync / s.dt)) > 1e-6]
        if turned_cell:
            self.notes.append("the structure's triclinic cell was turned into its standard "
                              "form (a along x, b in the xy plane, ase.cell.Cell.standard_form):"
                              " positions, velocities and forces are reported and written in "
                              "that frame")
        limit = 2.0 ** 62 / sim._queue.inv_width[0]
        if duration >= limit:
            raise self.error("run.duration_ps", duration / (1000 * FS),
                             f"a run the event queue can hold for these steps (< "
                             f"{limit / (1000 * FS):.3g} ps)")
        return sim, duration, sync, out

    def run(self, quiet=False, stream=sys.stdout, restart=None):
        """Run; return ``(simulation, times_ps, series)`` sampled every ``sync_fs``.

        With ``restart``, continue from that checkpoint to the run's duration (bit for bit
        the uninterrupted run); frames written after the checkpoint's time are dropped from the
        trajectories before they are appended to. The integration's own wall time and event
        count are left in ``integration_seconds`` and ``integration_events``."""
        from .io.h5md import H5MDWriter
        from .io.traj import TrajWriter

        sim, duration, sync, out = self.prepare(restart=restart)
        if not quiet:
            for note in self.notes:
                print(f"note: {note}", file=stream)
        append = restart is not None
        writers = []
        try:
            if "traj" in out:
                writers.append(TrajWriter(out["traj"], sim, append=append,
                                          overwrite=out["overwrite"]))
            if "h5md" in out:
                writers.append(H5MDWriter(out["h5md"], sim, overwrite=out["overwrite"],
                                          append=append))
        except BaseException:
            for w in writers:
                w.close()
            raise
        every = out.get("interval_fs", 1)
        ckpt_every = out.get("checkpoint_interval_fs")
        n_sync = max(1, int(round(duration / sync)))
        first = int(round(sim.time / sync))
        series = {"linear_momentum": [], "angular_momentum": [], "total_energy": [],
                  "momentum_scale": [], "angular_momentum_scale": [], "kinetic_energy": []}
        times = []
        # the pressure [bar] where it is defined (a periodic box, a virial from every potential)
        with_pressure = sim.pressure_unavailable() is None
        if with_pressure:
            series["pressure"] = []

        def sample():
            from .diagnostics import momentum_scales

            times.append(sim.time / (1000 * FS))
            ps = 1000 * FS
            series["linear_momentum"].append(sim.linear_momentum() * ps)
            series["angular_momentum"].append(sim.angular_momentum() * ps)
            series["total_energy"].append(sim.total_energy())
            series["kinetic_energy"].append(sim.kinetic_energy())
            if with_pressure:
                series["pressure"].append(sim.pressure() / BAR)
            p_scale, l_scale = momentum_scales(sim.get_positions(), sim.masses,
                                              sim.state.velocities)
            series["momentum_scale"].append(p_scale * ps)
            series["angular_momentum_scale"].append(l_scale * ps)

        from ._progress import Progress
        from .simulation import _write_all

        sample()
        if not append:
            _write_all(writers, sim)
        e0 = series["total_energy"][0]
        forced = "total_energy" in sim.not_conserved  # a thermostat: no drift to show
        progress = Progress((n_sync - first) * sync / (1000 * FS), disable=quiet,
                            stream=stream)
        wall = 0.0
        events0 = sim.n_events
        try:
            for i in range(first + 1, n_sync + 1):
                start = wallclock.perf_counter()
                sim.run(sync)
                wall += wallclock.perf_counter() - start
                sample()
                if i % every == 0:
                    _write_all(writers, sim)
                if ckpt_every and i % ckpt_every == 0:
                    sim.save_checkpoint(out["checkpoint"], overwrite=True)
                drift = None if forced else \
                    (series["total_energy"][-1] - e0) / max(abs(e0), 1e-300)
                progress.update(times[-1] - times[0], (sim.n_events - events0) / max(wall, 1e-9),
                                drift, sim.temperature(series["kinetic_energy"][-1]))
        finally:
            progress.close()
            self.integration_seconds = wall
            self.integration_events = sim.n_events - events0
            for w in writers:
                w.close()
        if "checkpoint" in out and not ckpt_every:
            sim.save_checkpoint(out["checkpoint"], overwrite=True)
        return sim, np.array(times), {k: np.array(v) for k, v in series.items()}


def _water_cutoff_fits(config, atoms, cutoff):
    """Refuse a [water] cutoff (given, or water_subsystems' default) longer than half the box,
    naming the config's keys (the potential's own refusal names Python's remedies)."""
    import inspect

    from .build import water_subsystems

    given = cutoff is not None
    if not given:
        cutoff = inspect.signature(water_subsystems).parameters["cutoff"].default
    lengths = np.asarray(atoms.cell.lengths())[np.asarray(atoms.pbc)]
    if lengths.size and cutoff > 0.5 * lengths.min():
        raise ConfigError(f"config {config.source}: water.cutoff = {cutoff:g} Å"
                          f"{'' if given else ' (the default)'} is longer than half the box "
                          f"({lengths.min():.4g} Å for {len(atoms) // 3} molecules): set [water] "
                          f"cutoff to at most {0.5 * lengths.min():.4g}, or more molecules")


#: The embedded default run (``avimd run`` with no CONFIG): bead-spring chains whose bonds, angles
#: and LJ pair terms are three subsystems on 4, 6 and 10 fs (a 2 : 3 : 5 ratio r-RESPA cannot
#: express), sampled at their 60 fs sync points.
DEFAULT_CONFIG = """
[system]
builder = "polymer_cluster"
options = { n_chains = 8, n_beads = 12, temperature_K = 30.0, seed = 0 }

[[subsystems]]
name = "bonds"
potential = "HarmonicBond"
dt_fs = 4.0
parameters = { pairs = "bonds", k = 2.0, r0 = 3.8 }

[[subsystems]]
name = "angles"
potential = "HarmonicAngle"
dt_fs = 6.0
parameters = { triples = "angles", k = 0.5, theta0 = 2.8 }

[[subsystems]]
name = "lj"
potential = "LennardJones"
dt_fs = 10.0
parameters = { epsilon = 0.0104, sigma = 3.4, cutoff = 8.5 }

[run]
duration_ps = 99.96
sync_fs = 60.0
"""
