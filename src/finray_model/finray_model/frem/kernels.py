"""The FREM quasi-static equations, compiled: the one place where they are written out.

Everything the statics (and the dynamics' load terms) evaluate goes through these few numba
functions; the Python classes in :mod:`loads` and :mod:`statics` only validate, pack and unpack.

Model (paper section II.B, specialised to the plane; conventions in docs/conventions.md):

- chain kinematics (eqs. 1-3): phi_i = theta_1 + ... + theta_i, o_{i+1} = o_i + a_i u(phi_i) with
  u(phi) = (cos phi, sin phi); the point ``offset`` along link L is p = o_L + offset u(phi_L);
- a force f on that point gives the generalised joint torques (eqs. 16, 23-24)
  Q_j = (z x (p - o_j)) . f = sum_{t=j..L} l_t u(phi_t) x f   for j <= L, 0 beyond,
  with l_t = a_t for t < L and l_L = offset ("x" is the planar cross product a_x b_y - a_y b_x);
- equilibrium (eqs. 17-18, 27 without inertia or damping), residual R(theta) = K theta - Q(theta),
  where Q collects the motor torque (joint 1 only), the applied loads and the contact forces
  lambda_c grad g_c(theta) of the closed unilateral contacts;
- tangent dR/dtheta = K - dQ/dtheta, where dQ/dtheta is the loads' geometric stiffness, derived
  analytically below for each load type.

Array conventions: joints and links are 0-based here (link t joins joint t to joint t+1); the load
table has one row per load ``[code, link, offset, p0, p1, p2]`` and the contact table one row per
unilateral contact ``[code, link, offset, p0, p1, p2, p3]`` (meaning of p* per code below).
"""

from __future__ import annotations

import numpy as np

from .compiled import compiled

# ---- load codes (rows of the load table) -------------------------------------------------------
#: joint torque: p0 = value [N m] on joint ``link`` (0-based); the motor torque is this on joint 0.
LOAD_JOINT_TORQUE = 0
#: fixed-direction force (Fig. 6): p0, p1 = fx, fy [N] at ``offset`` on ``link``.
LOAD_FIXED_FORCE = 1
#: follower force (Fig. 7): p0 = magnitude [N] along the link's left normal z x u(phi_L).
LOAD_FOLLOWER = 2
LOAD_COLS = 6

# ---- contact codes (rows of the contact table) -------------------------------------------------
#: material point (link, offset) against a half-plane: p0, p1 = a point c on the boundary,
#: p2, p3 = unit normal n towards the free side; gap g = n . (p - c) [m].
CONTACT_PLANE = 0
#: the chain's centre line against a sphere (circle in the plane): p0, p1 = centre c, p2 = radius
#: (plus any surface offset), p3 = side sigma (+1: the obstacle lies on the chain's left, +y side).
#: The contact point is the point of the centre line closest to c and slides along the chain.
CONTACT_SPHERE = 1
CONTACT_COLS = 7
#: per-contact info returned by the solver: [gap, link, offset, px, py, nx, ny]
INFO_COLS = 7

# ---- solver status codes -----------------------------------------------------------------------
STATUS_CONVERGED = 0
STATUS_MAX_ITER = 1
STATUS_SINGULAR = 2
STATUS_LINE_SEARCH = 3
STATUS_ACTIVE_SET = 4
STATUS_NOT_FINITE = 5
_EVENT = 10  # internal: an open contact closed during a step; restart Newton on the new set


@compiled
def kinematics(
    lengths: np.ndarray,
    base_offset: float,
    theta: np.ndarray,
    phi: np.ndarray,
    cs: np.ndarray,
    sn: np.ndarray,
    o: np.ndarray,
) -> None:
    """Fill phi (N,), cos/sin of phi and the joint/tip positions o (N+1, 2) (eqs. 1-3)."""
    n = lengths.size
    acc = 0.0
    x = base_offset
    y = 0.0
    for i in range(n):
        acc += theta[i]
        phi[i] = acc
        c = np.cos(acc)
        s = np.sin(acc)
        cs[i] = c
        sn[i] = s
        o[i, 0] = x
        o[i, 1] = y
        x += lengths[i] * c
        y += lengths[i] * s
    o[n, 0] = x
    o[n, 1] = y


@compiled
def add_fixed_force(
    lengths: np.ndarray,
    cs: np.ndarray,
    sn: np.ndarray,
    link: int,
    offset: float,
    fx: float,
    fy: float,
    Q: np.ndarray,
    dQ: np.ndarray,
    tangent: bool,
) -> None:
    """Add a fixed-direction force's generalised torques (eqs. 16, 24) and geometric stiffness.

    Q_j = sum_{t=j..L} l_t (cos phi_t fy - sin phi_t fx), a backward cumulative sum;
    dQ_j/dtheta_i = -sum_{t=max(i,j)..L} l_t (cos phi_t fx + sin phi_t fy) (symmetric: the load
    is conservative, potential -f.p).
    """
    m_acc = 0.0
    h_acc = 0.0
    for t in range(link, -1, -1):
        lt = offset if t == link else lengths[t]
        m_acc += lt * (cs[t] * fy - sn[t] * fx)
        h_acc -= lt * (cs[t] * fx + sn[t] * fy)
        Q[t] += m_acc
        if tangent:
            for i in range(t + 1):
                dQ[t, i] += h_acc
            for j in range(t):
                dQ[j, t] += h_acc


