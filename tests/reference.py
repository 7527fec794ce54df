"""Independent references written with plain numpy: forces, velocity Verlet, impulse MTS.

Nothing here calls avimd's kernels: every function is a second, straightforward implementation.
"""

import numpy as np


def min_image(d, box):
    box = np.asarray(box, dtype=float)
    out = d.copy()
    per = box > 0
    out[..., per] -= box[per] * np.round(out[..., per] / box[per])
    return out


def lj_energy_forces(x, eps, sig, rc, box=(0, 0, 0)):
    """All-pairs LJ, shifted to zero at rc."""
    n = len(x)
    d = min_image(x[:, None, :] - x[None, :, :], box)
    r2 = (d ** 2).sum(-1)
    iu = np.triu_indices(n, 1)
    mask = np.zeros((n, n), bool)
    mask[iu] = r2[iu] < rc * rc
    r2m = np.where(mask, r2, 1.0)
    sr6 = (sig * sig / r2m) ** 3
    shift = 4 * eps * ((sig / rc) ** 12 - (sig / rc) ** 6)
    e = np.where(mask, 4 * eps * (sr6 ** 2 - sr6) - shift, 0.0).sum()
    fr = np.where(mask, 24 * eps * (2 * sr6 ** 2 - sr6) / r2m, 0.0)
    fr = fr + fr.T
    f = (fr[:, :, None] * d).sum(axis=1)
    return e, f


def morse_energy_forces(x, D, alpha, r0, rc, box=(0, 0, 0)):
    n = len(x)
    d = min_image(x[:, None, :] - x[None, :, :], box)
    r = np.sqrt((d ** 2).sum(-1))
    iu = np.triu_indices(n, 1)
    mask = np.zeros((n, n), bool)
    mask[iu] = r[iu] < rc
    rm = np.where(mask, r, 1.0)
    v = lambda s: D * (np.exp(-2 * alpha * (s - r0)) - 2 * np.exp(-alpha * (s - r0)))  # noqa
    e = np.where(mask, v(rm) - v(rc), 0).sum()
    dvdr = D * (-2 * alpha * np.exp(-2 * alpha * (rm - r0)) + 2 * alpha * np.exp(-alpha * (rm - r0)))
    fr = np.where(mask, -dvdr / rm, 0.0)
    fr = fr + fr.T
    return e, (fr[:, :, None] * d).sum(axis=1)


def bond_energy_forces(x, pairs, k, r0, box=(0, 0, 0)):
    pairs = np.asarray(pairs)
    d = min_image(x[pairs[:, 0]] - x[pairs[:, 1]], box)
    r = np.linalg.norm(d, axis=1)
    e = 0.5 * (k * (r - r0) ** 2).sum()
    f = np.zeros_like(x)
    fi = (-(k * (r - r0)) / r)[:, None] * d
    np.add.at(f, pairs[:, 0], fi)
    np.add.at(f, pairs[:, 1], -fi)
    return e, f


def angle_energy(x, triples, k, theta0, box=(0, 0, 0)):
    t = np.asarray(triples)
    u = min_image(x[t[:, 0]] - x[t[:, 1]], box)
    w = min_image(x[t[:, 2]] - x[t[:, 1]], box)
    c = (u * w).sum(1) / np.linalg.norm(u, axis=1) / np.linalg.norm(w, axis=1)
    th = np.arccos(np.clip(c, -1, 1))
    return 0.5 * (k * (th - theta0) ** 2).sum()


def numerical_forces(energy_fn, x, h=1e-5):
    """Central finite differences of ``energy_fn`` at ``x`` (n, 3)."""
    f = np.zeros_like(x)
    for a in range(len(x)):
        for d in range(3):
            xp = x.copy()
            xp[a, d] += h
            xm = x.copy()
            xm[a, d] -= h
            f[a, d] = -(energy_fn(xp) - energy_fn(xm)) / (2 * h)
    return f


def velocity_verlet(x, v, m, force_fn, dt, steps):
    """Textbook velocity Verlet; returns final positions and velocities."""
    x = x.copy()
    v = v.copy()
    f = force_fn(x)
    for _ in range(steps):
        v += 0.5 * dt * f / m[:, None]
        x += dt * v
        f = force_fn(x)
        v += 0.5 * dt * f / m[:, None]
    return x, v


