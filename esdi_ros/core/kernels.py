"""The digital loop's updates, each written once, as scalar kernels.

Every formula that a step of the node graph evaluates lives here and nowhere else:

=========================  ==============================================================
kernel                     update
=========================  ==============================================================
:func:`plant_step`         exact zero-order-hold step of m q'' = -kappa q' + f (eq. 20)
:func:`highpass_step`      exact step of eta' = -omega_h eta + omega_h y (eq. 22)
:func:`psi`, :func:`grad`  the signal field psi and its gradient, every field type
:func:`series_point`       a dither curve u (or u', u'', U) at one tau, every manifold
:func:`dither_terms`       the known functions of time of eq. (21) / (23), both hold modes
:func:`force`              f = mu/eps^2 u'' + c T/A (y - eta) |u'| nu from those terms
:func:`siso_step`          exact step of the closed loop x' = A x + B theta (eq. 17)
:func:`siso_output`        the argument s = x1 + 3 x2 of the output y = psi(s) (eq. 17)
:func:`es_theta`           theta = theta_hat + a sin(eps t) (eq. 6a)
:func:`es_step`            the filters of eqs. (6b, 6c) and the amplitude a' = -r a
=========================  ==============================================================

plus loops built only from them: :func:`ss_run` (the source-seeking graph, one
trajectory, every sample stored), :func:`es_run` (the classical graph), :func:`ss_batch`
(many source-seeking trajectories, only the orbit sums kept) and the array maps
:func:`psi_points`, :func:`grad_points`, :func:`series_points`.

One source, two ways to run it.  This module is plain Python on floats (it imports only
``math``) and is what the nodes call, once per message: a node process never loads a
compiler (a warm start costs nothing extra; README).  :mod:`esdi_ros.core.compiled`
compiles the *same functions* with numba (no ``fastmath``: IEEE arithmetic in the order
written, no fused multiply-add, and ``math.cos``/``sin``/``exp`` are the C library's, as
in CPython), and ``esdi simulate`` and the batch run the compiled loops.  Both
therefore compute the same bits: ``test/test_kernels.py`` checks interpreted ==
compiled for every kernel and loop, and ``test/test_compose.py`` a lockstep run of the
graph == ``esdi simulate``.

Data layout (packed once by the objects that own the parameters; tuples of floats for
the interpreted calls, float64 arrays for the compiled ones -- the same numbers):

* a field is ``(kind, p)``: ``kind`` one of :data:`PAPER_EQ36`, :data:`GAUSSIANS`,
  :data:`POLYNOMIAL`, :data:`GRID` (:meth:`esdi_ros.core.fields.Field.kernel`; layouts in
  :func:`psi`; a GRID's p holds its B-spline coefficients, :func:`grid_point`);
* a manifold is ``(kw, cr, ci)``: the wavenumbers k (K floats) and the real and
  imaginary parts of c_k (i k)^n for n = -1, 0, 1, 2, flat (4 K floats, row n + 1 first),
  so that ``row`` n + 1 gives the n-th derivative of u (n = -1: the antiderivative U of
  eq. 26) (:meth:`esdi_ros.core.manifolds.Manifold.kernel`);
* a force law is ``lp`` = [eps, phase, mu, hold, gain, orientation]
  (:meth:`esdi_ros.core.digital.ForceLaw.kernel`);
* the plant's step is ``pc`` = [e^{-kappa h/m}, phi1, phi2, 1/m]
  (:attr:`esdi_ros.core.digital.PlantStep.coefficients`); the classical loop's ``sc``
  and ``ec`` are in :func:`siso_step` and :func:`es_step`.
"""
import math
import sys

#: field kinds (:meth:`esdi_ros.core.fields.Field.kernel`)
PAPER_EQ36, GAUSSIANS, POLYNOMIAL, GRID = 0, 1, 2, 3

