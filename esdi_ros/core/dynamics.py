"""Continuous-time models: the closed loops and their averaged systems.

Right-hand sides for :func:`scipy.integrate.solve_ivp` (signature ``rhs(t, x)``).

Source seeking (Section 4), state x = [q1, q2, v1, v2, eta]:

* :func:`source_seeking_rhs`  eq. (25): m q'' = -kappa q' + f(t), f of eq. (21)/(23),
                              eta' = -omega_h eta + omega_h psi(q)   (eq. 22)
* :func:`averaged_rhs`        eq. (33): m q'' = -kappa q' + c grad psi_bar_M(q),
                              eta' = -omega_h eta + omega_h z_bar_M(q)
* :func:`transformed`         the change of variables eq. (26) and the initial
                              velocity of the transformed system, eq. (37)

Classical extremum seeking (Section 3), state x = [x1, x2, theta_hat, xi, eta, a]:

* :func:`es_rhs`              eq. (6) on the plant eq. (17) with u = -x1 - 4 x2 + theta
* :func:`es_averaged_rhs`     eq. (16) in the time t (not tau = eps delta t):
                              theta'' = -omega_l theta' + k omega_l a^2/2 psi_bar_a'(theta),
                              eta' = -omega_h eta + omega_h z_bar_a(theta); state [theta, theta', eta]
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np

from . import averaging
from .digital import SISO_A, SISO_B, ForceLaw, siso_output_argument
from .fields import Field
from .manifolds import Manifold


def source_seeking_rhs(field: Field, law: ForceLaw, mass: float, damping: float, omega_h: float):
    """rhs(t, x) of eq. (25) with the force law ``law`` (eq. 21 if law.mu == mass, else eq. 23),
    evaluated at every t (the law's zero-order-hold averaging is switched off)."""
    law = replace(law, hold=0.0)

    def rhs(t, x):
        q, v, eta = x[0:2], x[2:4], x[4]
        y = field.psi_point(q)
        f1, f2 = law.force(t, y - eta)
        return np.array([v[0], v[1], (f1 - damping * v[0]) / mass, (f2 - damping * v[1]) / mass,
                         omega_h * (y - eta)])
    return rhs


def averaged_rhs(field: Field, manifold: Manifold, mass: float, damping: float, c: float,
                 omega_h: float, n_tau: int = averaging.N_TAU):
    """rhs(t, x) of the averaged system eq. (33), x = [q1, q2, v1, v2, eta]."""
    def rhs(t, x):
        q, v, eta = x[0:2], x[2:4], x[4]
        g = averaging.grad_psi_bar(field, manifold, q, n_tau)
        z = averaging.z_bar(field, manifold, q, n_tau)
        return np.concatenate([v, (c * g - damping * v) / mass, [omega_h * (z - eta)]])
    return rhs


def transformed(law: ForceLaw, mass: float, damping: float, t, q, v):
    """The change of variables eq. (26) for the dither u_mu = (mu/m) u actually traced
    (eq. 24): q~ = q - u(t/eps) + eps (kappa/m) U(t/eps), and its velocity
    q~' = q' - u'(t/eps)/eps + (kappa/m) u(t/eps) (eq. 37 at t = 0).

    t: (N,) or scalar; q, v: (..., 2).  Returns (q~, q~')."""
    s = law.mu / mass
    tau = law.tau(t)
    m = law.manifold
    q_t = q - s * m.u(tau) + law.epsilon * (damping / mass) * s * m.U(tau)
    v_t = v - s * m.du(tau) / law.epsilon + (damping / mass) * s * m.u(tau)
    return q_t, v_t


def es_rhs(field: Field, epsilon: float, omega_h: float, omega_l: float, k: float,
           amplitude_decay_rate: float = 0.0):
    """rhs(t, x) of eq. (6) for the plant eq. (17), x = [x1, x2, theta_hat, xi, eta, a].
    ``amplitude_decay_rate`` = eps^2 gives the shrinking amplitude a' = -eps^2 a."""
    def rhs(t, x):
        xs, th, xi, eta, a = x[0:2], x[2], x[3], x[4], x[5]
        dith = a * np.sin(epsilon * t)
        y = field.psi_point((siso_output_argument(xs),))
        dx = SISO_A @ xs + SISO_B * (th + dith)
        return np.array([dx[0], dx[1], k * xi, -omega_l * xi + omega_l * (y - eta) * dith,
                         omega_h * (y - eta), -amplitude_decay_rate * a])
    return rhs


def es_averaged_rhs(field: Field, a: float, omega_h: float, omega_l: float, k: float):
    """rhs(t, x) of eq. (16) in the time t, x = [theta, theta', eta]."""
    def rhs(t, x):
        th, dth, eta = x
        g = 0.5 * a * a * averaging.dpsi_bar_1d(field, a, th)
        return np.array([dth, -omega_l * dth + k * omega_l * g,
                         omega_h * (averaging.z_bar_1d(field, a, th) - eta)])
    return rhs