def impulse_mts(x, v, m, fast_fn, slow_fn, dt_slow, n_inner, steps):
    """Textbook r-RESPA / Verlet-I with two levels (slow outer, fast inner)."""
    x = x.copy()
    v = v.copy()
    h = dt_slow / n_inner
    for _ in range(steps):
        v += 0.5 * dt_slow * slow_fn(x) / m[:, None]
        for _ in range(n_inner):
            v += 0.5 * h * fast_fn(x) / m[:, None]
            x += h * v
            v += 0.5 * h * fast_fn(x) / m[:, None]
        v += 0.5 * dt_slow * slow_fn(x) / m[:, None]
    return x, v


def nonbonded_energy(x, q, eps, sig, rc, alpha, ke, box=(0, 0, 0), excluded=(), pairs14=(),
                     s14_lj=0.5, s14_c=1 / 1.2, split=None, part="all", groups=None):
    """LJ (Lorentz-Berthelot, shifted) + DSF Coulomb over all pairs, written from the formulas;
    with ``split=(r_in, r_out)`` each pair is weighted by the smoothstep S(r) ("near") or
    1 - S(r) ("far"), and the self term belongs to "far". With four radii the switches are
    S1 (first two) and S2: near S1, mid S2 - S1, far 1 - S2. With ``groups`` (each atom's
    centre atom) the switches measure the distance of the pair's two centres instead."""
    from math import erfc, exp, pi, sqrt

    def smoothstep(r, r_in, r_out):
        u = min(max((r - r_in) / (r_out - r_in), 0.0), 1.0)
        return 1.0 - u ** 3 * (10.0 - 15.0 * u + 6.0 * u ** 2)

    def weight(r):
        if part == "all":
            return 1.0
        s1 = smoothstep(r, split[0], split[1])
        s2 = smoothstep(r, split[2], split[3]) if len(split) == 4 else s1
        return {"near": s1, "mid": s2 - s1, "far": 1.0 - s2}[part]

    n = len(x)
    skip = {tuple(sorted(p)) for p in excluded} | {tuple(sorted(p)) for p in pairs14}
    scaled = {tuple(sorted(p)) for p in pairs14}
    e_shift = erfc(alpha * rc) / rc
    f_shift = erfc(alpha * rc) / rc ** 2 + 2 * alpha / sqrt(pi) * exp(-(alpha * rc) ** 2) / rc
    energy = 0.0 if part in ("near", "mid") else \
        sum(-(erfc(alpha * rc) / (2 * rc) + alpha / sqrt(pi)) * ke * qi ** 2 for qi in q)
    for i in range(n):
        for j in range(i + 1, n):
            key = (i, j)
            if key in skip and key not in scaled:
                continue
            sl, sc = (s14_lj, s14_c) if key in scaled else (1.0, 1.0)
            r = np.linalg.norm(min_image(x[i] - x[j], box))
            if r >= rc:
                continue
            e_ij, s_ij = sqrt(eps[i] * eps[j]), 0.5 * (sig[i] + sig[j])
            lj = 4 * e_ij * ((s_ij / r) ** 12 - (s_ij / r) ** 6 - (s_ij / rc) ** 12
                             + (s_ij / rc) ** 6)
            coul = ke * q[i] * q[j] * (erfc(alpha * r) / r - e_shift + f_shift * (r - rc))
            at = r if groups is None else \
                np.linalg.norm(min_image(x[groups[i]] - x[groups[j]], box))
            energy += weight(at) * (sl * lj + sc * coul)
    return energy


def dihedral_energy(x, quads, k, n, phi0, box=(0, 0, 0)):
    """Periodic torsions, phi from the plane normals (IUPAC sign convention)."""
    e = 0.0
    for (i, j, kk, l), kd, m, p0 in zip(quads, np.broadcast_to(k, len(quads)),
                                        np.broadcast_to(n, len(quads)),
                                        np.broadcast_to(phi0, len(quads))):
        b1 = min_image(x[j] - x[i], box)
        b2 = min_image(x[kk] - x[j], box)
        b3 = min_image(x[l] - x[kk], box)
        n1, n2 = np.cross(b1, b2), np.cross(b2, b3)
        phi = np.arctan2(np.linalg.norm(b2) * (b1 @ n2), n1 @ n2)  # trans = pi
        e += kd * (1 + np.cos(m * phi - p0))
    return e


