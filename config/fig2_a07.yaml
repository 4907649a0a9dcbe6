# Paper Section 3.3, Fig. 2 (right): classical extremum seeking, eq. (6), on the plant
# eq. (17) with the feedback u = -x1 - 4 x2 + theta; steady-state map psi of eq. (18).
#
# Parameters, eq. (7): omega_h = eps delta omega_H', omega_l = eps delta omega_L',
# k = eps delta K'.  The paper takes omega_H' = omega_L' = K' = 1, delta = 1 and
# eps = 1/100, so omega_h = omega_l = k = 0.01 (in 1/s) and the dither a sin(eps t)
# has the period 2 pi / eps = 628.3 s.
#
# Initial values (Section 3.3): x(0) = 0, theta_hat(0) = -1, xi(0) = 0 and
# eta(0) = y(0) = psi(x1(0) + 3 x2(0)) = psi(0) = 10.
#
# Sample period h = 0.1 s (sample_rate 10 Hz).  The closed loop of eq. (17) under
# u = -x1 - 4 x2 + theta has the double eigenvalue -2 (time constant 0.5 s) and is stepped
# exactly under the held set-point theta; the dither period is 2 pi / eps = 628 s, i.e.
# 6283 samples per period and 5 per plant time constant.  The only error is the hold
# (first order in h): the digital theta_hat differs from solve_ivp of eq. (6) by at most
# 0.019, 0.011 and 0.0042 over 6000 s at h = 0.4, 0.25 and 0.1 s (a = 0.7, measured;
# test_paper_section3.py checks < 0.01 at h = 0.1 s), small against the 0.02 tolerance of
# the outcome tests.  The loader allows h <= 0.5 s (20 samples per 20 / 2 s).
#
# Outcome (verified with `esdi simulate config/fig2_a07.yaml`): psi_bar_0.7 (eq. 15, closed
# form eq. 19 corrected) has a single critical point, its global maximum at theta = 0.7791
# (the paper rounds to 0.8; psi itself peaks at 1).  theta_hat settles around it: the mean
# over the last dither period is 0.785 at 20000 s, with an oscillation 0.67 .. 0.88 at the
# dither frequency (delta = 1 in eq. 7 does not make the filters slow against the dither).
esdi:
  ros__parameters:
    graph: classical_es
/**:
  ros__parameters:
    sample_rate: 10.0         # Hz; h = 0.1 s (see above)
siso_plant:
  ros__parameters:
    initial_state: [0.0, 0.0] # x(0)
    duration: 20000.0         # s, about 32 dither periods
    mode: lockstep
    field:
      type: polynomial        # eq. (18): psi = -t^4 + 8/15 t^3 + 6/5 t^2 + 10
      coefficients: [10.0, 0.0, 1.2, 0.5333333333333333, -1.0]
highpass:
  ros__parameters:
    use_sim_time: true
    omega_h: 0.01             # rad/s = eps delta omega_H' (eq. 7)
    eta0: 10.0                # eta(0) = y(0) = psi(0)
es_controller:
  ros__parameters:
    use_sim_time: true
    epsilon: 0.01             # rad/s, dither a sin(eps t), period 628.3 s
    omega_l: 0.01             # rad/s = eps delta omega_L' (eq. 7)
    k: 0.01                   # 1/s = eps delta K' (eq. 7)
    amplitude: 0.7            # a
    amplitude_decay: false
    theta_hat0: -1.0
    xi0: 0.0