#: a GRID field's header: p[0:GRID_HEADER] = [nx, ny, x0, y0, resolution, outside, outside_value]
GRID_HEADER = 7
#: cells by which a position may pass a GRID field's edge and still count as inside (rounding)
GRID_SLACK = 1e-9
#: a GRID field's ``outside`` codes (p[5]): NaN (the caller reports), clamp, a constant value
OUTSIDE_ERROR, OUTSIDE_CLAMP, OUTSIDE_VALUE = 0, 1, 2

#: rows of a manifold's coefficients (:func:`series_point`): U, u, u', u''
ROW_U, ROW_u, ROW_du, ROW_ddu = 0, 1, 2, 3


# --- the plant and the filters (exact holds, module docstring of core/digital.py) ------

def plant_step(q1, q2, v1, v2, f1, f2, pc):
    """(q, v) at t + h from (q, v) at t under the force f held over [t, t + h):
    q + phi1 v + phi2 f/m, e^{-kappa h/m} v + phi1 f/m (eq. 20), pc = [decay, phi1, phi2, 1/m]."""
    g1 = f1 * pc[3]
    g2 = f2 * pc[3]
    return (q1 + pc[1] * v1 + pc[2] * g1, q2 + pc[1] * v2 + pc[2] * g2,
            pc[0] * v1 + pc[1] * g1, pc[0] * v2 + pc[1] * g2)


def highpass_step(eta, y, decay):
    """eta_{k+1} = decay eta_k + (1 - decay) y_k, exact for eq. (22) with y held,
    decay = e^{-omega_h h}; the filter's output at t_k is y_k - eta_k."""
    return decay * eta + (1.0 - decay) * y


# --- the signal field psi ----------------------------------------------------------------

def psi(kind, p, x1, x2):
    """psi(x1, x2) of the field (kind, p); 1-D fields ignore x2.

    PAPER_EQ36, p = [base, ripple, k, length] (eq. 36):
        (base + ripple (cos k x1 + cos k x2)) exp(-(x1^2 + x2^2) / length^2)
    GAUSSIANS, p = [n, dim, a_1..a_n, centres (n x dim, row-major), w_1..w_n]:
        sum_i a_i exp(-|x - c_i|^2 / (2 w_i^2))
    POLYNOMIAL, p = [c_0, .., c_d]: sum_j c_j x1^j (Horner, eq. 18 by default).
    GRID, p = [header (GRID_HEADER floats), coefficients]: a uniform bicubic B-spline
        (:func:`grid_point`, :mod:`esdi_ros.core.gridmaps`)."""
    if kind == GRID:
        v, _, _ = grid_point(p, x1, x2, 0)
        return v
    if kind == PAPER_EQ36:
        k = p[2]
        return ((p[0] + p[1] * (math.cos(k * x1) + math.cos(k * x2)))
                * math.exp(-(x1 * x1 + x2 * x2) / (p[3] * p[3])))
    if kind == GAUSSIANS:
        n, dim = int(p[0]), int(p[1])
        total = 0.0
        for i in range(n):
            w = p[2 + n + n * dim + i]
            d1 = x1 - p[2 + n + i * dim]
            r2 = d1 * d1
            if dim == 2:
                d2 = x2 - p[3 + n + i * dim]
                r2 += d2 * d2
            total += p[2 + i] * math.exp(-r2 / (2.0 * w * w))
        return total
    acc = p[len(p) - 1]
    for j in range(len(p) - 2, -1, -1):
        acc = p[j] + acc * x1
    return acc


def grad(kind, p, x1, x2):
    """grad psi at (x1, x2) of the field (kind, p) (see :func:`psi`); 1-D fields: (psi', 0)."""
    if kind == GRID:
        _, g1, g2 = grid_point(p, x1, x2, 1)
        return g1, g2
    if kind == PAPER_EQ36:
        k, s = p[2], 2.0 / (p[3] * p[3])
        env = math.exp(-(x1 * x1 + x2 * x2) / (p[3] * p[3]))
        amp = p[0] + p[1] * (math.cos(k * x1) + math.cos(k * x2))
        return ((-p[1] * k * math.sin(k * x1) - s * x1 * amp) * env,
                (-p[1] * k * math.sin(k * x2) - s * x2 * amp) * env)
    if kind == GAUSSIANS:
        n, dim = int(p[0]), int(p[1])
        g1 = 0.0
        g2 = 0.0
        for i in range(n):
            w = p[2 + n + n * dim + i]
            d1 = x1 - p[2 + n + i * dim]
            d2 = x2 - p[3 + n + i * dim] if dim == 2 else 0.0
            e = p[2 + i] * math.exp(-(d1 * d1 + d2 * d2) / (2.0 * w * w)) / (w * w)
            g1 -= e * d1
            g2 -= e * d2
        return g1, g2
    d = len(p) - 1
    acc = d * p[d]
    for j in range(d - 1, 0, -1):
        acc = j * p[j] + acc * x1
    return (acc if d > 0 else 0.0), 0.0