def dihedral_angles(x, quads, box=(0, 0, 0)):
    """The IUPAC dihedral angle of each quad (as :func:`dihedral_energy` measures it)."""
    out = []
    for i, j, kk, l in quads:
        b1 = min_image(x[j] - x[i], box)
        b2 = min_image(x[kk] - x[j], box)
        b3 = min_image(x[l] - x[kk], box)
        n1, n2 = np.cross(b1, b2), np.cross(b2, b3)
        out.append(np.arctan2(np.linalg.norm(b2) * (b1 @ n2), n1 @ n2))
    return np.array(out)


def naive_avi(x, v, m, parts, t_end, rel_tol=1e-9):
    """The AVI of Lew, Marsden, Ortiz and West (2003) as a plain event loop over a heapq.

    ``parts`` is a list of ``(fn, particles, h)`` or ``(fn, particles, h, phase, kind)``. A
    ``"force"`` subsystem's ``fn(y)`` returns the forces on ``particles`` at their positions
    ``y``; a ``"velocity"`` subsystem's ``fn(y, u, m, tick)`` returns their new velocities (a
    forcing: friction, a thermostat). Each subsystem K has events at t = (j + phase_K) h_K
    (j = 0, 1, ...), processed in (t, K) order up to ``t_end``: drift K's particles on straight
    lines to t, then either kick with h_K F / m ((phase + 1/2) h_K at the first event) or
    replace their velocities. Returns the reported state at ``t_end``: every particle's
    straight path there, and the velocities minus, per force subsystem, the part of its last
    impulse after ``t_end`` (impulses spread over [t_K - h/2, t_K + h/2], forces at the reported
    positions; velocity updates are not spread), as ``(positions, velocities, avi_velocities)``.
    """
    import heapq

    parts = [tuple(p) + (0.0, "force") if len(p) == 3 else tuple(p) for p in parts]
    x, v = x.copy(), v.copy()
    clock = np.zeros(len(x))
    ticks = [0] * len(parts)
    tol = rel_tol * min(p[2] for p in parts)
    heap = [(phase * h, k) for k, (_, _, h, phase, _) in enumerate(parts)]
    heapq.heapify(heap)
    while heap[0][0] <= t_end + tol:
        t, k = heapq.heappop(heap)
        fn, p, h, phase, kind = parts[k]
        x[p] += v[p] * (t - clock[p])[:, None]
        clock[p] = t
        if kind == "force":
            w = h if ticks[k] else (phase + 0.5) * h
            v[p] += w * fn(x[p]) / m[p, None]
        else:
            v[p] = fn(x[p].copy(), v[p].copy(), m[p], ticks[k])
        ticks[k] += 1
        heapq.heappush(heap, ((ticks[k] + phase) * h, k))
    dt = t_end - clock
    dt[np.abs(dt) <= tol] = 0.0
    xr = x + v * dt[:, None]
    vr = v.copy()
    for (fn, p, h, phase, kind), j in zip(parts, ticks):
        if kind != "force":
            continue
        last = (j - 1 + phase) * h
        if j == 0:  # the first impulse, of [0, t_0 + h/2], is still to come
            c = -t_end
        else:
            c = 0.5 * h if abs(last - t_end) <= tol else last + 0.5 * h - t_end
        vr[p] -= c * fn(xr[p]) / m[p, None]
    return xr, vr, v


def free_rigid_body(rot0, m0, inertia, t_end):
    """(Q, M) of a free rigid body at t_end: Euler's equations dM/dt = M x w and the
    orientation's kinematics dQ/dt = Q w^ (w = M / I, body frame; Q body to space), integrated
    by scipy's DOP853 at tight tolerance."""
    from scipy.integrate import solve_ivp

    def rhs(_, y):
        m, q = y[:3], y[3:].reshape(3, 3)
        w = m / inertia
        hat = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
        return np.concatenate([np.cross(m, w), (q @ hat).ravel()])

    sol = solve_ivp(rhs, (0, t_end), np.concatenate([m0, np.asarray(rot0).ravel()]),
                    method="DOP853", rtol=1e-13, atol=1e-14)
    return sol.y[3:, -1].reshape(3, 3), sol.y[:3, -1]
