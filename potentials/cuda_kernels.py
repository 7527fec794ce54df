"""Device kernels (numba-cuda) of the built-in potentials the GPU path runs, and of its events.

Imported only by a simulation on ``device="cuda"`` (:mod:`avimd.device`), never by the CPU path,
so a CPU run neither needs numba-cuda nor compiles any of this. The maths is the CPU kernels'
(:mod:`potentials.bonded`, :mod:`potentials.pair`, :mod:`potentials.nonbonded`), written for one
thread per term, particle or group, in double precision:

* term potentials (bonds, angles, torsions, 1-4 pairs): a thread per term, its forces added into
  the subsystem's force rows with atomic adds;
* list potentials (LJ, Morse, DSF non-bonded): a *full* Verlet list (every pair in both rows,
  stored column-major, ``nb[s, i]``, so that a warp's threads read one slot of their rows
  together) and a thread per particle summing its own row, so forces need no atomics; the list
  is built on the device from a cell list whenever a particle has moved more than half the
  skin since the last build (the CPU's never-miss rule), each row sorted;
* DSF non-bonded split by groups (water molecules on their oxygens): the list is over the group
  centres and a thread per group sums every atom pair of it and each group in range.

Summation order differs from the CPU's (full rows, atomic term sums in arrival order): results
agree with the CPU to round-off per evaluation, not bit for bit, and two GPU runs agree to
round-off. Double precision throughout; single precision would roughly double the pair loops'
speed on data-centre GPUs that are not FP64-heavy (an H100 runs FP64 at half its FP32 rate), but
would put round-off of about 1e-7 relative into every force, so momentum would be conserved to
that level rather than to 1e-15, and the list's skin test and the drift (x += v dt, with dt of a
fraction of a femtosecond against positions of tens of Å) would lose digits: positions would
then need double precision or a fixed-point representation, as in OpenMM's mixed mode.

Every kernel starts by reading the error word ``err`` (int64[4]: code, event number in the
round, subsystem, particle or size needed) and does nothing once it is set, so the first failing
event freezes the device state right there (its drift applied, nothing after it), and the host
can rewind its schedule to that event (:class:`avimd.device.DeviceEngine`).
"""

import math

from numba import cuda, float64

from . import kernel, nonbonded, pair
from .nonbonded import PART_FAR, PART_MID, PART_NEAR


def simulated():
    """True when numba.cuda is Numba's CUDA simulator."""
    try:  # numba-cuda's own configuration, else Numba's (its built-in CUDA target)
        from numba.cuda.core import config
    except ImportError:  # pragma: no cover (Numba's own CUDA target)
        from numba.core import config
    return bool(config.ENABLE_CUDASIM)


def _device(function):
    """One of the CPU kernels' scalar @njit functions as a device function: its Python source
    compiled by numba-cuda (and what it calls), so both paths evaluate one formula. On the
    simulator, the Python function itself (the simulator's device-function wrapper swaps the
    module's globals on every call: 10x slower), run on numpy scalars: a division by zero
    gives inf, as in the CPU kernels' numpy error model."""
    if simulated():
        return function.py_func
    return cuda.jit(device=True, inline=True)(function.py_func)


taper = _device(kernel.taper)
lj_pair_energy = _device(pair.lj_pair_energy)
morse_pair_energy = _device(pair.morse_pair_energy)
_nb_pair = _device(nonbonded._nb_pair)
_weight = _device(nonbonded._weight)
_switched = _device(nonbonded._switched)

#: Threads per block of every launch (the kinetic-energy reduction's shared array has this size).
BLOCK = 64

#: ``err[0]`` codes.
ERR_NONE = 0
ERR_CELLS = 1  #: a cell of the list build holds more particles than its row (err[3]: needed)
ERR_LIST = 2  #: a particle has more list partners than the list's width (err[3]: needed)
ERR_NONFINITE = 3  #: a non-finite force (err[3]: the particle, global index)
ERR_RUNAWAY = 4  #: a drift longer than the run's limit (err[3]: the particle, global index)

#: Forms of :func:`term_kernel`.
TERM_BOND, TERM_ANGLE, TERM_TORSION = 0, 1, 2

#: Pair forms of :func:`list_kernel`.
FORM_LJ, FORM_LJ_MDF, FORM_MORSE, FORM_NONBONDED = 0, 1, 2, 3

_TWO_OVER_SQRT_PI = 2.0 / math.sqrt(math.pi)


