"""Checks of a recorded run (a bag, see :mod:`esdi_ros.core.recording`), of either graph.

:func:`check_run` answers, from the bag alone (it carries its scenario), for the
source-seeking graph (Section 4):

* where the run ended: the orbit centre and radius over the last whole dither periods
  (:func:`esdi_ros.core.simulate.orbit_summary`), its distance to the global maximizer of
  psi and to the nearest local maximizer of psi_bar_M (eq. 31) -- found by maximizing
  psi_bar_M from the centre with grad psi_bar_M (eqs. 28-30) as the gradient, for the
  region M of the dither the mass traces, (mu/m) u (eq. 24);
* whether it converged: the centre lies within ``tolerance`` of the global maximizer;
* when: the first time the one-period moving average of q came within ``tolerance``
  of the final centre, and the time from which it stayed there;
* whether the recording is whole: per topic the message count, and every gap,
  duplicate and off-grid time against the sample grid t_k = k h (stamped messages
  also: stamp = log time);
* optionally, how far the recorded positions are from an offline re-simulation of a
  scenario (:func:`esdi_ros.core.simulate.run_digital`): the largest |q_rec - q_sim|.

A fleet's bag (:func:`esdi_ros.core.recording.read_fleet`: {namespace: Run}) gets a
verdict per robot (:func:`check_fleet`: {namespace: report}, each robot checked as a run
of its own against its own scenario, with its own expected outcome; a robot whose run
cannot be checked -- no messages, too short -- fails with ``error``); the fleet passes
when every robot does.  :func:`fleet_summary` prints them, each line prefixed by the
robot's namespace.

For the classical extremum-seeking graph (Section 3, :func:`check_es_run`):

* where theta_hat ended: its mean over the last :data:`ES_PERIODS` whole dither
  period(s) 2 pi / eps (theta_hat oscillates at the dither frequency; it is still
  drifting at the end of the shortened runs, so the latest period is the best estimate,
  as in ``esdi simulate`` and Figs. 2-3) and its RMS deviation from that mean;
* the final amplitude a (the last ``amplitude`` message: with ``amplitude_decay`` a
  shrinks as a' = -eps^2 a, and the averaged map that matters at the end is psi_bar_a
  of the final a), the maximizers of psi_bar_a (eq. 15; for the polynomial psi of
  eq. 18 the real roots of its closed form, eq. 19 corrected, by
  :func:`esdi_ros.core.landscape.analyze_1d`), the global maximizer of psi, and the
  local maximizer of psi_bar_a that the ascent from the mean reaches;
* converged: the mean lies within ``tolerance`` of the global maximizer of psi_bar_a
  (the point eq. 16 converges to under Assumption 3); trapped: it does not, but lies
  within ``tolerance`` of another local maximizer of psi_bar_a;
* the first time the one-period moving mean of theta_hat came within ``tolerance`` of
  the final mean, the message counts (as above, for its topics), and optionally the
  largest deviation of the recorded theta_hat and state x from an offline re-simulation.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from . import averaging, graphs, landscape, simulate
from .recording import Run, step_stamps_ns
from .errors import EsdiError

#: default tolerance (m) for "converged" and "within the final centre"; a trapped orbit
#: of Fig. 4 (a = 1/2) sits ~2.7 m from the source, a converged one (a = 1) ~1e-3 m
TOLERANCE = graphs.GRAPHS['source_seeking'].tolerance            # 0.5 m
#: the classical graph's default tolerance (units of theta) for "converged" / "trapped"
#: and "within the final mean": the two maximizers of psi_bar_0.4 (-0.4985, 0.9329) are
#: 1.43 apart, psi's (-0.6, 1) 1.6; the last-period mean of theta_hat ends 0.022 from
#: -0.4985 (a = 0.4, 2500 s) and 0.0075 from 0.7791 (a = 0.7, 6000 s) at h = 0.4 s, and
#: oscillates +-0.1 about it at the dither frequency
ES_TOLERANCE = graphs.GRAPHS['classical_es'].tolerance            # 0.1
#: whole dither periods (2 pi / eps = 628 s) the classical check averages theta_hat over
ES_PERIODS = 1
#: default tolerance (m) between a lockstep recording and its offline re-simulation:
#: both compute the same floating-point operations, so they agree to rounding (~1e-13 m)
MATCH_TOLERANCE = 1e-9
EXPECT = ('converged', 'trapped', 'any')


class CheckError(EsdiError):
    """A bag cannot be checked (no positions, no scenario, too short)."""


@dataclass
class TopicCheck:
    """Completeness of one topic against the sample grid (times in s)."""

    topic: str
    count: int
    first_s: float | None
    last_s: float | None
    missing: int = 0
    gaps: list = field(default_factory=list)       # [(first missing t, last missing t)], first 10
    duplicates: int = 0
    off_grid: int = 0
    stamp_mismatch: int = 0

    @property
    def ok(self) -> bool:
        return self.count > 0 and not (self.missing or self.duplicates or self.off_grid or self.stamp_mismatch)

    def as_dict(self):
        return {'topic': self.topic, 'count': self.count, 'first_s': self.first_s, 'last_s': self.last_s,
                'missing': self.missing, 'gaps_s': [list(g) for g in self.gaps], 'duplicates': self.duplicates,
                'off_grid': self.off_grid, 'stamp_mismatch': self.stamp_mismatch, 'ok': self.ok}


def topic_check(series, h: float) -> TopicCheck:
    """Gaps, duplicates and off-grid times of one :class:`~esdi_ros.core.recording.Series`:
    sample k must have log time t_k = k h (ns, :func:`~esdi_ros.core.recording.step_stamp_ns`) and every k from 0
    to the last one must occur exactly once.  ``/clock`` is the exception: it is global (one
    per ROS domain), so two graphs on one domain both publish it, and a time that comes
    twice is one time: its distinct times are checked (``count`` is their number)."""
    log = np.asarray(series.log_time, dtype=np.int64)
    stamp = None if series.stamp is None else np.asarray(series.stamp, dtype=np.int64)
    if series.topic == '/clock':
        first = np.unique(log, return_index=True)[1]
        log, stamp = log[first], (None if stamp is None else stamp[first])
    n = len(log)
    if n == 0:
        return TopicCheck(series.topic, 0, None, None)
    k = np.rint(log / (h * 1e9)).astype(np.int64)
    grid = step_stamps_ns(k, h)
    off = int(np.count_nonzero(grid != log))
    uniq, counts = np.unique(k, return_counts=True)
    dup = int(np.sum(counts - 1))
    present = np.zeros(int(uniq.max()) + 1, dtype=bool)
    present[uniq[uniq >= 0]] = True
    missing_idx = np.flatnonzero(~present)
    gaps = []
    if missing_idx.size:
        breaks = np.flatnonzero(np.diff(missing_idx) > 1)
        starts = np.r_[missing_idx[0], missing_idx[breaks + 1]]
        ends = np.r_[missing_idx[breaks], missing_idx[-1]]
        gaps = [(float(a * h), float(b * h)) for a, b in zip(starts[:10], ends[:10])]
    mism = 0
    if stamp is not None:
        mism = int(np.count_nonzero(stamp != log))
    return TopicCheck(series.topic, n, float(log[0] / 1e9), float(log[-1] / 1e9), int(missing_idx.size), gaps,
                      dup, off, mism)


def nearest_local_max(field, manifold, q0):
    """The local maximizer of psi_bar_M (eq. 31) that gradient ascent from q0 reaches
    (BFGS on -psi_bar with -grad psi_bar of eqs. 28-30): (point (2,), value, converged)."""
    def f(q):
        return -float(averaging.psi_bar(field, manifold, q))

    def g(q):
        return -np.asarray(averaging.grad_psi_bar(field, manifold, q), dtype=float)
    from scipy import optimize            # here: the import costs ~1 s, which every esdi command paid
    res = optimize.minimize(f, np.asarray(q0, dtype=float), jac=g, method='BFGS', options={'gtol': 1e-10})
    grad = float(np.linalg.norm(g(res.x)))
    return res.x, -float(res.fun), bool(res.success or grad < 1e-7)


def moving_centre(q, window: int):
    """The trailing mean of q over ``window`` samples: c_k = mean(q_{k-window+1..k}),
    for k >= window - 1; shape (N - window + 1, 2)."""
    c = np.cumsum(np.vstack([np.zeros((1, q.shape[1])), q]), axis=0)
    return (c[window:] - c[:-window]) / window


def settling(t, x, centre, window: int, tolerance: float) -> tuple:
    """(first, settled): the first time t_k at which the trailing ``window``-sample mean
    of x (N, d) (:func:`moving_centre`) lies within ``tolerance`` of ``centre``, and the
    time from which it stays there (None if never / not at the end)."""
    if len(x) < window:
        return None, None
    within = np.linalg.norm(moving_centre(x, window) - centre, axis=1) <= tolerance
    tc = t[window - 1:]
    if not within.any():
        return None, None
    outside = np.flatnonzero(~within)
    settled = float(tc[0]) if outside.size == 0 else (
        float(tc[outside[-1] + 1]) if outside[-1] + 1 < len(tc) else None)
    return float(tc[np.argmax(within)]), settled


def _outcome(expect: str, converged: bool, d_local: float, tolerance: float) -> bool:
    """Whether the outcome is the expected one: converged; trapped (not converged, but
    within ``tolerance`` of a local maximizer of the averaged map); or any."""
    if expect == 'converged':
        return converged
    if expect == 'trapped':
        return (not converged) and d_local <= tolerance
    return True


def _conclude(report: dict, messages_ok: bool, outcome_ok: bool, resim: dict | None) -> dict:
    """Add the verdicts (``checks``, ``passed``) and the re-simulation to a report."""
    checks = {'messages': messages_ok, 'outcome': outcome_ok}
    if resim is not None:
        report['resimulation'] = resim
        checks['resimulation'] = resim['passed']
    report['checks'] = checks
    report['passed'] = all(checks.values())
    return report


def default_tolerance(graph: str) -> float:
    """The graph's tolerance for "converged" (:data:`TOLERANCE` m for source seeking,
    :data:`ES_TOLERANCE` for classical ES; :mod:`esdi_ros.core.graphs`)."""
    return graphs.graph(graph).tolerance


def message_checks(run: Run, h: float) -> tuple:
    """({relative topic: TopicCheck} for every topic of the run's graph, the spread of
    the counts, whether every topic is whole and the counts differ by at most one (the
    plant's final /clock t_N))."""
    topics = {}
    for rel in run.topics:
        s = run.series.get(rel)
        topics[rel] = topic_check(s, h) if s is not None else TopicCheck(rel, 0, None, None)
    counts = [c.count for c in topics.values()]
    spread = max(counts) - min(counts)
    return topics, spread, all(c.ok for c in topics.values()) and spread <= 1


def _validated(run: Run, tolerance, match_tolerance, expect):
    """(scenario, tolerance) of a check's arguments, or CheckError."""
    if expect not in EXPECT:
        raise CheckError(f'--expect {expect!r}: expected one of {", ".join(EXPECT)}')
    sc = run.scenario
    if sc is None:
        raise CheckError(f'{run.path}: the bag stores no scenario; pass --scenario FILE')
    if sc.graph != run.graph:
        raise CheckError(f'{run.path}: the scenario {sc.source} runs the {sc.graph} graph, but the bag '
                         f'holds the {run.graph} graph\'s topics')
    tolerance = default_tolerance(sc.graph) if tolerance is None else tolerance
    for name, value in (('tolerance', tolerance), ('match tolerance', match_tolerance)):
        if not (np.isfinite(value) and value > 0):
            raise CheckError(f'{name} = {value!r}: expected a positive number (in {sc.spec.tolerance_unit})')
    return sc, tolerance


def check_run(run: Run, resim=None, tolerance: float | None = None, match_tolerance: float = MATCH_TOLERANCE,
              expect: str = 'converged') -> dict:
    """The report of a recorded run (module docstring) as a JSON-ready dict; ``passed``
    and ``checks`` give the verdicts.  ``resim`` is a scenario to re-simulate offline
    (None: no re-simulation); ``tolerance`` None: :func:`default_tolerance`.  The
    graph's ``impl['check']`` does it: :func:`check_ss_run`, :func:`check_es_run`."""
    if run.scenario is None:
        raise CheckError(f'{run.path}: the bag stores no scenario; pass --scenario FILE')
    return run.scenario.spec.function('check')(run, resim, tolerance, match_tolerance, expect)


def check_ss_run(run: Run, resim=None, tolerance: float | None = None, match_tolerance: float = MATCH_TOLERANCE,
                 expect: str = 'converged') -> dict:
    """The report of a recorded source-seeking run (module docstring), as :func:`check_run`."""
    sc, tolerance = _validated(run, tolerance, match_tolerance, expect)
    if 'position' not in run.series or len(run['position']) == 0:
        raise CheckError(f'{run.path}: no position messages')
    h = sc.h
    pos = run['position']
    q = pos.values[:, :2]
    t = pos.t
    period = sc.dither_period()
    field_ = sc.field()
    try:
        orbit = simulate.orbit_summary(t, q, h, period, field_.global_maximizer())
    except EsdiError as err:
        raise CheckError(f'{run.path}: {err}') from None
    manifold = sc.traced_manifold()
    local, local_value, local_ok = nearest_local_max(field_, manifold, orbit.centre)
    gmax = np.asarray(field_.global_maximizer(), dtype=float)
    converged = bool(orbit.distance <= tolerance)
    d_local = float(np.linalg.norm(orbit.centre - local))
    first, settled = settling(t, q, orbit.centre, int(round(period / h)), tolerance)
    topics, spread, messages_ok = message_checks(run, h)
    report = {
        'bag': run.path, 'scenario': sc.source, 'graph': sc.graph, 'mode': sc.node(sc.plant_node)['mode'],
        'complete': run.reader.complete, 'notes': list(run.reader.notes),
        'samples': int(len(q)), 'duration_s': float(len(q) * h), 'h_s': h,
        **orbit.as_dict(),
        'global_maximum': gmax.tolist(),
        'local_maximum_psi_bar': [float(x) for x in local], 'local_maximum_value': local_value,
        'local_maximum_found': local_ok, 'distance_to_local_maximum': d_local,
        'local_maximum_is_global': bool(np.linalg.norm(local - gmax) <= tolerance),
        'converged': converged, 'tolerance_m': tolerance, 'expect': expect,
        'first_within_tolerance_s': first, 'settled_within_tolerance_s': settled,
        'messages': {rel: c.as_dict() for rel, c in topics.items()}, 'message_count_spread': int(spread),
    }
    return _conclude(report, messages_ok, _outcome(expect, converged, d_local, tolerance),
                     None if resim is None else resimulate_ss(run, resim, match_tolerance))


def check_fleet(runs: dict, resim: dict | None = None, tolerance: float | None = None,
                match_tolerance: float = MATCH_TOLERANCE, expect='converged') -> dict:
    """The verdict of every robot of a fleet's bag (module docstring): {namespace:
    report of :func:`check_run`, with ``namespace``}.  ``runs`` {namespace: Run};
    ``resim`` {namespace: Scenario to re-simulate} (None: no re-simulation); ``expect``
    one outcome for every robot or {namespace: outcome} (robots not named: converged).
    Arguments that are wrong for the whole fleet (an unknown outcome, a bad tolerance,
    a robot without a scenario, a namespace not in the bag) are a CheckError."""
    if not runs:
        raise CheckError('no robots to check')
    per = dict(expect) if isinstance(expect, dict) else {ns: expect for ns in runs}
    unknown = sorted(set(per) - set(runs))
    if unknown:
        raise CheckError(f'--expect {unknown[0]}=...: no robot {unknown[0]!r} in the bag (robots: '
                         f'{", ".join(runs)})')
    resim = resim or {}
    for ns, run in runs.items():
        _validated(run, tolerance, match_tolerance, per.get(ns, 'converged'))
    out = {}
    for ns, run in runs.items():
        try:
            report = check_run(run, resim.get(ns), tolerance, match_tolerance, per.get(ns, 'converged'))
        except EsdiError as err:
            report = {'bag': run.path, 'error': str(err), 'checks': {}, 'passed': False}
        out[ns] = {'namespace': ns, **report}
    return out


def fleet_passed(reports: dict) -> bool:
    """Whether every robot of :func:`check_fleet`'s reports passed."""
    return all(r['passed'] for r in reports.values())


def fleet_summary(reports: dict) -> str:
    """:func:`check_fleet`'s reports as text: every robot's :func:`summary`, each line
    prefixed by its namespace, and the fleet's verdict last."""
    lines = []
    for ns, r in reports.items():
        text = f"error: {r['error']}" if 'error' in r else summary(r)
        lines += [f'{ns or "/"}: {line}' for line in text.split('\n')]
    good = [ns or '/' for ns, r in reports.items() if r['passed']]
    bad = [ns or '/' for ns, r in reports.items() if not r['passed']]
    if bad:
        lines.append(f"FLEET FAILED: {len(bad)} of {len(reports)} robots failed ({', '.join(bad)})"
                     + (f"; passed: {', '.join(good)}" if good else ''))
    else:
        lines.append(f"FLEET PASSED: all {len(reports)} robots ({', '.join(good)})")
    return '\n'.join(lines)


def _sample_indices(run: Run, series, h: float):
    k = np.rint(np.asarray(series.log_time, dtype=np.int64) / (h * 1e9)).astype(np.int64)
    if k.size and k.min() < 0:
        raise CheckError(f'{run.path}: negative sample times')
    return k


def _resimulated(run: Run, sc, n: int):
    if sc.graph != run.graph:
        raise CheckError(f'{sc.source}: re-simulation of the {sc.graph} graph, but the bag holds the '
                         f'{run.graph} graph\'s topics')
    tr = simulate.run_digital(sc, duration=n * sc.h)
    if len(tr.t) < n:
        raise CheckError(f'{sc.source}: re-simulation gave {len(tr.t)} samples, the bag has {n}')
    return tr


def resimulate(run: Run, sc, match_tolerance: float = MATCH_TOLERANCE) -> dict:
    """Run ``sc`` offline for as many samples as the bag has and compare the recorded
    state with it (``impl['resimulate']`` of the graph: :func:`resimulate_ss`, :func:`resimulate_es`)."""
    return run.spec.function('resimulate')(run, sc, match_tolerance)


def resimulate_ss(run: Run, sc, match_tolerance: float = MATCH_TOLERANCE) -> dict:
    """Source seeking: the largest |q_recorded(t_k) - q_simulated(t_k)| over the recorded
    position samples k."""
    pos = run['position']
    k = _sample_indices(run, pos, sc.h)
    tr = _resimulated(run, sc, int(k.max()) + 1)
    dev = np.linalg.norm(pos.values[:, :2] - tr.q[k], axis=1)
    i = int(np.argmax(dev))
    return {'scenario': sc.source, 'samples': int(len(k)), 'max_deviation_m': float(dev[i]),
            'at_s': float(k[i] * sc.h), 'tolerance_m': match_tolerance, 'passed': bool(dev[i] <= match_tolerance)}


def compare_runs(a: Run, b: Run, tolerance: float = MATCH_TOLERANCE) -> dict:
    """Message-for-message comparison of two recordings of the graph (e.g. the offline
    bag of ``esdi simulate --bag`` and a lockstep ROS run): per topic, the counts, whether
    the log times (and stamps) are equal, the largest difference of the values, and how
    many payloads are byte-identical (CDR padding bytes may differ: rclpy leaves them
    uninitialized).  ``passed``: equal counts and times, values within ``tolerance``."""
    topics = {}
    if a.graph != b.graph:
        return {'a': a.path, 'b': b.path, 'tolerance': tolerance, 'topics': {},
                'graphs': [a.graph, b.graph], 'passed': False}
    for rel in a.topics:
        sa, sb = a.series.get(rel), b.series.get(rel)
        if sa is None or sb is None:
            topics[rel] = {'count': [len(sa) if sa else 0, len(sb) if sb else 0], 'passed': sa is None and sb is None}
            continue
        n = min(len(sa), len(sb))
        times = bool(len(sa) == len(sb) and np.array_equal(sa.log_time, sb.log_time))
        stamps = sa.stamp is None or bool(times and np.array_equal(sa.stamp, sb.stamp))
        va, vb = np.asarray(sa.values, float)[:n], np.asarray(sb.values, float)[:n]
        diff = float(np.max(np.abs(va - vb))) if n else 0.0
        pa = [m[4] for m in a.reader.topic_messages(sa.topic)]
        pb = [m[4] for m in b.reader.topic_messages(sb.topic)]
        same = sum(x == y for x, y in zip(pa, pb))
        topics[rel] = {'count': [len(sa), len(sb)], 'log_times_equal': times, 'stamps_equal': stamps,
                       'max_value_difference': diff, 'identical_payloads': int(same),
                       'passed': times and stamps and diff <= tolerance}
    return {'a': a.path, 'b': b.path, 'tolerance': tolerance, 'topics': topics,
            'passed': all(t['passed'] for t in topics.values())}


# --- classical extremum seeking (Section 3) -----------------------------------------------

def final_amplitude(run: Run, sc) -> float:
    """The dither amplitude a at the end of the run: the last ``amplitude`` message, or
    the scenario's constant amplitude if the bag has none (refused with amplitude_decay:
    a then depends on the run's length)."""
    s = run.series.get('amplitude')
    if s is not None and len(s):
        return float(s.values[-1])
    c = sc.node('es_controller')
    if c['amplitude_decay']:
        raise CheckError(f'{run.path}: no amplitude messages, and es_controller.amplitude_decay = true: '
                         'the final amplitude is unknown (record the amplitude topic)')
    return float(c['amplitude'])


def ascent_maximizer_1d(land, field, a: float, theta: float):
    """The local maximizer of psi_bar_a that the ascent theta' = psi_bar_a'(theta) from
    ``theta`` reaches (the direction of eq. 16): the first maximum of ``land`` (the
    :func:`~esdi_ros.core.landscape.analyze_1d` of psi_bar_a) uphill of theta, the sign
    of psi_bar_a'(theta) (:func:`averaging.dpsi_bar_1d`) giving the direction; None if
    there is none that way."""
    maxima = np.array(sorted(float(p.q[0]) for p in land.maxima))
    if maxima.size == 0:
        return None
    d = float(averaging.dpsi_bar_1d(field, a, np.array(theta)))
    if d > 0:
        ahead = maxima[maxima >= theta]
        return float(ahead.min()) if ahead.size else None
    if d < 0:
        behind = maxima[maxima <= theta]
        return float(behind.max()) if behind.size else None
    return float(maxima[np.argmin(np.abs(maxima - theta))])


def check_es_run(run: Run, resim=None, tolerance: float | None = None, match_tolerance: float = MATCH_TOLERANCE,
                 expect: str = 'converged') -> dict:
    """The report of a recorded classical-ES run (module docstring), as :func:`check_run`."""
    sc, tolerance = _validated(run, tolerance, match_tolerance, expect)
    if 'theta_hat' not in run.series or len(run['theta_hat']) == 0:
        raise CheckError(f'{run.path}: no theta_hat messages')
    h, period = sc.h, sc.dither_period()
    est = run['theta_hat']
    th, t = np.asarray(est.values, dtype=float), est.t
    field_ = sc.field()
    psi_max = float(field_.global_maximizer()[0])
    notes = list(run.reader.notes)
    if len(th) * h >= period:
        mean = simulate.orbit_summary(t, th[:, None], h, period, [psi_max], ES_PERIODS)
    else:                       # a short run: the mean of all of it (not a period mean)
        mean = simulate.orbit_summary(t, th[:, None], h, len(th) * h, [psi_max], 1)
        mean = dataclasses.replace(mean, periods=0)
        notes.append(f'the run ({len(th) * h:g} s) is shorter than one dither period ({period:.6g} s): '
                     'theta_hat\'s mean is over the whole run')
    centre = float(mean.centre[0])
    a = final_amplitude(run, sc)
    land = landscape.analyze_1d(field_, a)
    bar_max = None if land.maximizer is None else float(land.maximizer[0])
    local = ascent_maximizer_1d(land, field_, a, centre)
    d_bar = abs(centre - bar_max) if bar_max is not None else float('inf')
    d_local = abs(centre - local) if local is not None else float('inf')
    converged = bool(d_bar <= tolerance)
    first, settled = settling(t, th[:, None], mean.centre, int(round(period / h)), tolerance)
    topics, spread, messages_ok = message_checks(run, h)
    win = th[len(th) - int(round(mean.periods * period / h)) if mean.periods else 0:]
    report = {
        'bag': run.path, 'scenario': sc.source, 'graph': sc.graph, 'mode': sc.node(sc.plant_node)['mode'],
        'complete': run.reader.complete, 'notes': notes,
        'samples': int(len(th)), 'duration_s': float(len(th) * h), 'h_s': h, 'dither_period_s': period,
        'theta_hat_mean': centre, 'theta_hat_rms': float(mean.radius), 'theta_hat_range': [float(win.min()),
                                                                                            float(win.max())],
        'periods': mean.periods, 'window_s': [float(x) for x in mean.window], 'theta_hat_final': float(th[-1]),
        'amplitude_final': a, 'amplitude_decay': bool(sc.node('es_controller')['amplitude_decay']),
        'psi_maximizer': psi_max, 'distance_to_psi_maximizer': float(mean.distance),
        'psi_bar_maximizer': bar_max, 'psi_bar_maxima': sorted(float(p.q[0]) for p in land.maxima),
        'assumption_3_holds': bool(land.holds), 'distance_to_psi_bar_maximizer': float(d_bar),
        'local_maximum_psi_bar': local, 'local_maximum_found': local is not None,
        'distance_to_local_maximum': float(d_local),
        'local_maximum_is_global': bool(local is not None and bar_max is not None and local == bar_max),
        'converged': converged, 'tolerance': tolerance, 'expect': expect,
        'first_within_tolerance_s': first, 'settled_within_tolerance_s': settled,
        'messages': {rel: c.as_dict() for rel, c in topics.items()}, 'message_count_spread': int(spread),
    }
    return _conclude(report, messages_ok, _outcome(expect, converged, d_local, tolerance),
                     None if resim is None else resimulate_es(run, resim, match_tolerance))


def resimulate_es(run: Run, sc, match_tolerance: float = MATCH_TOLERANCE) -> dict:
    """Run the classical scenario ``sc`` offline (:func:`esdi_ros.core.simulate.run_digital`)
    for as many samples as the bag has and compare the recorded theta_hat and state x
    with it: the largest |theta_hat_rec - theta_hat_sim| and |x_rec - x_sim| (2-norm)
    over the recorded samples."""
    series = {rel: run.series[rel] for rel in ('theta_hat', 'state') if rel in run.series and len(run[rel])}
    if not series:
        raise CheckError(f'{run.path}: no theta_hat or state messages to compare')
    ks = {rel: _sample_indices(run, s, sc.h) for rel, s in series.items()}
    tr = _resimulated(run, sc, max(int(k.max()) for k in ks.values()) + 1)
    out = {'scenario': sc.source, 'samples': int(max(len(k) for k in ks.values())), 'tolerance': match_tolerance}
    worst, at = 0.0, 0.0
    for rel, key in (('theta_hat', 'theta_hat'), ('state', 'x')):
        if rel not in series:
            out[f'max_deviation_{rel}'] = None
            continue
        k = ks[rel]
        rec = np.asarray(series[rel].values, dtype=float)
        dev = np.abs(rec - tr.data[key][k]) if rec.ndim == 1 else np.linalg.norm(rec[:, :2] - tr.data[key][k], axis=1)
        i = int(np.argmax(dev))
        out[f'max_deviation_{rel}'] = float(dev[i])
        if dev[i] >= worst:
            worst, at = float(dev[i]), float(k[i] * sc.h)
    out.update({'max_deviation': worst, 'at_s': at, 'passed': bool(worst <= match_tolerance)})
    return out


# --- the report as text (esdi check, esdi run --bag) ------------------------------------------

def _xy(p):
    return f'({p[0]:.6g}, {p[1]:.6g})'


def _head(r: dict) -> list:
    state = 'complete' if r['complete'] else 'NOT FINISHED (read what a crash left)'
    lines = [f"{r['bag']}: {r['mode']} run of {r['scenario']}, {r['samples']} samples, "
             f"{r['duration_s']:g} s ({state})"]
    return lines + [f'  note: {n}' for n in r['notes']]


def summary(r: dict) -> str:
    """The report as text (what esdi run prints at the end): ``impl['summary']`` of the
    report's graph (:func:`ss_summary`, :func:`es_summary`)."""
    return graphs.graph(r['graph']).function('summary')(r)


def ss_summary(r: dict) -> str:
    """A source-seeking report as text."""
    lines = _head(r)
    lines.append(f"  orbit centre     {_xy(r['centre'])} m  (mean over the last {r['periods']} dither periods, "
                 f"t = {r['window_s'][0]:.4g} .. {r['window_s'][1]:.4g} s)")
    lines.append(f"  orbit radius     {r['radius']:.6g} m")
    lines.append(f"  global maximum of psi {_xy(r['global_maximum'])}: distance {r['distance_to_source']:.6g} m")
    which = 'the global maximum' if r['local_maximum_is_global'] else 'not the global maximum'
    found = '' if r['local_maximum_found'] else ' (the ascent did not converge)'
    lines.append(f"  nearest local maximum of psi_bar_M {_xy(r['local_maximum_psi_bar'])} ({which}){found}: "
                 f"distance {r['distance_to_local_maximum']:.6g} m")
    tol = r['tolerance_m']
    lines += _convergence(r, 'the global maximum', f'{tol:g} m', 'q', 'centre', '.4g')
    if 'resimulation' in r:
        s = r['resimulation']
        lines.append(f"  re-simulation of {s['scenario']}: max |q_bag - q_sim| = {s['max_deviation_m']:.3g} m "
                     f"at t = {s['at_s']:.4g} s (tolerance {s['tolerance_m']:g} m)")
    return '\n'.join(lines + _tail(r))


def es_summary(r: dict) -> str:
    """A classical-ES report as text."""
    lines = _head(r)
    over = (f"the last {r['periods']} dither period{'s' if r['periods'] > 1 else ''}" if r['periods']
            else 'the whole run')
    lines.append(f"  theta_hat        mean {r['theta_hat_mean']:.6g} over {over} "
                 f"(t = {r['window_s'][0]:.6g} .. {r['window_s'][1]:.6g} s), "
                 f"range {r['theta_hat_range'][0]:.4g} .. {r['theta_hat_range'][1]:.4g}, final {r['theta_hat_final']:.6g}")
    decay = ' (shrinking: a\' = -eps^2 a)' if r['amplitude_decay'] else ''
    lines.append(f"  amplitude        a = {r['amplitude_final']:.6g} at the end{decay}")
    lines.append(f"  global maximizer of psi {r['psi_maximizer']:.6g}: distance {r['distance_to_psi_maximizer']:.6g}")
    maxima = ', '.join(f'{m:.6g}' for m in r['psi_bar_maxima']) or 'none'
    a3 = 'holds' if r['assumption_3_holds'] else 'does not hold'
    if r['psi_bar_maximizer'] is not None:
        lines.append(f"  global maximizer of psi_bar_a {r['psi_bar_maximizer']:.6g}: distance "
                     f"{r['distance_to_psi_bar_maximizer']:.6g}  (maxima of psi_bar_a: {maxima}; Assumption 3 {a3})")
    if r['local_maximum_found']:
        which = 'the global one' if r['local_maximum_is_global'] else 'not the global one'
        lines.append(f"  local maximizer of psi_bar_a uphill of the mean {r['local_maximum_psi_bar']:.6g} ({which}): "
                     f"distance {r['distance_to_local_maximum']:.6g}")
    lines += _convergence(r, 'the global maximizer of psi_bar_a', f"{r['tolerance']:g}", 'theta_hat', 'mean', '.6g')
    if 'resimulation' in r:
        s = r['resimulation']
        dev = {k: 'n/a' if s[f'max_deviation_{k}'] is None else f"{s[f'max_deviation_{k}']:.3g}"
               for k in ('theta_hat', 'state')}
        lines.append(f"  re-simulation of {s['scenario']}: max |theta_hat_bag - theta_hat_sim| = "
                     f"{dev['theta_hat']}, max |x_bag - x_sim| = {dev['state']} (tolerance {s['tolerance']:g})")
    return '\n'.join(lines + _tail(r))


def _convergence(r: dict, target: str, tol: str, what: str, final: str, fmt: str) -> list:
    """The "converged" and "first within" lines of a report."""
    lines = [f"  converged to {target}: {'yes' if r['converged'] else 'no'} (tolerance {tol})"]
    if r['first_within_tolerance_s'] is not None:
        stay = (f", stays within from t = {r['settled_within_tolerance_s']:{fmt}} s"
                if r['settled_within_tolerance_s'] is not None else ', but is outside again at the end')
        lines.append(f"  one-period mean of {what} first within {tol} of the final {final} at "
                     f"t = {r['first_within_tolerance_s']:{fmt}} s{stay}")
    return lines


def _tail(r: dict) -> list:
    """The message counts and the verdict lines of a report (either graph)."""
    lines = []
    msgs = r['messages']
    bad = {k: v for k, v in msgs.items() if not v['ok']}
    counts = sorted({v['count'] for v in msgs.values()})
    count_text = f'{counts[0]}' if len(counts) == 1 else f"{counts[0]} .. {counts[-1]}"
    if not bad:
        lines.append(f"  messages: {len(msgs)} topics, {count_text} each, no gaps, duplicates or off-grid times")
    else:
        lines.append(f"  messages: {len(msgs)} topics, {count_text} each; problems:")
        for rel, v in bad.items():
            what = []
            if v['count'] == 0:
                what.append('missing from the bag')
            if v['missing']:
                gaps = ', '.join(f'{a:.4g}..{b:.4g} s' for a, b in v['gaps_s'][:3])
                what.append(f"{v['missing']} samples missing ({gaps}{' ...' if len(v['gaps_s']) > 3 else ''})")
            if v['duplicates']:
                what.append(f"{v['duplicates']} duplicates")
            if v['off_grid']:
                what.append(f"{v['off_grid']} times off the grid k h")
            if v['stamp_mismatch']:
                what.append(f"{v['stamp_mismatch']} stamps differ from the log time")
            lines.append(f"    {v['topic']}: " + '; '.join(what))
    if r['message_count_spread'] > 1:
        lines.append(f"    message counts differ by {r['message_count_spread']} between topics")
    failed = [k for k, ok in r['checks'].items() if not ok]
    if failed:
        expl = {'messages': 'messages', 'outcome': f"outcome (expected {r['expect']})",
                'resimulation': 're-simulation'}
        lines.append('FAILED: ' + ', '.join(expl[k] for k in failed))
    else:
        lines.append('PASSED: ' + ', '.join(r['checks']))
    return lines
