"""A vibrating thin shell with a time step per element: the AVI lecture's slide 40.

A plate of 80 x 20 Å (areal density 1 amu/Å²) is meshed in triangles on a graded grid: a strip
of 40 narrow elements (1 x 4 Å) among 190 large ones (4 x 4 Å). Each triangle is two
subsystems on its own step: its edges' stretching springs (``HarmonicBond``; an interior edge's
stiffness shared by its two triangles) and its hinges' bending (a hinge on each interior edge,
shared likewise: Discrete Shells' k_B theta^2 |e| / h_e with h_e a third of the two triangles'
heights, as the cosine hinge of a ``Dihedral``, k (1 + cos phi), whose small-angle stiffness is
the same). A triangle's step is its own stability limit, 0.7 x 2 / omega over its nodes, each
node's omega^2 bounded by its row sum of the springs' and hinges' stiffness over its mass
(Gershgorin): geometry and material set the step, and the narrow elements step about six
times as often as the large ones. The edge x = 0 is clamped (``FixAtoms``); the plate starts
flat in a uniform field (gravity, the exterior potential) with a velocity in the shape of its
first stretching mode and a little of a bending one, and vibrates.

Prints the per-element steps, the exterior, elastic, kinetic and total energy, and what the AVI
saves against every element on the smallest step: force evaluations and wall time, each with
its energy error. The errors are not equal: the single step is set by the narrow elements'
stability and is about a thousand times more accurate, and the saving is at the accuracy the
per-element limits give. Measured over 1 ps with every step scaled (safety 0.7, 0.35, 0.175):
both errors fall as h^2 (AVI 4.8e-3, 1.2e-3, 3.0e-4; single step 5.2e-6, 1.1e-6, 1.9e-7), so at
equal energy error the single smallest step is the cheaper plan on this mesh. The AVI's error
is not that of its large elements' steps alone (about 40x the single step's, not 900x), and
not the field's (gravity on the smallest step or none changes nothing); most likely it comes
from elements on different steps meeting, which is not measured further here. Writes the
energies against time.

    python examples/thin_shell.py [--time-fs 3000] [--out thin_shell.png]
"""

import argparse
import time

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from ase import Atoms, units  # noqa: E402
from ase.constraints import FixAtoms  # noqa: E402

from avimd import Simulation, Subsystem  # noqa: E402
from potentials import Dihedral, HarmonicBond, UniformField  # noqa: E402

DENSITY = 1.0  # amu / Å²
STRETCH = 2.0  # eV / Å²: k_e = STRETCH * (area of the edge's triangles) / |e|^2
BEND = 0.5  # eV: k_B
GRAVITY = 1e-5  # eV / Å per amu (Å / ASE time unit²)
SAFETY = 0.7
X_NODES = np.concatenate([np.arange(0.0, 36.0, 4.0), np.arange(36.0, 40.0, 1.0),
                          np.arange(40.0, 80.1, 4.0)])
Y_NODES = np.arange(0.0, 20.1, 4.0)


def mesh():
    """Nodes (n, 3), triangles (t, 3) on the graded grid, each quad cut along a diagonal."""
    nx, ny = len(X_NODES), len(Y_NODES)
    nodes = np.array([(x, y, 0.0) for x in X_NODES for y in Y_NODES])
    tris = []
    for i in range(nx - 1):
        for j in range(ny - 1):
            a, b, c, d = i * ny + j, (i + 1) * ny + j, (i + 1) * ny + j + 1, i * ny + j + 1
            tris += [(a, b, c), (a, c, d)]
    return nodes, np.array(tris)


def area(x, tri):
    return 0.5 * np.linalg.norm(np.cross(x[tri[1]] - x[tri[0]], x[tri[2]] - x[tri[0]]))


def hinge_stiffness(length, h1, h2):
    """The cosine hinge's k [eV] for Discrete Shells' k_B theta^2 |e| / h_e, h_e = (h1 + h2) / 3
    (small angles: k (1 + cos phi) = k theta^2 / 2 with theta = pi - phi)."""
    return 2.0 * BEND * length / ((h1 + h2) / 3.0)