@cuda.jit(device=True, inline=True)
def _fail(err, code, seq, k, value):
    """Set the error word once (the first failure of a round wins)."""
    if cuda.atomic.cas(err, 0, 0, code) == 0:
        err[1] = seq
        err[2] = k
        err[3] = value


@cuda.jit(device=True, inline=True)
def _image(d, length):
    """Minimum image of one component on an axis of period ``length`` (0: open)."""
    if length > 0.0:
        d -= length * math.floor(d / length + 0.5)
    return d


@cuda.jit(device=True, inline=True)
def _sep(x, i, j, box):
    return (_image(x[i, 0] - x[j, 0], box[0]), _image(x[i, 1] - x[j, 1], box[1]),
            _image(x[i, 2] - x[j, 2], box[2]))


@cuda.jit(device=True, inline=True)
def _add3(f, i, fx, fy, fz):
    cuda.atomic.add(f, (i, 0), fx)
    cuda.atomic.add(f, (i, 1), fy)
    cuda.atomic.add(f, (i, 2), fz)


# Kernels are compiled on their first launch and cached on disk (``cache=True``). Every launch
# is grid-stride (``for i in range(cuda.grid(1), n, cuda.gridsize(1))``): a GPU
# launches a thread per item, the simulator (one Python thread per CUDA thread) a single block.

# ----------------------------------------------------------------------------- events

@cuda.jit(device=True, inline=True)
def _drift_one(i, part, t, x, v, t_last, xl, fl, max_dx2, xb, half_skin2, flag, err, seq, k):
    a = part[i]
    dt = t - t_last[a]
    d2 = 0.0
    for d in range(3):
        dx = v[a, d] * dt
        d2 += dx * dx
        x[a, d] += dx
        xl[i, d] = x[a, d]
        fl[i, d] = 0.0
    t_last[a] = t
    if d2 > max_dx2:
        _fail(err, ERR_RUNAWAY, seq, k, a)
    if half_skin2 >= 0.0 and flag[0] == 0:
        m2 = 0.0
        for d in range(3):
            u = xl[i, d] - xb[i, d]
            m2 += u * u
        if m2 > half_skin2:
            flag[0] = 1


@cuda.jit(cache=True)
def drift_kernel(part, t, x, v, t_last, xl, fl, max_dx2, xb, half_skin2, flag, err, seq, k):
    """Step 1 of an event on the subsystem's particles ``part`` (global indices): drift them to
    t, gather them into xl, zero fl. With a list (``half_skin2`` >= 0) also raise its rebuild
    flag when a particle is more than half the skin from where the list was built."""
    if err[0] != 0:
        return
    for i in range(cuda.grid(1), part.shape[0], cuda.gridsize(1)):
        _drift_one(i, part, t, x, v, t_last, xl, fl, max_dx2, xb, half_skin2, flag, err, seq, k)


@cuda.jit(cache=True)
def finite_kernel(part, fl, err, seq, k):
    """Set ERR_NONFINITE (with the particle) if a force row is not finite; before the kick, so
    a failing event changes no velocity."""
    if err[0] != 0:
        return
    for i in range(cuda.grid(1), part.shape[0], cuda.gridsize(1)):
        if not (math.isfinite(fl[i, 0]) and math.isfinite(fl[i, 1]) and
                math.isfinite(fl[i, 2])):
            _fail(err, ERR_NONFINITE, seq, k, part[i])


@cuda.jit(cache=True)
def kick_kernel(part, w, v, inv_m, fl, err):
    """Step 3: v_a += w F_a / m_a."""
    if err[0] != 0:
        return
    for i in range(cuda.grid(1), part.shape[0], cuda.gridsize(1)):
        a = part[i]
        c = w * inv_m[a]
        for d in range(3):
            v[a, d] += c * fl[i, d]


@cuda.jit(cache=True)
def kinetic_kernel(m, v, out):
    """out[0] += sum 1/2 m v^2: each thread's strided sum, a block reduction, one atomic add
    per block (blocks of BLOCK threads)."""
    s = cuda.shared.array(BLOCK, float64)
    tid = cuda.threadIdx.x
    e = 0.0
    for i in range(cuda.grid(1), m.shape[0], cuda.gridsize(1)):
        e += 0.5 * m[i] * (v[i, 0] * v[i, 0] + v[i, 1] * v[i, 1] + v[i, 2] * v[i, 2])
    s[tid] = e
    cuda.syncthreads()
    step = BLOCK // 2
    while step > 0:
        if tid < step:
            s[tid] += s[tid + step]
        cuda.syncthreads()
        step //= 2
    if tid == 0:
        cuda.atomic.add(out, 0, s[0])