@compiled
def add_follower(
    lengths: np.ndarray,
    phi: np.ndarray,
    link: int,
    offset: float,
    force: float,
    Q: np.ndarray,
    dQ: np.ndarray,
    tangent: bool,
) -> None:
    """Add a follower force F z x u(phi_L) on link L (Fig. 7: normal to the centre line).

    Q_j = F sum_{t=j..L} l_t cos(phi_t - phi_L);
    dQ_j/dtheta_i = F (S_j - S_i) for j < i <= L, else 0, with S_j = sum_{t=j..L} l_t sin(phi_t -
    phi_L) (not symmetric: a follower load is not conservative).
    """
    pl = phi[link]
    s_acc = 0.0
    m_acc = 0.0
    S = np.empty(link + 1)
    for t in range(link, -1, -1):
        lt = offset if t == link else lengths[t]
        d = phi[t] - pl
        m_acc += lt * np.cos(d)
        s_acc += lt * np.sin(d)
        Q[t] += force * m_acc
        S[t] = s_acc
    if tangent:
        for j in range(link + 1):
            for i in range(j + 1, link + 1):
                dQ[j, i] += force * (S[j] - S[i])


@compiled
def _add_sliding_term(
    o: np.ndarray,
    cs: np.ndarray,
    sn: np.ndarray,
    link: int,
    s: float,
    cx: float,
    cy: float,
    force: float,
    dQ: np.ndarray,
) -> None:
    """Geometric stiffness of a normal force F n_L whose point s(theta) slides along link L.

    With s = (c - o_L) . u_L (the foot of the perpendicular from c), dQ_j/dtheta_i gains
    F ds/dtheta_i for j, i <= L, where ds/dtheta_i = -(z x (o_L - o_i)) . u_L [i < L]
    + (c - o_L) . n_L (n_L = z x u_L).
    """
    ux = cs[link]
    uy = sn[link]
    base = (cx - o[link, 0]) * (-uy) + (cy - o[link, 1]) * ux
    for i in range(link + 1):
        ds = base
        if i < link:
            wx = o[link, 0] - o[i, 0]
            wy = o[link, 1] - o[i, 1]
            ds -= -wy * ux + wx * uy
        for j in range(link + 1):
            dQ[j, i] += force * ds


@compiled
def contact_eval(
    code: int,
    prm: np.ndarray,
    lengths: np.ndarray,
    phi: np.ndarray,
    cs: np.ndarray,
    sn: np.ndarray,
    o: np.ndarray,
    lam: float,
    grad: np.ndarray,
    Q: np.ndarray,
    dQ: np.ndarray,
    tangent: bool,
    info: np.ndarray,
) -> float:
    """Gap g, its gradient (into ``grad``), and lam * grad g, lam * hess g added into Q, dQ.

    ``info`` receives [gap, link, offset, px, py, nx, ny], n being the direction of the force the
    obstacle applies to the chain (the contact normal).  grad g = J_p^T n (envelope theorem for the
    sliding sphere contact), so the contact force lam n gives Q = lam grad g (eq. 24).
    """
    n = lengths.size
    no = n < 0  # a run-time False: literal flags would make numba compile extra specialisations
    for j in range(n):
        grad[j] = 0.0
    if code == CONTACT_PLANE:
        link = int(prm[1])
        off = prm[2]
        cx, cy, nx, ny = prm[3], prm[4], prm[5], prm[6]
        px = o[link, 0] + off * cs[link]
        py = o[link, 1] + off * sn[link]
        gap = nx * (px - cx) + ny * (py - cy)
        add_fixed_force(lengths, cs, sn, link, off, nx, ny, grad, dQ, no)
        if lam != 0.0:
            add_fixed_force(lengths, cs, sn, link, off, lam * nx, lam * ny, Q, dQ, tangent)
    else:
        cx, cy, rad, side = prm[3], prm[4], prm[5], prm[6]
        best = np.inf
        link = int(prm[1]) * 0
        off = 0.0
        for t in range(n):
            ux = cs[t]
            uy = sn[t]
            st = (cx - o[t, 0]) * ux + (cy - o[t, 1]) * uy
            if st < 0.0:
                st = 0.0
            elif st > lengths[t]:
                st = lengths[t]
            qx = o[t, 0] + st * ux - cx
            qy = o[t, 1] + st * uy - cy
            dist = np.sqrt(qx * qx + qy * qy)
            if dist < best:
                best = dist
                link = t
                off = st
        ux = cs[link]
        uy = sn[link]
        px = o[link, 0] + off * ux
        py = o[link, 1] + off * uy
        # signed distance: positive while the centre is on the expected side of the link
        lside = side * ((cx - o[link, 0]) * (-uy) + (cy - o[link, 1]) * ux)
        interior = 0.0 < off < lengths[link]
        at_tip = link == n - 1 and off == lengths[link]
        if interior or best == 0.0:
            gap = lside - rad
            nx = side * uy  # -side * n_L, n_L = (-uy, ux)
            ny = -side * ux
            add_follower(lengths, phi, link, off, -side, grad, dQ, no)
            if lam != 0.0:
                add_follower(lengths, phi, link, off, -side * lam, Q, dQ, tangent)
                if tangent:
                    _add_sliding_term(o, cs, sn, link, off, cx, cy, -side * lam, dQ)
        else:
            sgn = 1.0
            if not at_tip and lside < 0.0:
                sgn = -1.0
            gap = sgn * best - rad
            nx = sgn * (px - cx) / best
            ny = sgn * (py - cy) / best
            add_fixed_force(lengths, cs, sn, link, off, nx, ny, grad, dQ, no)
            if lam != 0.0:
                add_fixed_force(lengths, cs, sn, link, off, lam * nx, lam * ny, Q, dQ, tangent)
                if tangent:
                    # lam * J^T (I - n n^T) J / d: rank one along the tangent (-ny, nx)
                    tx = -ny
                    ty = nx
                    v = np.zeros(link + 1)
                    for j in range(link + 1):
                        v[j] = -(py - o[j, 1]) * tx + (px - o[j, 0]) * ty
                    w = lam / (sgn * best)
                    for j in range(link + 1):
                        for i in range(link + 1):
                            dQ[j, i] += w * v[j] * v[i]
    info[0] = gap
    info[1] = link
    info[2] = off
    info[3] = px
    info[4] = py
    info[5] = nx
    info[6] = ny
    gap_out: float = gap
    return gap_out