def build(uniform=False):
    """(atoms, subsystems, element steps) of the plate; ``uniform``: every element on the
    smallest step."""
    x, tris = mesh()
    n = len(x)
    masses = np.zeros(n)
    edges = {}  # edge -> [triangles], with each triangle's third vertex
    for t, tri in enumerate(tris):
        masses[list(tri)] += DENSITY * area(x, tri) / 3.0
        for p in range(3):
            e = tuple(sorted((tri[p], tri[(p + 1) % 3])))
            edges.setdefault(e, []).append((t, tri[(p + 2) % 3]))
    length = {e: np.linalg.norm(x[e[0]] - x[e[1]]) for e in edges}
    k_edge = {e: STRETCH * sum(area(x, tris[t]) for t, _ in owners) / length[e] ** 2
              for e, owners in edges.items()}
    # a hinge on each interior edge: (wing 1, edge, wing 2, k, the wings' heights over the edge)
    hinge_list = []
    for e, owners in edges.items():
        if len(owners) == 2:
            (t1, w1), (t2, w2) = owners
            h1, h2 = (2.0 * area(x, tris[t]) / length[e] for t in (t1, t2))
            hinge_list.append(((t1, w1), e, (t2, w2), hinge_stiffness(length[e], h1, h2), h1, h2))
    # each node's bound on the mesh's frequencies (Gershgorin: omega^2 <= row sum / m_i, the
    # springs' and the hinges'); an element steps at SAFETY x 2 / omega of its fastest node
    rows = np.zeros(n)  # Gershgorin row sums of the stiffness matrix [eV/Å²]
    for e, k in k_edge.items():
        rows[list(e)] += 2.0 * k
    for (_, w1), e, (_, w2), k, h1, h2 in hinge_list:  # k (d phi)^2 / 2, d phi / d x_a ~ 1 / h_a
        g = 1.0 / h1 + 1.0 / h2
        rows[w1] += k * 2.0 * g / h1
        rows[w2] += k * 2.0 * g / h2
        rows[list(e)] += k * 2.0 * g * g
    omega = np.sqrt(rows / masses)
    steps = SAFETY * 2.0 / omega[tris].max(axis=1)
    if uniform:
        steps[:] = steps.min()
    bonds = {t: [] for t in range(len(tris))}
    for e, owners in edges.items():
        for t, _ in owners:  # the spring shared by its triangles
            bonds[t].append((e, k_edge[e] / len(owners)))
    hinges = {t: [] for t in range(len(tris))}
    for (t1, w1), e, (t2, w2), k, _, _ in hinge_list:  # shared likewise
        for t in (t1, t2):
            hinges[t].append(((w1, e[0], e[1], w2), 0.5 * k))
    subsystems = []
    for t in range(len(tris)):
        pairs = [e for e, _ in bonds[t]]
        subsystems.append(Subsystem(HarmonicBond(pairs, [k for _, k in bonds[t]],
                                                 [length[e] for e in pairs]),
                                    steps[t], name=f"stretch {t}"))
        if hinges[t]:
            subsystems.append(Subsystem(Dihedral([q for q, _ in hinges[t]],
                                                 [k for _, k in hinges[t]], 1, 0.0),
                                        steps[t], name=f"bend {t}"))
    free = np.flatnonzero(x[:, 0] > 0.0)
    subsystems.append(Subsystem(UniformField(-GRAVITY * masses[free, None] * [0.0, 0.0, 1.0]),
                                steps.max(), particles=free, name="gravity"))
    atoms = Atoms(f"X{n}", positions=x)
    atoms.set_masses(masses)
    v = np.zeros_like(x)
    length = X_NODES[-1]
    v[:, 0] = 0.05 * np.sin(0.5 * np.pi * x[:, 0] / length)  # the first stretching mode's shape
    v[:, 2] = 0.005 * (1.0 - np.cos(np.pi * x[:, 0] / length))  # and a bending one
    atoms.set_velocities(v)
    atoms.set_constraint(FixAtoms(indices=np.flatnonzero(x[:, 0] == 0.0)))
    return atoms, subsystems, steps


def run(uniform, duration, sample):
    atoms, subsystems, steps = build(uniform)
    sim = Simulation(atoms, subsystems)
    t, rows = [], []
    start = time.perf_counter()
    for i in range(int(round(duration / sample)) + 1):
        if i:
            sim.run(sample)
        e = sim.potential_energy(per_subsystem=True)
        exterior = e["gravity"]
        rows.append((exterior, sum(e.values()) - exterior, sim.kinetic_energy()))
        t.append(sim.time)
    wall = time.perf_counter() - start
    rows = np.array(rows)
    total = rows.sum(axis=1)
    error = np.abs(total - total[0]).max() / rows[0, 2]  # against the initial kinetic energy
    return dict(t=np.array(t), rows=rows, total=total, error=error, wall=wall, steps=steps,
                evaluations=sum(sim.force_evaluations.values()), n_sub=len(subsystems))


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--time-fs", type=float, default=3000.0, help="duration [fs]")
    parser.add_argument("--out", default="thin_shell.png", help="figure file")
    args = parser.parse_args()
    duration, sample = args.time_fs * units.fs, 10.0 * units.fs
    run(False, sample, sample)  # compiles what both runs use (a first run's), outside the timing
    avi = run(False, duration, sample)
    one = run(True, duration, sample)
    steps = avi["steps"] / units.fs
    print(f"{len(steps)} elements ({avi['n_sub']} subsystems), element steps "
          f"{steps.min():.3f}..{steps.max():.3f} fs ({np.sum(steps < 2 * steps.min())} on the "
          f"smallest), {args.time_fs:g} fs")
    last = avi["rows"][-1]
    print(f"energies at the end [eV]: exterior {last[0]:+.5f}, elastic {last[1]:.5f}, kinetic "
          f"{last[2]:.5f}, total {avi['total'][-1]:+.6f} (start {avi['total'][0]:+.6f})")
    print(f"{'plan':28s} {'force evaluations':>18s} {'wall [s]':>9s} "
          f"{'max |E - E0| / KE0':>19s}")
    for name, r in (("AVI, per-element steps", avi), ("every element on the smallest", one)):
        print(f"{name:28s} {r['evaluations']:18d} {r['wall']:9.2f} {r['error']:19.2e}")
    print(f"AVI saves: {one['evaluations'] / avi['evaluations']:.2f}x the force evaluations, "
          f"{one['wall'] / avi['wall']:.2f}x the wall time")
    fig, ax = plt.subplots(figsize=(7, 4.5))
    t = avi["t"] / units.fs
    for k, label in enumerate(("exterior", "elastic", "kinetic")):
        ax.plot(t, avi["rows"][:, k], label=label)
    ax.plot(t, avi["total"], "k", label="total")
    ax.set(xlabel="t [fs]", ylabel="energy [eV]",
           title=f"thin shell, AVI with {len(steps)} element steps "
                 f"({steps.min():.2f}-{steps.max():.2f} fs)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