# ----------------------------------------------------------------------------- terms

@cuda.jit(device=True, inline=True)
def _bond(m, x, box, idx, params, f, energy, with_energy):
    i, j = idx[m, 0], idx[m, 1]
    k, r0 = params[m, 0], params[m, 1]
    dx, dy, dz = _sep(x, i, j, box)
    r = math.sqrt(dx * dx + dy * dy + dz * dz)
    dr = r - r0
    if with_energy:
        cuda.atomic.add(energy, 0, 0.5 * k * dr * dr)
    if r > 0.0:
        fr = -k * dr / r
        _add3(f, i, fr * dx, fr * dy, fr * dz)
        _add3(f, j, -fr * dx, -fr * dy, -fr * dz)


@cuda.jit(device=True, inline=True)
def _angle(m, x, box, idx, params, f, energy, with_energy):
    i, j, l = idx[m, 0], idx[m, 1], idx[m, 2]  # noqa: E741
    kth, th0 = params[m, 0], params[m, 1]
    ux, uy, uz = _sep(x, i, j, box)
    wx, wy, wz = _sep(x, l, j, box)
    ru2 = ux * ux + uy * uy + uz * uz
    rw2 = wx * wx + wy * wy + wz * wz
    ruw = math.sqrt(ru2 * rw2)
    c = (ux * wx + uy * wy + uz * wz) / ruw
    c = min(1.0, max(-1.0, c))
    dth = math.acos(c) - th0
    if with_energy:
        cuda.atomic.add(energy, 0, 0.5 * kth * dth * dth)
    s = math.sqrt(max(1.0 - c * c, 1e-24))
    g = kth * dth / s
    fix = g * (wx / ruw - c * ux / ru2)
    fiy = g * (wy / ruw - c * uy / ru2)
    fiz = g * (wz / ruw - c * uz / ru2)
    flx = g * (ux / ruw - c * wx / rw2)
    fly = g * (uy / ruw - c * wy / rw2)
    flz = g * (uz / ruw - c * wz / rw2)
    _add3(f, i, fix, fiy, fiz)
    _add3(f, l, flx, fly, flz)
    _add3(f, j, -(fix + flx), -(fiy + fly), -(fiz + flz))


@cuda.jit(device=True, inline=True)
def _torsion(m, x, box, idx, params, f, energy, with_energy):
    i, j, k, l = idx[m, 0], idx[m, 1], idx[m, 2], idx[m, 3]  # noqa: E741
    kd, mult, phi0 = params[m, 0], float(idx[m, 4]), params[m, 1]
    ax, ay, az = _sep(x, i, j, box)  # rij
    bx, by, bz = _sep(x, k, j, box)  # rkj
    cx, cy, cz = _sep(x, k, l, box)  # rkl
    mx, my, mz = ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx  # rij x rkj
    nx, ny, nz = by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx  # rkj x rkl
    m2 = mx * mx + my * my + mz * mz
    n2 = nx * nx + ny * ny + nz * nz
    rkj2 = bx * bx + by * by + bz * bz
    if m2 == 0.0 or n2 == 0.0 or rkj2 == 0.0:
        return  # collinear atoms: phi undefined, no torque
    nrkj = math.sqrt(rkj2)
    phi = math.atan2(nrkj * (ax * nx + ay * ny + az * nz), mx * nx + my * ny + mz * nz)
    if with_energy:
        cuda.atomic.add(energy, 0, kd * (1.0 + math.cos(mult * phi - phi0)))
    ddphi = -kd * mult * math.sin(mult * phi - phi0)
    gi = -ddphi * nrkj / m2
    gl = ddphi * nrkj / n2
    fix, fiy, fiz = gi * mx, gi * my, gi * mz
    flx, fly, flz = gl * nx, gl * ny, gl * nz
    p = (ax * bx + ay * by + az * bz) / rkj2
    q = (cx * bx + cy * by + cz * bz) / rkj2
    sx, sy, sz = p * fix - q * flx, p * fiy - q * fly, p * fiz - q * flz
    _add3(f, i, fix, fiy, fiz)
    _add3(f, j, -(fix - sx), -(fiy - sy), -(fiz - sz))
    _add3(f, k, -(flx + sx), -(fly + sy), -(flz + sz))
    _add3(f, l, flx, fly, flz)