def grid_row(p, k, w0, w1, w2, w3):
    """w0 p[k] + w1 p[k + 1] + w2 p[k + 2] + w3 p[k + 3]: four coefficients of one row."""
    return w0 * p[k] + w1 * p[k + 1] + w2 * p[k + 2] + w3 * p[k + 3]


def grid_point(p, x1, x2, deriv):
    """(psi, 0, 0) (deriv = 0) or (0, dpsi/dx1, dpsi/dx2) (deriv = 1) of a GRID field.

    p = [nx, ny, x0, y0, h, outside, outside_value, c]: nx x ny data nodes at
    (x0 + i h, y0 + j h), c the B-spline coefficients on the (nx + 2) x (ny + 2) nodes
    i, j = -1 .. n (row-major, row j + 1 first), so that

        psi(x) = sum_{i, j} c_ij B((x1 - x0)/h - i) B((x2 - y0)/h - j),

    B the cubic B-spline: a C^2 piecewise cubic with exact derivatives.  A point of
    the cell [i, i + 1] x [j, j + 1] (the last cell closed) uses the 4 x 4 coefficients
    i - 1 .. i + 2, j - 1 .. j + 2 with the weights of B at t - 1, t, t + 1, t + 2,
    t in [0, 1] the offset in the cell.  Outside [x0, x0 + (nx - 1) h] x [y0, y0 +
    (ny - 1) h] by more than GRID_SLACK cells (rounding of the coordinates; within it the
    edge cell's cubic continues) or for a NaN position: outside = OUTSIDE_ERROR gives NaN in all three
    entries (the callers report the position and the extent), OUTSIDE_CLAMP evaluates
    at the nearest point of the grid (the derivative across the edge is then 0),
    OUTSIDE_VALUE gives (outside_value, 0, 0)."""
    nx, ny, h = int(p[0]), int(p[1]), p[4]
    u = (x1 - p[2]) / h
    v = (x2 - p[3]) / h
    nan = math.nan
    if u != u or v != v:
        return nan, nan, nan
    gu = 1.0
    gv = 1.0
    if not (-GRID_SLACK <= u <= nx - 1.0 + GRID_SLACK and -GRID_SLACK <= v <= ny - 1.0 + GRID_SLACK):
        mode = p[5]
        if mode == OUTSIDE_VALUE:
            return (p[6] if deriv == 0 else 0.0), 0.0, 0.0
        if mode != OUTSIDE_CLAMP:
            return nan, nan, nan
        if u < 0.0:
            u, gu = 0.0, 0.0
        elif u > nx - 1.0:
            u, gu = nx - 1.0, 0.0
        if v < 0.0:
            v, gv = 0.0, 0.0
        elif v > ny - 1.0:
            v, gv = ny - 1.0, 0.0
    i = max(min(int(math.floor(u)), nx - 2), 0)
    j = max(min(int(math.floor(v)), ny - 2), 0)
    t = u - i
    s = v - j
    t2, s2 = t * t, s * s
    a = 1.0 - t
    b = 1.0 - s
    # B(t + 1), B(t), B(t - 1), B(t - 2) for the nodes i - 1 .. i + 2 (and likewise in s)
    wu0, wu1, wu2, wu3 = (a * a * a / 6.0, (3.0 * t2 * t - 6.0 * t2 + 4.0) / 6.0,
                          (-3.0 * t2 * t + 3.0 * t2 + 3.0 * t + 1.0) / 6.0, t2 * t / 6.0)
    wv0, wv1, wv2, wv3 = (b * b * b / 6.0, (3.0 * s2 * s - 6.0 * s2 + 4.0) / 6.0,
                          (-3.0 * s2 * s + 3.0 * s2 + 3.0 * s + 1.0) / 6.0, s2 * s / 6.0)
    stride = nx + 2
    k = GRID_HEADER + j * stride + i          # coefficient (i - 1, j - 1): padded index (i, j)
    if deriv == 0:
        return (wv0 * grid_row(p, k, wu0, wu1, wu2, wu3)
                + wv1 * grid_row(p, k + stride, wu0, wu1, wu2, wu3)
                + wv2 * grid_row(p, k + 2 * stride, wu0, wu1, wu2, wu3)
                + wv3 * grid_row(p, k + 3 * stride, wu0, wu1, wu2, wu3)), 0.0, 0.0
    du0, du1, du2, du3 = -0.5 * a * a, 1.5 * t2 - 2.0 * t, -1.5 * t2 + t + 0.5, 0.5 * t2
    dv0, dv1, dv2, dv3 = -0.5 * b * b, 1.5 * s2 - 2.0 * s, -1.5 * s2 + s + 0.5, 0.5 * s2
    g1 = 0.0
    g2 = 0.0
    for r in range(4):
        kr = k + r * stride
        wr = wv0 if r == 0 else wv1 if r == 1 else wv2 if r == 2 else wv3
        dr = dv0 if r == 0 else dv1 if r == 1 else dv2 if r == 2 else dv3
        g1 += wr * grid_row(p, kr, du0, du1, du2, du3)
        g2 += dr * grid_row(p, kr, wu0, wu1, wu2, wu3)
    return 0.0, gu * g1 / h, gv * g2 / h