@compiled
def load_eval(
    code: int,
    prm: np.ndarray,
    lengths: np.ndarray,
    phi: np.ndarray,
    cs: np.ndarray,
    sn: np.ndarray,
    scale: float,
    Q: np.ndarray,
    dQ: np.ndarray,
    tangent: bool,
) -> None:
    """Add one applied load (row of the load table) times ``scale`` into Q (and dQ)."""
    link = int(prm[1])
    if code == LOAD_JOINT_TORQUE:
        Q[link] += scale * prm[3]
    elif code == LOAD_FIXED_FORCE:
        add_fixed_force(
            lengths, cs, sn, link, prm[2], scale * prm[3], scale * prm[4], Q, dQ, tangent
        )
    else:
        add_follower(lengths, phi, link, prm[2], scale * prm[3], Q, dQ, tangent)


@compiled
def spring_moment(k: np.ndarray, kc: np.ndarray, theta: np.ndarray, j: int) -> float:
    """(K theta)_j: k_j theta_j, or row j of a coupled chain's dense K times theta (the same
    number for a diagonal ``kc``: the off-diagonal terms add exact zeros)."""
    if kc.shape[0] == 0:
        return float(k[j] * theta[j])
    acc = 0.0
    for i in range(theta.size):
        acc += kc[j, i] * theta[i]
    return acc


@compiled
def assemble(
    lengths: np.ndarray,
    base_offset: float,
    k: np.ndarray,
    kc: np.ndarray,
    mv: np.ndarray,
    loads: np.ndarray,
    contacts: np.ndarray,
    lf: float,
    theta: np.ndarray,
    lam: np.ndarray,
    active: np.ndarray,
    tangent: bool,
    R: np.ndarray,
    Q: np.ndarray,
    T: np.ndarray,
    G: np.ndarray,
    info: np.ndarray,
) -> None:
    """Residual R = K theta - Q (eqs. 17, 18, 27) and, if ``tangent``, T = dR/dtheta = K - dQ.

    K is diag(``k``), or the dense (N, N) ``kc`` of a coupled chain (``kc`` of shape (0, 0):
    diagonal); ``mv`` (N,) (or empty) adds tau (b - e_1) to the motor's generalised force, tau
    the joint torque of load row 0 (the motor, by the statics' packing) and b the chain's motor
    vector (docs/frem_coupled.md).  Loads are scaled by the load factor ``lf``; closed contacts
    add lam_c grad g_c; G (nc, N) receives every contact's gap gradient and ``info`` its [gap,
    link, offset, p, n].
    """
    n = lengths.size
    nl = loads.shape[0]
    nc = contacts.shape[0]
    phi = np.empty(n)
    cs = np.empty(n)
    sn = np.empty(n)
    o = np.empty((n + 1, 2))
    kinematics(lengths, base_offset, theta, phi, cs, sn, o)
    for j in range(n):
        Q[j] = 0.0
    if tangent:
        for j in range(n):
            for i in range(n):
                T[j, i] = 0.0
    for r in range(nl):
        load_eval(int(loads[r, 0]), loads[r], lengths, phi, cs, sn, lf, Q, T, tangent)
    for c in range(nc):
        lc = lam[c] if active[c] else 0.0
        contact_eval(
            int(contacts[c, 0]),
            contacts[c],
            lengths,
            phi,
            cs,
            sn,
            o,
            lc,
            G[c],
            Q,
            T,
            tangent,
            info[c],
        )
    if kc.shape[0] == n:
        tau = 0.0
        if mv.size == n and nl > 0:
            tau = lf * loads[0, 3]
        for j in range(n):
            R[j] = spring_moment(k, kc, theta, j) - Q[j]
            if tau != 0.0:
                R[j] -= tau * mv[j]
        if tangent:
            for j in range(n):
                for i in range(n):
                    T[j, i] = kc[j, i] - T[j, i]
    else:
        for j in range(n):
            R[j] = k[j] * theta[j] - Q[j]
        if tangent:
            for j in range(n):
                for i in range(n):
                    T[j, i] = -T[j, i]
                T[j, j] += k[j]