@cuda.jit(cache=True)
def term_kernel(form, x, box, idx, params, f, energy, with_energy, err):
    """A term potential, a thread per term: HarmonicBond (``form`` TERM_BOND, V = 1/2 k (r -
    r0)^2), HarmonicAngle (TERM_ANGLE, 1/2 k (theta - theta0)^2, vertex j) or Dihedral
    (TERM_TORSION, k (1 + cos(n phi - phi0)), IUPAC phi, GROMACS's do_dih_fup forces)."""
    if err[0] != 0:
        return
    for m in range(cuda.grid(1), idx.shape[0], cuda.gridsize(1)):
        if form == TERM_BOND:
            _bond(m, x, box, idx, params, f, energy, with_energy)
        elif form == TERM_ANGLE:
            _angle(m, x, box, idx, params, f, energy, with_energy)
        else:
            _torsion(m, x, box, idx, params, f, energy, with_energy)


# ----------------------------------------------------------------------------- neighbour list

@cuda.jit(cache=True)
def grid_kernel(x, box, radius, max_cells, grid, count, flag, err):
    """The cell grid of a list build, when the flag asks for one: thread 0 sets it (periodic
    axes span the box with cells at least r_list wide, 3 or more, else 1: fewer would visit a
    cell twice; open axes the particles' extent; grid: [lo(3), width(3), nc(3)]), and every
    thread zeroes its share of the cell counts. radius: [list radius r_list, r_list^2]."""
    if err[0] != 0 or flag[0] == 0:
        return
    for c in range(cuda.grid(1), count.shape[0], cuda.gridsize(1)):
        count[c] = 0
    if cuda.grid(1) != 0:
        return
    n = x.shape[0]
    r_list = radius[0]
    for d in range(3):
        lo = 0.0
        extent = box[d]
        if box[d] <= 0.0:
            lo = x[0, d] if n > 0 else 0.0
            hi = lo
            for i in range(n):
                lo = min(lo, x[i, d])
                hi = max(hi, x[i, d])
            extent = hi - lo
        c = math.floor(extent / r_list) if r_list > 0.0 else 1.0
        c = max(min(c, float(max_cells)), 1.0)
        if box[d] > 0.0 and c < 3.0:
            c = 1.0
        grid[d] = lo
        grid[3 + d] = extent
        grid[6 + d] = c
    while grid[6] * grid[7] * grid[8] > max_cells:
        for d in range(3):
            if grid[6 + d] > 1.0:
                grid[6 + d] = max(math.floor(grid[6 + d] / 2.0), 1.0)
                if box[d] > 0.0 and grid[6 + d] < 3.0:
                    grid[6 + d] = 1.0
    for d in range(3):
        extent = grid[3 + d]
        grid[3 + d] = extent / grid[6 + d] if extent > 0.0 else 1.0


@cuda.jit(device=True, inline=True)
def _cell_coord(xd, lo, width, nc, length):
    c = int(math.floor((xd - lo) / width))
    if length > 0.0:
        c = c % nc
    return min(max(c, 0), nc - 1)


@cuda.jit(cache=True)
def bin_kernel(x, box, grid, count, members, cell_of, flag, err, seq, k):
    """A thread per particle: its cell, and a slot in that cell's row of ``members``."""
    if err[0] != 0 or flag[0] == 0:
        return
    n1, n2 = int(grid[7]), int(grid[8])
    for i in range(cuda.grid(1), x.shape[0], cuda.gridsize(1)):
        c0 = _cell_coord(x[i, 0], grid[0], grid[3], int(grid[6]), box[0])
        c1 = _cell_coord(x[i, 1], grid[1], grid[4], n1, box[1])
        c2 = _cell_coord(x[i, 2], grid[2], grid[5], n2, box[2])
        c = (c0 * n1 + c1) * n2 + c2
        cell_of[i] = c
        slot = cuda.atomic.add(count, c, 1)
        if slot < members.shape[1]:
            members[c, slot] = i
        else:
            _fail(err, ERR_CELLS, seq, k, slot + 1)


@cuda.jit(device=True, inline=True)
def _excluded(ex_off, ex, i, j):
    for q in range(ex_off[i], ex_off[i + 1]):
        if ex[q] == j:
            return True
    return False