def psi_points(kind, p, x1, x2, out):
    """out[i] = psi(x1[i], x2[i]) for every point (N,); x2 zeros for a 1-D field."""
    for i in range(len(x1)):
        out[i] = psi(kind, p, x1[i], x2[i])


def grad_points(kind, p, x1, x2, out):
    """out[i] = grad psi(x1[i], x2[i]) for every point (N,); out (N, 2)."""
    for i in range(len(x1)):
        g1, g2 = grad(kind, p, x1[i], x2[i])
        out[i, 0] = g1
        out[i, 1] = g2


# --- the dither curve u and the force law ----------------------------------------------

def series_pair(kw, cr, ci, ra, rb, tau):
    """The sums of :func:`series_point` for the rows ``ra`` and ``rb`` at the same tau,
    sharing each cos(k tau), sin(k tau): (xa, ya, xb, yb)."""
    xa = 0.0
    ya = 0.0
    xb = 0.0
    yb = 0.0
    n = len(kw)
    for j in range(n):
        a = kw[j] * tau
        c, s = math.cos(a), math.sin(a)
        r, i = cr[ra * n + j], ci[ra * n + j]
        xa += r * c - i * s
        ya += r * s + i * c
        r, i = cr[rb * n + j], ci[rb * n + j]
        xb += r * c - i * s
        yb += r * s + i * c
    return xa, ya, xb, yb


def series_point(kw, cr, ci, row, tau):
    """sum_k c_k (i k)^n exp(i k tau) as (real, imag), n = row - 1: u (row 1), u' (2),
    u'' (3), U (0) at one tau (Fourier series of :mod:`esdi_ros.core.manifolds`)."""
    x, y, _, _ = series_pair(kw, cr, ci, row, row, tau)
    return x, y


def series_points(kw, cr, ci, row, tau, out):
    """out[i] = series_point(.., tau[i]) for every tau (N,); out (N, 2)."""
    for i in range(len(tau)):
        x, y = series_point(kw, cr, ci, row, tau[i])
        out[i, 0] = x
        out[i, 1] = y