@compiled
def _lu_inplace(lu: np.ndarray, piv: np.ndarray, tol: float) -> bool:
    """LU with partial pivoting of square ``lu`` in place: P a = L U, unit-lower L stored below the
    diagonal, U on and above it, row i of P a is row ``piv[i]`` of a (``piv`` starts as arange).

    Returns False (``lu`` partly factored) as soon as a pivot |u_kk| is not finite or not > ``tol``.
    """
    n = lu.shape[0]
    for col in range(n):
        p = col
        big = abs(lu[col, col])
        for r in range(col + 1, n):
            v = abs(lu[r, col])
            if v > big:
                big = v
                p = r
        if not (big > tol) or not np.isfinite(big):
            return False
        if p != col:
            for c in range(n):
                tmp = lu[col, c]
                lu[col, c] = lu[p, c]
                lu[p, c] = tmp
            tp = piv[col]
            piv[col] = piv[p]
            piv[p] = tp
        inv_p = 1.0 / lu[col, col]
        for r in range(col + 1, n):
            f = lu[r, col] * inv_p
            lu[r, col] = f
            if f != 0.0:
                for c in range(col + 1, n):
                    lu[r, c] -= f * lu[col, c]
    return True


@compiled
def lu_factor(a: np.ndarray, tol: float = 0.0) -> tuple[np.ndarray, np.ndarray, bool]:
    """LU with partial pivoting of a copy of square ``a`` (no LAPACK: single-threaded, no BLAS
    thread start-up; the one dense solver of the compiled code).

    Returns (lu, piv, ok); ok is False for a singular or non-finite matrix (a pivot |u_kk| that is
    not finite or not > ``tol``).  Solve with :func:`lu_substitute`.
    """
    lu = a.copy()
    piv = np.arange(a.shape[0])
    ok = _lu_inplace(lu, piv, tol)
    return lu, piv, ok


@compiled
def lu_substitute(lu: np.ndarray, piv: np.ndarray, b: np.ndarray) -> np.ndarray:
    """x with A x = b from :func:`lu_factor`'s (lu, piv) of A (forward, then back substitution)."""
    n = b.size
    x = np.empty(n)
    for i in range(n):
        x[i] = b[piv[i]]
    for i in range(n):
        acc = x[i]
        for j in range(i):
            acc -= lu[i, j] * x[j]
        x[i] = acc
    for i in range(n - 1, -1, -1):
        acc = x[i]
        for j in range(i + 1, n):
            acc -= lu[i, j] * x[j]
        x[i] = acc / lu[i, i]
    return x


@compiled
def lu_solve(
    A: np.ndarray,
    b: np.ndarray,
    tol: float = 1e-14,
    equilibrate: bool = True,
    overwrite: bool = False,
) -> tuple[np.ndarray, bool]:
    """Solve A x = b by LU with partial pivoting; returns (x, ok).

    With ``equilibrate`` the rows are first scaled to max |a_rc| = 1 (a zero row is singular); ok
    is False when a pivot is not finite or not > ``tol`` (relative to the row scale when
    equilibrated); x is then meaningless.  With ``overwrite`` A and b are factored and scaled
    in place (the caller's scratch arrays) instead of copied.
    """
    m = b.size
    M = A if overwrite else A.copy()
    x = b if overwrite else b.copy()
    if equilibrate:
        for r in range(m):
            s = 0.0
            for c in range(m):
                v = abs(M[r, c])
                if v > s:  # noqa: PLR1730 - the comparison keeps a NaN out, as before
                    s = v
            if s == 0.0:
                return x, False
            for c in range(m):
                M[r, c] /= s
            x[r] /= s
    piv = np.arange(m)
    if not _lu_inplace(M, piv, tol):
        return x, False
    return lu_substitute(M, piv, x), True


@compiled
def _free_joints(
    k: np.ndarray,
    T: np.ndarray,
    G: np.ndarray,
    active: np.ndarray,
    Q: np.ndarray,
    fixed: np.ndarray,
) -> None:
    """Mark in ``fixed`` the zero-stiffness joints whose row and column of T are zero.

    With no generalised force on it (nothing beyond it) such a joint's angle is indeterminate; the
    model takes the limit k -> 0+ (the rest angle, 0).  One with a force on it (Q_j != 0, e.g. a
    force across a hinge that is momentarily straight, or the motor torque on a free hub) is held
    for this Newton step and still counts in the convergence test (:func:`_newton`).
    """
    n = k.size
    for j in range(n):
        fixed[j] = False
        if k[j] != 0.0:
            continue
        zero = True
        for i in range(n):
            if T[j, i] != 0.0 or T[i, j] != 0.0:
                zero = False
                break
        if zero:
            for c in range(active.size):
                if active[c] and G[c, j] != 0.0:
                    zero = False
                    break
        fixed[j] = zero


@compiled
def _merit(
    R: np.ndarray, info: np.ndarray, active: np.ndarray, fixed: np.ndarray, gscale: float
) -> float:
    m = 0.0
    for j in range(R.size):
        if not fixed[j]:
            m += R[j] * R[j]
    for c in range(active.size):
        if active[c]:
            g = gscale * info[c, 0]
            m += g * g
    return 0.5 * m