@cuda.jit(device=True, inline=True)
def _wrap_cell(a, nc, length):
    """Cell coordinate a on an axis of nc cells: wrapped when periodic, -1 outside when open."""
    if length > 0.0:
        return a % nc
    return a if 0 <= a < nc else -1


@cuda.jit(device=True, inline=True)
def _build_row(i, x, box, grid, count, members, cell_of, r_list2, ex_off, ex, nb, cnt, xb,
               err, seq, k):
    n0, n1, n2 = int(grid[6]), int(grid[7]), int(grid[8])
    c = cell_of[i]
    ci0 = c // (n1 * n2)
    ci1 = (c // n2) % n1
    ci2 = c % n2
    width = nb.shape[0]
    any_ex = ex_off[x.shape[0]] > 0
    found = 0
    r0 = 1 if n0 > 1 else 0  # one cell on an axis: no neighbouring cells there
    r1 = 1 if n1 > 1 else 0
    r2 = 1 if n2 > 1 else 0
    for o0 in range(-r0, r0 + 1):
        a0 = _wrap_cell(ci0 + o0, n0, box[0])
        for o1 in range(-r1, r1 + 1):
            a1 = _wrap_cell(ci1 + o1, n1, box[1])
            for o2 in range(-r2, r2 + 1):
                a2 = _wrap_cell(ci2 + o2, n2, box[2])
                if a0 < 0 or a1 < 0 or a2 < 0:
                    continue
                cc = (a0 * n1 + a1) * n2 + a2
                for s in range(min(count[cc], members.shape[1])):
                    j = members[cc, s]
                    if j == i:
                        continue
                    dx, dy, dz = _sep(x, i, j, box)
                    if dx * dx + dy * dy + dz * dz < r_list2 and not (
                            any_ex and _excluded(ex_off, ex, i, j)):
                        if found < width:
                            nb[found, i] = j
                        found += 1
    cnt[i] = min(found, width)
    if found > width:
        _fail(err, ERR_LIST, seq, k, found)
        return
    for p in range(1, found):  # insertion sort: a reproducible summation order
        v = nb[p, i]
        q = p - 1
        while q >= 0 and nb[q, i] > v:
            nb[q + 1, i] = nb[q, i]
            q -= 1
        nb[q + 1, i] = v
    for d in range(3):
        xb[i, d] = x[i, d]


@cuda.jit(cache=True)
def build_kernel(x, box, grid, count, members, cell_of, radius, ex_off, ex, nb, cnt, xb,
                 flag, err, seq, k):
    """A thread per particle i: its full list row (every j != i closer than the list radius,
    exclusions left out) from the 27 cells around its own, sorted; xb[i] = x[i]."""
    if err[0] != 0 or flag[0] == 0:
        return
    for i in range(cuda.grid(1), x.shape[0], cuda.gridsize(1)):
        _build_row(i, x, box, grid, count, members, cell_of, radius[1], ex_off, ex, nb, cnt,
                   xb, err, seq, k)


@cuda.jit(cache=True)
def list_done_kernel(flag, err):
    """One thread: a finished build clears the flag and counts itself (flag[1])."""
    if err[0] != 0 or cuda.grid(1) != 0:
        return
    if flag[0] != 0:
        flag[0] = 0
        flag[1] += 1


# ----------------------------------------------------------------------------- list potentials

@cuda.jit(device=True, inline=True)
def dsf_shifts(alpha, rc):
    """(e_shift, f_shift) of DSF at the cutoff (potentials.nonbonded._dsf_constants)."""
    erfc_rc = math.erfc(alpha * rc)
    return erfc_rc / rc, erfc_rc / (rc * rc) + _TWO_OVER_SQRT_PI * alpha * math.exp(
        -alpha * alpha * rc * rc) / rc


@cuda.jit(device=True, inline=True)
def _list_row(i, form, part, x, box, params, nb, cnt, f, energy, with_energy):
    """Particle i's row of a list potential: LJ (shifted or tapered) and Morse with params
    [cutoff, skin, p1, p2, p3, energy at the cutoff] (potentials.pair), or NonBonded in part
    ``part`` of its distance split (params: the header row, then q, sqrt(eps), sigma / 2 per
    particle; the self term is the host's constant)."""
    g = params[0]
    nonbonded = form == FORM_NONBONDED
    rc, alpha, ke = g[0], g[2], g[3]
    if nonbonded:
        r_in, r_out, r_in2, r_out2 = g[6], g[7], g[8], g[9]
    else:
        r_in, r_out, r_in2, r_out2 = 0.0, 0.0, 0.0, 0.0
    r_pair = r_out if nonbonded and (part == PART_NEAR or part == PART_MID) else rc
    r_pair2 = r_pair * r_pair
    skip2 = -1.0  # nonbonded pairs closer than this are in another part
    if nonbonded and part == PART_FAR:
        skip2 = r_in * r_in
    elif nonbonded and part == PART_MID:
        skip2 = r_in2 * r_in2
    e_shift, f_shift = dsf_shifts(alpha, rc) if nonbonded else (0.0, 0.0)
    qi = ke * params[1 + i, 0] if nonbonded else 0.0
    ei = params[1 + i, 1] if nonbonded else 0.0
    si = params[1 + i, 2] if nonbonded else 0.0
    fx = 0.0
    fy = 0.0
    fz = 0.0
    e = 0.0
    for s in range(cnt[i]):
        j = nb[s, i]
        dx, dy, dz = _sep(x, i, j, box)
        r2 = dx * dx + dy * dy + dz * dz
        if r2 >= r_pair2 or r2 <= skip2:
            continue
        if nonbonded:
            ep, fr = _nb_pair(r2, qi * params[1 + j, 0], ei * params[1 + j, 1],
                              si + params[1 + j, 2], rc, alpha, e_shift, f_shift)
            ep, fr = _switched(part, r2, ep, fr, r_in, r_out, r_in2, r_out2)
        elif form == FORM_MORSE:
            ep, fr = morse_pair_energy(r2, g[2], g[3], g[4])
            ep -= g[5]
        else:
            ep, fr = lj_pair_energy(r2, g[2], g[3])
            if form == FORM_LJ_MDF:
                sw, ds_over_r = taper(math.sqrt(r2), g[4], 1.0 / (g[0] - g[4]))
                ep, fr = ep * sw, fr * sw - ep * ds_over_r
            else:
                ep -= g[5]
        e += ep
        fx += fr * dx
        fy += fr * dy
        fz += fr * dz
    f[i, 0] += fx
    f[i, 1] += fy
    f[i, 2] += fz
    if with_energy:
        cuda.atomic.add(energy, 0, 0.5 * e)


@cuda.jit(cache=True)
def list_kernel(form, part, x, box, params, nb, cnt, f, energy, with_energy, err):
    """LennardJones (shifted or lj/mdf-tapered), Morse and NonBonded (DSF + LJ) over the full
    list: a thread per particle, its own row (pairs beyond the cutoff, or in another part of
    a split, skipped)."""
    if err[0] != 0:
        return
    for i in range(cuda.grid(1), x.shape[0], cuda.gridsize(1)):
        _list_row(i, form, part, x, box, params, nb, cnt, f, energy, with_energy)


@cuda.jit(device=True, inline=True)
def _pair14(t, part, by_groups, x, box, params, pairs, f, energy, with_energy):
    g = params[0]
    rc, alpha, ke, s_lj, s_c = g[0], g[2], g[3], g[4], g[5]
    i, j = pairs[t, 0], pairs[t, 1]
    dx, dy, dz = _sep(x, i, j, box)
    r2 = dx * dx + dy * dy + dz * dz
    if r2 >= rc * rc:
        return
    e_shift, f_shift = dsf_shifts(alpha, rc)
    e, fr = _nb_pair(r2, s_c * ke * params[1 + i, 0] * params[1 + j, 0],
                     s_lj * params[1 + i, 1] * params[1 + j, 1],
                     params[1 + i, 2] + params[1 + j, 2], rc, alpha, e_shift, f_shift)
    if by_groups:  # both atoms in one group: R = 0
        s14, _ = _weight(part, 0.0, g[6], g[7], g[8], g[9])
        e *= s14
        fr *= s14
    else:
        e, fr = _switched(part, r2, e, fr, g[6], g[7], g[8], g[9])
    if with_energy:
        cuda.atomic.add(energy, 0, e)
    _add3(f, i, fr * dx, fr * dy, fr * dz)
    _add3(f, j, -fr * dx, -fr * dy, -fr * dz)


@cuda.jit(cache=True)
def pairs14_kernel(part, by_groups, x, box, params, pairs, f, energy, with_energy, err):
    """The scaled 1-4 pairs of a NonBonded part, a thread per pair (atomic adds); split by
    groups, at R = 0 (all in the near part)."""
    if err[0] != 0:
        return
    for t in range(cuda.grid(1), pairs.shape[0], cuda.gridsize(1)):
        _pair14(t, part, by_groups, x, box, params, pairs, f, energy, with_energy)


# ----------------------------------------------------------------------------- DSF by groups

#: potentials.nonbonded.REACH_MARGIN [Å]: head-room on the far part's group reach.
REACH_MARGIN = 0.25


@cuda.jit(cache=True)
def group_offsets_kernel(x, box, centre_of, u, reach2, err):
    """u[i] = x_i - x_c (minimum image; c: atom i's group centre) and reach2[0] = max |u|^2
    (reach2 starts at 0: group_list_kernel resets it)."""
    if err[0] != 0:
        return
    for i in range(cuda.grid(1), x.shape[0], cuda.gridsize(1)):
        u0, u1, u2 = _sep(x, i, centre_of[i], box)
        u[i, 0] = u0
        u[i, 1] = u1
        u[i, 2] = u2
        cuda.atomic.max(reach2, 0, u0 * u0 + u1 * u1 + u2 * u2)


@cuda.jit(cache=True)
def group_centres_kernel(x, centre, xc, xb, half_skin2, flag, err):
    """xc[c] = the position of group c's centre atom; raise the rebuild flag of the centres'
    list when one is more than half the skin from where the list was built."""
    if err[0] != 0:
        return
    for c in range(cuda.grid(1), xc.shape[0], cuda.gridsize(1)):
        a = centre[c]
        m2 = 0.0
        for d in range(3):
            xc[c, d] = x[a, d]
            u = x[a, d] - xb[c, d]
            m2 += u * u
        if m2 > half_skin2:
            flag[0] = 1


@cuda.jit(cache=True)
def group_list_kernel(part, box, params, skin, reach2, state, radius, flag, err):
    """One thread: the group reach of this event (state[3]); for the far part a list rebuild
    when it exceeds the reach at the last build by REACH_MARGIN; at a rebuild the new build
    reach (state[0]) and list radius (radius = [r_list + skin, its square]); whether pair
    separations derive from the centres' (state[1], potentials.nonbonded._group_offsets).
    Resets reach2 for the next event."""
    if err[0] != 0 or cuda.grid(1) != 0:
        return
    g = params[0]
    rc, r_out = g[0], g[7]
    reach = math.sqrt(reach2[0])
    reach2[0] = 0.0
    state[3] = reach
    if part == PART_FAR and reach > state[0] + REACH_MARGIN:
        flag[0] = 1
    if flag[0] != 0:
        state[0] = reach
        r_list = rc + 2.0 * (reach + REACH_MARGIN) if part == PART_FAR else r_out
        radius[0] = r_list + skin
        radius[1] = radius[0] * radius[0]
    derive = 1.0
    for d in range(3):
        if box[d] > 0.0 and rc + 2.0 * reach >= 0.5 * box[d]:
            derive = 0.0
    state[1] = derive


@cuda.jit(device=True, inline=True)
def _group_row(gi, part, x, box, params, xc, u, state, members, size, nb, cnt, f, energy,
               with_energy):
    g = params[0]
    rc, alpha, ke = g[0], g[2], g[3]
    r_in, r_out, r_in2, r_out2 = g[6], g[7], g[8], g[9]
    derive = state[1] != 0.0
    reach = state[3]
    e_shift, f_shift = dsf_shifts(alpha, rc)
    rc2 = rc * rc
    r_lo = r_in if part == PART_FAR else (r_in2 if part == PART_MID else 0.0)
    r_hi = rc + 2.0 * reach if part == PART_FAR else r_out
    lo2 = r_lo * r_lo if r_lo > 0.0 else -1.0
    hi2 = r_hi * r_hi
    e_row = 0.0
    wx = 0.0
    wy = 0.0
    wz = 0.0
    for q in range(cnt[gi]):
        gj = nb[q, gi]
        gx, gy, gz = _sep(xc, gi, gj, box)
        big_r2 = gx * gx + gy * gy + gz * gz
        if big_r2 >= hi2 or big_r2 <= lo2:
            continue
        s, ds_over_r = _weight(part, math.sqrt(big_r2), r_in, r_out, r_in2, r_out2)
        e_groups = 0.0
        for ia in range(size[gi]):
            a = members[gi, ia]
            qa = ke * params[1 + a, 0]
            ea = params[1 + a, 1]
            sa = params[1 + a, 2]
            fx = 0.0
            fy = 0.0
            fz = 0.0
            for ib in range(size[gj]):
                b = members[gj, ib]
                if derive:
                    dx = gx + u[a, 0] - u[b, 0]
                    dy = gy + u[a, 1] - u[b, 1]
                    dz = gz + u[a, 2] - u[b, 2]
                else:
                    dx, dy, dz = _sep(x, a, b, box)
                r2 = dx * dx + dy * dy + dz * dz
                if r2 < rc2:
                    e, fr = _nb_pair(r2, qa * params[1 + b, 0], ea * params[1 + b, 1],
                                     sa + params[1 + b, 2], rc, alpha, e_shift, f_shift)
                    e_groups += e
                    fx += s * fr * dx
                    fy += s * fr * dy
                    fz += s * fr * dz
            f[a, 0] += fx
            f[a, 1] += fy
            f[a, 2] += fz
        e_row += s * e_groups
        w_s = -e_groups * ds_over_r  # the switch's force, on the two centres
        wx += w_s * gx
        wy += w_s * gy
        wz += w_s * gz
    c = members[gi, 0]
    f[c, 0] += wx
    f[c, 1] += wy
    f[c, 2] += wz
    if with_energy:
        cuda.atomic.add(energy, 0, 0.5 * e_row)


@cuda.jit(cache=True)
def groups_kernel(part, x, box, params, xc, u, state, members, size, nb, cnt, f, energy,
                  with_energy, err):
    """One part of NonBonded split by groups (potentials.nonbonded._groups_part) over the full
    list of group centres: a thread per group, every atom pair of it and each group in range
    weighted by the switch of the centres' distance R; its atoms' forces (each atom in one
    group: no atomics) and the switch's force on its centre."""
    if err[0] != 0:
        return
    for gi in range(cuda.grid(1), xc.shape[0], cuda.gridsize(1)):
        _group_row(gi, part, x, box, params, xc, u, state, members, size, nb, cnt, f, energy,
                   with_energy)


# ----------------------------------------------------------------------------- signatures

_I1, _F1, _F2, _I2 = "int64[::1]", "float64[::1]", "float64[:, ::1]", "int64[:, ::1]"
_F8, _I8, _B1 = "float64", "int64", "boolean"

#: The argument types avimd.device launches each kernel with (checked by compiling every kernel
#: to PTX for sm_90 where a CUDA toolchain is installed, GPU or not: tests/test_device.py).
SIGNATURES = {
    "drift_kernel": [_I1, _F8, _F2, _F2, _F1, _F2, _F2, _F8, _F2, _F8, _I1, _I1, _I8, _I8],
    "finite_kernel": [_I1, _F2, _I1, _I8, _I8],
    "kick_kernel": [_I1, _F8, _F2, _F1, _F2, _I1],
    "kinetic_kernel": [_F1, _F2, _F1],
    "term_kernel": [_I8, _F2, _F1, _I2, _F2, _F2, _F1, _B1, _I1],
    "grid_kernel": [_F2, _F1, _F1, _I8, _F1, _I1, _I1, _I1],
    "bin_kernel": [_F2, _F1, _F1, _I1, _I2, _I1, _I1, _I1, _I8, _I8],
    "build_kernel": [_F2, _F1, _F1, _I1, _I2, _I1, _F1, _I1, _I1, _I2, _I1, _F2, _I1, _I1, _I8,
                     _I8],
    "list_done_kernel": [_I1, _I1],
    "list_kernel": [_I8, _I8, _F2, _F1, _F2, _I2, _I1, _F2, _F1, _B1, _I1],
    "pairs14_kernel": [_I8, _B1, _F2, _F1, _F2, _I2, _F2, _F1, _B1, _I1],
    "group_offsets_kernel": [_F2, _F1, _I1, _F2, _F1, _I1],
    "group_centres_kernel": [_F2, _I1, _F2, _F2, _F8, _I1, _I1],
    "group_list_kernel": [_I8, _F1, _F2, _F8, _F1, _F1, _F1, _I1, _I1],
    "groups_kernel": [_I8, _F2, _F1, _F2, _F2, _F2, _F1, _I2, _I1, _I2, _I1, _F2, _F1, _B1, _I1],
}