def dither_pair(lp, kw, cr, ci, t):
    """The two rows of the dither curve that the force law needs at tau = t/eps + phase,
    lp = [eps, phase, mu, hold, gain, orientation]: (u'(tau), u(tau)) when hold > 0,
    (u''(tau), u'(tau)) when hold = 0, as four floats (:func:`series_pair`)."""
    tau = t / lp[0] + lp[1]
    if lp[3] == 0.0:
        return series_pair(kw, cr, ci, ROW_ddu, ROW_du, tau)
    return series_pair(kw, cr, ci, ROW_du, ROW_u, tau)


def dither_combine(lp, a1, a2, b1, b2, c1, c2, d1, d2):
    """(ff1, ff2, n1, n2) of eq. (21) from the :func:`dither_pair` (a, b) at t and (c, d) at
    the end t1 of the hold (unused when hold = 0):

    * hold = 0: the feedforward mu/eps^2 u''(tau) and the boundary factor |u'| nu =
      orientation (u2', -u1') at tau;
    * hold h > 0: their exact means over [t, t1), t1 = t + h: mu (u'(tau1) - u'(tau)) / (eps h)
      and the rotated (u(tau1) - u(tau)) eps / h (:class:`esdi_ros.core.digital.ForceLaw`)."""
    eps, mu, h, o = lp[0], lp[2], lp[3], lp[5]
    if h == 0.0:
        g = mu / (eps * eps)
        return g * a1, g * a2, o * b2, -o * b1
    g = mu / (eps * h)
    r = eps / h
    e1 = r * (d1 - b1)
    e2 = r * (d2 - b2)
    return g * (c1 - a1), g * (c2 - a2), o * e2, -o * e1


def dither_terms(lp, kw, cr, ci, t, t1):
    """:func:`dither_combine` of the pairs at t and t1 (the hold [t, t1); t1 unused when
    hold = 0).  A digital loop at sample k passes t = k h and t1 = (k + 1) h, so that the
    pair at t1 is bit for bit the pair of the next sample, which the loop kernels reuse."""
    a1, a2, b1, b2 = dither_pair(lp, kw, cr, ci, t)
    if lp[3] == 0.0:
        return dither_combine(lp, a1, a2, b1, b2, 0.0, 0.0, 0.0, 0.0)
    c1, c2, d1, d2 = dither_pair(lp, kw, cr, ci, t1)
    return dither_combine(lp, a1, a2, b1, b2, c1, c2, d1, d2)


def force(ff1, ff2, n1, n2, gain, y_hp, scale):
    """f = scale ff + (gain y_hp / scale) nrm from :func:`dither_terms`, gain = c T/A(M)
    (eq. 21; ``scale`` applies the law to the curve scale u, area scale^2 A; 1 for one run)."""
    g = gain * y_hp / scale
    return scale * ff1 + g * n1, scale * ff2 + g * n2


# --- classical extremum seeking (Section 3) -----------------------------------------------

def siso_step(x1, x2, theta, sc):
    """x_{k+1} = Phi x_k + Gamma theta_k, exact for eq. (17) with u = -x1 - 4 x2 + theta
    held, sc = [Phi11, Phi12, Phi21, Phi22, Gamma1, Gamma2]."""
    return (x1 * sc[0] + x2 * sc[1] + theta * sc[4],
            x1 * sc[2] + x2 * sc[3] + theta * sc[5])


def siso_output(x1, x2):
    """s = x1 + 3 x2: the output of eq. (17) is y = psi(s) (psi of eq. 18)."""
    return x1 + 3.0 * x2


def es_theta(t, theta_hat, a, eps):
    """theta = theta_hat + a sin(eps t), the set-point of eq. (6a)."""
    return theta_hat + a * math.sin(eps * t)


def es_step(t, theta_hat, xi, a, y_hp, ec):
    """(theta_hat, xi, a) at t + h: w = (y - eta) a sin(eps t) held over the step,
    xi' = -omega_l xi + omega_l w, theta_hat' = k xi (eqs. 6b, 6c) exactly, and
    a' = -r a; ec = [eps, omega_l, k, e^{-omega_l h}, phi1, phi2, e^{-r h}]."""
    g = ec[1] * (y_hp * a * math.sin(ec[0] * t))
    return (theta_hat + ec[2] * (ec[4] * xi + ec[5] * g), ec[3] * xi + ec[4] * g, a * ec[6])