@compiled
def _newton(
    lengths: np.ndarray,
    base_offset: float,
    k: np.ndarray,
    kc: np.ndarray,
    mv: np.ndarray,
    loads: np.ndarray,
    contacts: np.ndarray,
    lf: float,
    theta: np.ndarray,
    lam: np.ndarray,
    active: np.ndarray,
    rtol: float,
    atol: float,
    gtol: float,
    max_iter: int,
    max_step: float,
    gscale: float,
    R: np.ndarray,
    Q: np.ndarray,
    T: np.ndarray,
    G: np.ndarray,
    info: np.ndarray,
    fixed: np.ndarray,
    fresh: bool,
) -> tuple[int, int]:
    """Newton with backtracking line search on one active set; theta, lam, active updated in place.

    ``fresh``: R, Q, T, G and info already hold the assembly at theta (with its tangent).
    Returns (status, iterations).  Status _EVENT: an open contact's gap would have turned
    negative along the step; the step was cut at the contact and the contact closed.
    """
    n = lengths.size
    nc = contacts.shape[0]
    Rt = np.empty(n)
    Qt = np.empty(n)
    Tt = np.empty((n, n))
    Gt = np.empty((nc, n))
    it_info = np.empty((nc, INFO_COLS))
    th_try = np.empty(n)
    lam_try = np.empty(nc)
    idx = np.empty(nc, dtype=np.int64)
    th_s = np.empty(n)
    Rs = np.empty(n)
    Qs = np.empty(n)
    s_info = np.empty((nc, INFO_COLS))
    prev_g = np.empty(nc)
    total = lengths.sum() + base_offset
    yes = n >= 0  # run-time True/False (see contact_eval)
    no = n < 0
    reach = np.empty(n)  # arc length from joint j to the tip: bounds the motion of distal points
    acc = 0.0
    for j in range(n - 1, -1, -1):
        acc += lengths[j]
        reach[j] = acc
    # R, Q, T, G, info already evaluated at theta (the accepted trial of the line search, which
    # is assembled with its tangent: the next iteration does not assemble the same state again)
    current = fresh
    for it in range(max_iter + 1):
        if not current:
            assemble(
                lengths,
                base_offset,
                k,
                kc,
                mv,
                loads,
                contacts,
                lf,
                theta,
                lam,
                active,
                yes,
                R,
                Q,
                T,
                G,
                info,
            )
        current = False
        _free_joints(k, T, G, active, Q, fixed)
        for j in range(n):
            if fixed[j]:
                theta[j] = 0.0
        # convergence (relative to the largest torque in play, plus an absolute floor)
        ts = 0.0
        rmax = 0.0
        for j in range(n):
            ts = max(ts, abs(spring_moment(k, kc, theta, j)), abs(Q[j]))
            if not fixed[j] or Q[j] != 0.0:  # a held joint with a load is not in equilibrium
                rmax = max(rmax, abs(R[j]))
        gmax = 0.0
        na = 0
        for c in range(nc):
            if active[c]:
                gmax = max(gmax, abs(info[c, 0]))
                idx[na] = c
                na += 1
        if not (np.isfinite(rmax) and np.isfinite(gmax)):
            return STATUS_NOT_FINITE, it
        if rmax <= atol + rtol * ts and gmax <= gtol:
            return STATUS_CONVERGED, it
        if it == max_iter:
            return STATUS_MAX_ITER, it
        m = n + na
        A = np.zeros((m, m))
        rhs = np.empty(m)
        for j in range(n):
            if fixed[j]:
                A[j, j] = 1.0
                rhs[j] = 0.0
                continue
            for i in range(n):
                A[j, i] = T[j, i]
            for a in range(na):
                A[j, n + a] = -G[idx[a], j]
            rhs[j] = -R[j]
        for a in range(na):
            c = idx[a]
            for i in range(n):
                A[n + a, i] = gscale * G[c, i]
            rhs[n + a] = -gscale * info[c, 0]
        d, ok = lu_solve(A, rhs, 1e-14, yes, yes)  # A, rhs: this iteration's scratch
        if not ok:
            return STATUS_SINGULAR, it
        big = 0.0
        for j in range(n):
            big = max(big, abs(d[j]))
        if not np.isfinite(big) or big == 0.0:
            # no step although not converged: only held joints carry a residual (a loaded free
            # hinge with nothing yet to resist it): singular
            return STATUS_SINGULAR, it
        if big > max_step:
            f = max_step / big
            for i in range(m):
                d[i] *= f
        merit0 = _merit(R, info, active, fixed, gscale)
        alpha = 1.0
        sampled = False
        while True:
            for j in range(n):
                th_try[j] = theta[j] + alpha * d[j]
            for c in range(nc):
                lam_try[c] = lam[c]
            for a in range(na):
                lam_try[idx[a]] = lam[idx[a]] + alpha * d[n + a]
            assemble(
                lengths,
                base_offset,
                k,
                kc,
                mv,
                loads,
                contacts,
                lf,
                th_try,
                lam_try,
                active,
                yes,
                Rt,
                Qt,
                Tt,
                Gt,
                it_info,
            )
            # an open contact must not be passed through: cut the step where it closes
            hit = -1
            lo = 0.0
            hi = alpha
            glo = 0.0
            ghi = 0.0
            for c in range(nc):
                if not active[c] and it_info[c, 0] < -gtol and info[c, 0] >= -gtol:
                    hit = c
                    glo = info[c, 0]
                    ghi = it_info[c, 0]
                    break
            if hit < 0 and nc > na:
                # no chain point moves farther than alpha * B along the step: if that exceeds the
                # smallest open gap, sample the step so that an obstacle is not jumped over
                gmin = np.inf
                for c in range(nc):
                    if not active[c] and info[c, 0] >= -gtol:
                        gmin = min(gmin, info[c, 0])
                bound = 0.0
                for j in range(n):
                    bound += abs(d[j]) * reach[j]
                if alpha * bound > gmin:
                    sampled = True
                    msub = int(min(16.0, np.ceil(alpha * bound / max(gmin, 1e-3 * total))))
                    a_prev = 0.0
                    for c in range(nc):
                        prev_g[c] = info[c, 0]
                    for sidx in range(1, msub):
                        a_s = alpha * sidx / msub
                        for j in range(n):
                            th_s[j] = theta[j] + a_s * d[j]
                        for a in range(na):
                            lam_try[idx[a]] = lam[idx[a]] + a_s * d[n + a]
                        assemble(
                            lengths,
                            base_offset,
                            k,
                            kc,
                            mv,
                            loads,
                            contacts,
                            lf,
                            th_s,
                            lam_try,
                            active,
                            no,
                            Rs,
                            Qs,
                            Tt,
                            Gt,
                            s_info,
                        )
                        for c in range(nc):
                            if not active[c] and prev_g[c] >= -gtol and s_info[c, 0] < -gtol:
                                hit = c
                                lo = a_prev
                                hi = a_s
                                glo = prev_g[c]
                                ghi = s_info[c, 0]
                                break
                        if hit >= 0:
                            break
                        a_prev = a_s
                        for c in range(nc):
                            prev_g[c] = s_info[c, 0]
            if hit >= 0:
                # Illinois regula falsi on the gap along the step: stop on the feasible side
                # within a small fraction of the step's penetration (Newton then closes it exactly)
                etol = max(gtol, 1e-6 * (glo - ghi))
                side = 0
                for _ in range(60):
                    if glo <= etol or hi - lo <= 1e-14 * alpha:
                        break
                    mid = lo + (hi - lo) * glo / (glo - ghi)
                    if not (lo < mid < hi):
                        mid = 0.5 * (lo + hi)
                    for j in range(n):
                        th_try[j] = theta[j] + mid * d[j]
                    for a in range(na):
                        lam_try[idx[a]] = lam[idx[a]] + mid * d[n + a]
                    assemble(
                        lengths,
                        base_offset,
                        k,
                        kc,
                        mv,
                        loads,
                        contacts,
                        lf,
                        th_try,
                        lam_try,
                        active,
                        no,
                        Rt,
                        Qt,
                        Tt,
                        Gt,
                        it_info,
                    )
                    gm = it_info[hit, 0]
                    if gm < 0.0:
                        hi = mid
                        ghi = gm
                        if side == -1:
                            glo *= 0.5
                        side = -1
                    else:
                        lo = mid
                        glo = gm
                        if side == 1:
                            ghi *= 0.5
                        side = 1
                for j in range(n):
                    theta[j] = theta[j] + lo * d[j]
                for a in range(na):
                    lam[idx[a]] = lam[idx[a]] + lo * d[n + a]
                active[hit] = True
                lam[hit] = 0.0
                return _EVENT, it + 1
            mt = _merit(Rt, it_info, active, fixed, gscale)
            if np.isfinite(mt) and mt <= (1.0 - 1e-4 * alpha) * merit0:
                break
            alpha *= 0.5
            if alpha < 1e-10:
                return STATUS_LINE_SEARCH, it
        for j in range(n):
            theta[j] = th_try[j]
        for a in range(na):
            lam[idx[a]] = lam_try[idx[a]]
        if not sampled:
            for j in range(n):
                R[j] = Rt[j]
                Q[j] = Qt[j]
                for i in range(n):
                    T[j, i] = Tt[j, i]
            for c in range(nc):
                for j in range(n):
                    G[c, j] = Gt[c, j]
                for col in range(INFO_COLS):
                    info[c, col] = it_info[c, col]
            current = True
    return STATUS_MAX_ITER, max_iter