# --- the loops ---------------------------------------------------------------------------

def ss_run(h, state, pc, hp_decay, fkind, fp, lp, kw, cr, ci, noise, out):
    """The source-seeking graph for out.shape[0] samples from ``state`` = [q1, q2, v1, v2,
    eta] (updated in place to the state after the last step).  Per sample k, in the
    graph's order: y = psi(q) + noise[k] (sensor; no noise if noise is empty), the
    filter's eta and y - eta (highpass), f from dither_terms(k h, (k + 1) h) (controller:
    the pair at (k + 1) h is kept for sample k + 1, the same bits), then plant_step and
    highpass_step.  out[k] = [q1, q2, v1, v2, y, eta, f1, f2]."""
    q1, q2, v1, v2, eta = state[0], state[1], state[2], state[3], state[4]
    noisy = len(noise) > 0
    gain = lp[4]
    a1, a2, b1, b2 = dither_pair(lp, kw, cr, ci, 0 * h)
    for k in range(out.shape[0]):
        y = psi(fkind, fp, q1, q2)
        if noisy:
            y += noise[k]
        c1, c2, d1, d2 = dither_pair(lp, kw, cr, ci, (k + 1) * h)
        ff1, ff2, n1, n2 = dither_combine(lp, a1, a2, b1, b2, c1, c2, d1, d2)
        a1, a2, b1, b2 = c1, c2, d1, d2
        f1, f2 = force(ff1, ff2, n1, n2, gain, y - eta, 1.0)
        o = out[k]
        o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7] = q1, q2, v1, v2, y, eta, f1, f2
        q1, q2, v1, v2 = plant_step(q1, q2, v1, v2, f1, f2, pc)
        eta = highpass_step(eta, y, hp_decay)
    state[0], state[1], state[2], state[3], state[4] = q1, q2, v1, v2, eta


def es_run(h, state, sc, ec, hp_decay, fkind, fp, out):
    """The classical graph for out.shape[0] samples from ``state`` = [x1, x2, theta_hat,
    xi, a, eta] (updated in place).  Per sample k: y = psi(x1 + 3 x2) (siso_plant),
    eta and y - eta (highpass), theta = es_theta, then es_step, siso_step, highpass_step.
    out[k] = [x1, x2, y, eta, theta, theta_hat, xi, a]."""
    x1, x2, th, xi, a, eta = state[0], state[1], state[2], state[3], state[4], state[5]
    for k in range(out.shape[0]):
        t = k * h
        y = psi(fkind, fp, siso_output(x1, x2), 0.0)
        theta = es_theta(t, th, a, ec[0])
        o = out[k]
        o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7] = x1, x2, y, eta, theta, th, xi, a
        th, xi, a = es_step(t, th, xi, a, y - eta, ec)
        x1, x2 = siso_step(x1, x2, theta, sc)
        eta = highpass_step(eta, y, hp_decay)
    state[0], state[1], state[2], state[3], state[4], state[5] = x1, x2, th, xi, a, eta