#: solver parameter vector layout (``params`` argument of :func:`solve_static`)
P_RTOL, P_ATOL, P_GTOL, P_MAX_ITER, P_MAX_STEP, P_MAX_SWITCH = range(6)


@compiled
def solve_static_coupled(
    lengths: np.ndarray,
    base_offset: float,
    k: np.ndarray,
    kc: np.ndarray,
    mv: np.ndarray,
    loads: np.ndarray,
    contacts: np.ndarray,
    lf: float,
    theta: np.ndarray,
    lam: np.ndarray,
    active: np.ndarray,
    params: np.ndarray,
    R: np.ndarray,
    info: np.ndarray,
    fixed: np.ndarray,
) -> tuple[int, int, int, float]:
    """Quasi-static equilibrium with unilateral contacts (active set over Newton solves).

    Complementarity for each contact: g >= 0, lam >= 0, g lam = 0.  ``theta``, ``lam`` and
    ``active`` are the start and receive the result (in place); ``R`` (N,) the residual, ``info``
    (nc, INFO_COLS) the contact state, ``fixed`` (N,) the indeterminate zero-stiffness joints.
    ``params`` = [rtol, atol, gap_tol, max_iter, max_step, max_switch].  ``k``: the joint
    stiffnesses (the diagonal of K); ``kc``, ``mv``: a coupled chain's dense K and motor vector
    beyond e_1, or empty (see :func:`assemble`).
    Returns (status, iterations, active-set switches, max |R| over the non-fixed joints).
    """
    n = lengths.size
    nc = contacts.shape[0]
    no = n < 0
    rtol = params[P_RTOL]
    atol = params[P_ATOL]
    gtol = params[P_GTOL]
    max_iter = int(params[P_MAX_ITER])
    max_step = params[P_MAX_STEP]
    max_switch = int(params[P_MAX_SWITCH])
    for c in range(nc):
        if not active[c]:
            lam[c] = 0.0
    Q = np.empty(n)
    T = np.empty((n, n))
    G = np.zeros((nc, n))
    for j in range(n):
        fixed[j] = False
    kmax = 0.0
    for j in range(n):
        kmax = max(kmax, k[j])
    total = lengths.sum() + base_offset
    gscale = (kmax if kmax > 0.0 else 1.0) / total
    # a start that already penetrates an open contact closes it straight away
    assemble(
        lengths,
        base_offset,
        k,
        kc,
        mv,
        loads,
        contacts,
        lf,
        theta,
        lam,
        active,
        n >= 0,
        R,
        Q,
        T,
        G,
        info,
    )
    fresh = True  # R, Q, T, G, info are those of the start: Newton need not assemble it again
    for c in range(nc):
        if not active[c] and info[c, 0] < -gtol:
            active[c] = True
            fresh = False
    nit = 0
    switches = 0
    touched = False
    status = STATUS_MAX_ITER
    while True:
        st, it = _newton(
            lengths,
            base_offset,
            k,
            kc,
            mv,
            loads,
            contacts,
            lf,
            theta,
            lam,
            active,
            rtol,
            atol,
            gtol,
            max(0, max_iter - nit),
            max_step,
            gscale,
            R,
            Q,
            T,
            G,
            info,
            fixed,
            fresh,
        )
        fresh = False
        nit += it
        if st == _EVENT:
            switches += 1
            if switches > max_switch:
                status = STATUS_ACTIVE_SET
                break
            continue
        if st == STATUS_SINGULAR and not touched:
            # a loaded free hinge held only by a contact that touches but is still open (a free
            # hub on the load cell at rest): close the touching contacts and try again
            touched = True
            for c in range(nc):
                if not active[c] and info[c, 0] <= gtol:
                    active[c] = True
                    lam[c] = 0.0
                    st = _EVENT
            if st == _EVENT:
                continue
        if st != STATUS_CONVERGED:
            status = st
            break
        # complementarity: release the most negative multiplier, else close the worst gap
        ts = 0.0
        for j in range(n):
            ts = max(ts, abs(Q[j]), abs(spring_moment(k, kc, theta, j)))
        ltol = (atol + rtol * ts) / total
        worst = -1
        wval = 0.0
        for c in range(nc):
            if active[c] and lam[c] < -ltol and lam[c] < wval:
                worst = c
                wval = lam[c]
        if worst >= 0:
            active[worst] = False
            lam[worst] = 0.0
        else:
            wval = 0.0
            for c in range(nc):
                if not active[c] and info[c, 0] < -gtol and info[c, 0] < wval:
                    worst = c
                    wval = info[c, 0]
            if worst >= 0:
                active[worst] = True
                lam[worst] = 0.0
        if worst < 0:
            status = STATUS_CONVERGED
            break
        switches += 1
        if switches > max_switch:
            status = STATUS_ACTIVE_SET
            break
    if status != STATUS_CONVERGED:
        # R, info are those of the last assembly with the last active set; refresh at theta
        assemble(
            lengths,
            base_offset,
            k,
            kc,
            mv,
            loads,
            contacts,
            lf,
            theta,
            lam,
            active,
            no,
            R,
            Q,
            T,
            G,
            info,
        )
    for c in range(nc):
        if not active[c]:
            lam[c] = 0.0
    rn = 0.0
    for j in range(n):
        if fixed[j]:
            R[j] = 0.0
        else:
            rn = max(rn, abs(R[j]))
    return status, nit, switches, rn