def ss_batch(k0, k1, h, start, x, scale, pc, acc, acc2, hp_decay, fkind, fp, lp, kw,
             cr, ci, terms):
    """Samples k0 .. k1-1 of B source-seeking trajectories (no noise), in place.

    x (B, 5) holds [q1, q2, v1, v2, eta] per trajectory; for k >= start the orbit sums
    acc += q and acc2 += |q|^2 are kept (:func:`esdi_ros.core.simulate.run_batch`).
    The dither terms (the same for every trajectory) are computed once per sample
    into ``terms`` (T, 4), T samples at a time (reusing each sample's pair at t_{k+1} as
    the next one's, as :func:`ss_run` does); each trajectory then runs those T
    samples with its state in registers.  Every trajectory does the arithmetic of
    :func:`ss_run` (scale 1 gives its bits), whatever the chunk it is computed in."""
    gain = lp[4]
    block = terms.shape[0]
    for b0 in range(k0, k1, block):
        b1 = min(k1, b0 + block)
        a1, a2, a3, a4 = dither_pair(lp, kw, cr, ci, b0 * h)
        for j in range(b1 - b0):
            c1, c2, c3, c4 = dither_pair(lp, kw, cr, ci, (b0 + j + 1) * h)
            t1, t2, t3, t4 = dither_combine(lp, a1, a2, a3, a4, c1, c2, c3, c4)
            a1, a2, a3, a4 = c1, c2, c3, c4
            terms[j, 0], terms[j, 1], terms[j, 2], terms[j, 3] = t1, t2, t3, t4
        for b in range(x.shape[0]):
            q1, q2, v1, v2, eta = x[b, 0], x[b, 1], x[b, 2], x[b, 3], x[b, 4]
            s = scale[b]
            a1, a2, a3 = acc[b, 0], acc[b, 1], acc2[b]
            for j in range(b1 - b0):
                if b0 + j >= start:
                    a1 += q1
                    a2 += q2
                    a3 += q1 * q1 + q2 * q2
                y = psi(fkind, fp, q1, q2)
                f1, f2 = force(terms[j, 0], terms[j, 1], terms[j, 2], terms[j, 3], gain, y - eta, s)
                q1, q2, v1, v2 = plant_step(q1, q2, v1, v2, f1, f2, pc)
                eta = highpass_step(eta, y, hp_decay)
            x[b, 0], x[b, 1], x[b, 2], x[b, 3], x[b, 4] = q1, q2, v1, v2, eta
            acc[b, 0], acc[b, 1], acc2[b] = a1, a2, a3


def forces(lp, kw, cr, ci, t, y_hp, out):
    """out[i] = force(*dither_terms(.., t[i], t[i] + hold), gain, y_hp[i], 1) for every t (N,);
    out (N, 2)."""
    for i in range(len(t)):
        ff1, ff2, n1, n2 = dither_terms(lp, kw, cr, ci, t[i], t[i] + lp[3])
        f1, f2 = force(ff1, ff2, n1, n2, lp[4], y_hp[i], 1.0)
        out[i, 0] = f1
        out[i, 1] = f2


def dither_terms_points(lp, kw, cr, ci, t, out):
    """out[i] = dither_terms(.., t[i], t[i] + hold) for every t (N,); out (N, 4)."""
    for i in range(len(t)):
        a, b, c, d = dither_terms(lp, kw, cr, ci, t[i], t[i] + lp[3])
        out[i, 0], out[i, 1], out[i, 2], out[i, 3] = a, b, c, d


def es_thetas(t, theta_hat, a, eps, out):
    """out[i] = es_theta(t[i], theta_hat[i], a[i], eps) for every sample (N,)."""
    for i in range(len(t)):
        out[i] = es_theta(t[i], theta_hat[i], a[i], eps)


# --- which implementation evaluates an array -----------------------------------------------

#: arrays of at most this many evaluations (a few ms interpreted) use the interpreted kernels, unless the compiled
#: ones are loaded already: a process that evaluates a few points (a node drawing its
#: dither marker) never starts the compiler; the bits are the same either way
SMALL = 4096


def impl(n: int):
    """The module whose kernels should evaluate ``n`` points: this one (interpreted) for
    n <= :data:`SMALL` while :mod:`esdi_ros.core.compiled` is not loaded, else that one."""
    compiled = sys.modules.get('esdi_ros.core.compiled')
    if compiled is None and n > SMALL:
        from . import compiled
    return compiled or sys.modules[__name__]


def run_points(name: str, n: int, *args) -> None:
    """Call the array map ``name`` (its last argument the output array) for n points with
    the implementation :func:`impl` picks; the interpreted one gets the input arrays as
    lists of Python floats (numpy scalars would make it several times slower)."""
    module = impl(n)
    if module is sys.modules[__name__]:
        args = [a.tolist() if hasattr(a, 'tolist') else a for a in args[:-1]] + [args[-1]]
    getattr(module, name)(*args)