@compiled
def residual_and_tangent_coupled(
    lengths: np.ndarray,
    base_offset: float,
    k: np.ndarray,
    kc: np.ndarray,
    mv: np.ndarray,
    loads: np.ndarray,
    contacts: np.ndarray,
    lf: float,
    theta: np.ndarray,
    lam: np.ndarray,
    active: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Evaluate R, Q, T = dR/dtheta, G (contact gradients) and contact info at one state."""
    n = lengths.size
    nc = contacts.shape[0]
    R = np.empty(n)
    Q = np.empty(n)
    T = np.empty((n, n))
    G = np.zeros((nc, n))
    info = np.zeros((nc, INFO_COLS))
    assemble(
        lengths,
        base_offset,
        k,
        kc,
        mv,
        loads,
        contacts,
        lf,
        theta,
        lam,
        active,
        n >= 0,
        R,
        Q,
        T,
        G,
        info,
    )
    return R, Q, T, G, info


#: the coupling arguments of a diagonal chain (numba freezes module-level arrays as constants)
NO_COUPLING = np.zeros((0, 0))
NO_MOTOR_VECTOR = np.zeros(0)


@compiled
def solve_static(
    lengths: np.ndarray,
    base_offset: float,
    k: np.ndarray,
    loads: np.ndarray,
    contacts: np.ndarray,
    lf: float,
    theta: np.ndarray,
    lam: np.ndarray,
    active: np.ndarray,
    params: np.ndarray,
    R: np.ndarray,
    info: np.ndarray,
    fixed: np.ndarray,
) -> tuple[int, int, int, float]:
    """:func:`solve_static_coupled` of a diagonal chain, K = diag(``k``)."""
    out: tuple[int, int, int, float] = solve_static_coupled(
        lengths,
        base_offset,
        k,
        NO_COUPLING,
        NO_MOTOR_VECTOR,
        loads,
        contacts,
        lf,
        theta,
        lam,
        active,
        params,
        R,
        info,
        fixed,
    )
    return out


@compiled
def residual_and_tangent(
    lengths: np.ndarray,
    base_offset: float,
    k: np.ndarray,
    loads: np.ndarray,
    contacts: np.ndarray,
    lf: float,
    theta: np.ndarray,
    lam: np.ndarray,
    active: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`residual_and_tangent_coupled` of a diagonal chain, K = diag(``k``)."""
    return residual_and_tangent_coupled(
        lengths,
        base_offset,
        k,
        NO_COUPLING,
        NO_MOTOR_VECTOR,
        loads,
        contacts,
        lf,
        theta,
        lam,
        active,
    )


@compiled
def generalized_force(
    lengths: np.ndarray,
    base_offset: float,
    loads: np.ndarray,
    contacts: np.ndarray,
    theta: np.ndarray,
    lam: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Q and dQ/dtheta of a load table plus contacts with given multipliers (all treated as
    closed)."""
    n = lengths.size
    nc = contacts.shape[0]
    yes = n >= 0
    phi = np.empty(n)
    cs = np.empty(n)
    sn = np.empty(n)
    o = np.empty((n + 1, 2))
    kinematics(lengths, base_offset, theta, phi, cs, sn, o)
    Q = np.zeros(n)
    dQ = np.zeros((n, n))
    for r in range(loads.shape[0]):
        load_eval(int(loads[r, 0]), loads[r], lengths, phi, cs, sn, 1.0, Q, dQ, yes)
    G = np.zeros((nc, n))
    info = np.zeros((nc, INFO_COLS))
    for c in range(nc):
        contact_eval(
            int(contacts[c, 0]),
            contacts[c],
            lengths,
            phi,
            cs,
            sn,
            o,
            lam[c],
            G[c],
            Q,
            dQ,
            yes,
            info[c],
        )
    return Q, dQ, G, info


def warmup() -> None:
    """Compile (or load from the on-disk cache) every kernel once, outside any hot path."""
    lengths = np.array([0.01, 0.01])
    k = np.array([1.0, 0.5])
    loads = np.array(
        [
            [LOAD_JOINT_TORQUE, 0, 0.0, 0.01, 0.0, 0.0],
            [LOAD_FIXED_FORCE, 1, 0.005, 0.0, -0.1, 0.0],
            [LOAD_FOLLOWER, 1, 0.005, -0.1, 0.0, 0.0],
        ]
    )
    contacts = np.array(
        [
            [
                CONTACT_PLANE,
                1,
                0.005,
                0.0,
                0.05,
                0.0,
                -1.0,
            ],
            [CONTACT_SPHERE, 0, 0.0, 0.015, 0.05, 0.01, 1.0],
        ]
    )
    theta = np.zeros(2)
    lam = np.zeros(2)
    active = np.zeros(2, dtype=np.bool_)
    params = np.array([1e-10, 1e-12, 1e-12, 20.0, 0.5, 4.0])
    solve_static(
        lengths,
        0.0,
        k,
        loads,
        contacts,
        1.0,
        theta.copy(),
        lam.copy(),
        active.copy(),
        params,
        np.empty(2),
        np.empty((2, INFO_COLS)),
        np.empty(2, dtype=np.bool_),
    )
    residual_and_tangent(lengths, 0.0, k, loads, contacts, 1.0, theta, lam, active)
    kc = np.array([[1.0, 0.1], [0.1, 0.5]])
    mv = np.array([0.0, 0.2])
    solve_static_coupled(
        lengths,
        0.0,
        k,
        kc,
        mv,
        loads,
        contacts,
        1.0,
        theta.copy(),
        lam.copy(),
        active.copy(),
        params,
        np.empty(2),
        np.empty((2, INFO_COLS)),
        np.empty(2, dtype=np.bool_),
    )
    residual_and_tangent_coupled(lengths, 0.0, k, kc, mv, loads, contacts, 1.0, theta, lam, active)
    generalized_force(lengths, 0.0, loads, contacts, theta, lam)
