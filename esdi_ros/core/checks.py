"""Checks of a recorded source-seeking run (a bag, see :mod:`esdi_ros.core.bag`).

:func:`check_run` answers, from the bag alone (it carries its scenario):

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
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from . import averaging, simulate
from .bag import GRAPH_TOPICS, Run, step_stamp_ns
from .errors import EsdiError

#: default tolerance (m) for "converged" and "within the final centre"; a trapped orbit
#: of Fig. 4 (a = 1/2) sits ~2.7 m from the source, a converged one (a = 1) ~1e-3 m
TOLERANCE = 0.5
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
    """Gaps, duplicates and off-grid times of one :class:`~esdi_ros.core.bag.Series`:
    sample k must have log time t_k = k h (ns, :func:`step_stamp_ns`) and every k from 0
    to the last one must occur exactly once."""
    log = np.asarray(series.log_time, dtype=np.int64)
    n = len(log)
    if n == 0:
        return TopicCheck(series.topic, 0, None, None)
    k = np.rint(log / (h * 1e9)).astype(np.int64)
    grid = np.array([step_stamp_ns(i, h) for i in k], dtype=np.int64)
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
    if series.stamp is not None:
        mism = int(np.count_nonzero(np.asarray(series.stamp, dtype=np.int64) != log))
    return TopicCheck(series.topic, n, float(log[0] / 1e9), float(log[-1] / 1e9), int(missing_idx.size), gaps,
                      dup, off, mism)


def traced_manifold(sc):
    """The region the mass's dither traces: (mu/m) u (eq. 24)."""
    return sc.manifold().scaled(sc.node('controller')['mu'] / sc.node('plant')['mass'])


def nearest_local_max(field, manifold, q0):
    """The local maximizer of psi_bar_M (eq. 31) that gradient ascent from q0 reaches
    (BFGS on -psi_bar with -grad psi_bar of eqs. 28-30): (point (2,), value, converged)."""
    def f(q):
        return -float(averaging.psi_bar(field, manifold, q))

    def g(q):
        return -np.asarray(averaging.grad_psi_bar(field, manifold, q), dtype=float)
    res = optimize.minimize(f, np.asarray(q0, dtype=float), jac=g, method='BFGS', options={'gtol': 1e-10})
    grad = float(np.linalg.norm(g(res.x)))
    return res.x, -float(res.fun), bool(res.success or grad < 1e-7)


def moving_centre(q, window: int):
    """The trailing mean of q over ``window`` samples: c_k = mean(q_{k-window+1..k}),
    for k >= window - 1; shape (N - window + 1, 2)."""
    c = np.cumsum(np.vstack([np.zeros((1, q.shape[1])), q]), axis=0)
    return (c[window:] - c[:-window]) / window


def check_run(run: Run, resim=None, tolerance: float = TOLERANCE, match_tolerance: float = MATCH_TOLERANCE,
              expect: str = 'converged') -> dict:
    """The report of a recorded run (module docstring) as a JSON-ready dict; ``passed``
    and ``checks`` give the verdicts.  ``resim`` is a scenario to re-simulate offline
    (None: no re-simulation)."""
    if expect not in EXPECT:
        raise CheckError(f'--expect {expect!r}: expected one of {", ".join(EXPECT)}')
    for name, value in (('tolerance', tolerance), ('match tolerance', match_tolerance)):
        if not (np.isfinite(value) and value > 0):
            raise CheckError(f'{name} = {value!r}: expected a positive number of metres')
    sc = run.scenario
    if sc is None:
        raise CheckError(f'{run.path}: the bag stores no scenario; pass --scenario FILE')
    if sc.graph != 'source_seeking':
        raise CheckError(f'{run.path}: checks are for the source_seeking graph, not {sc.graph}')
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
    manifold = traced_manifold(sc)
    local, local_value, local_ok = nearest_local_max(field_, manifold, orbit.centre)
    gmax = np.asarray(field_.global_maximizer(), dtype=float)
    converged = bool(orbit.distance <= tolerance)
    d_local = float(np.linalg.norm(orbit.centre - local))
    window = int(round(period / h))
    within = first = settled = None
    if len(q) >= window:
        mc = moving_centre(q, window)
        within = np.linalg.norm(mc - orbit.centre, axis=1) <= tolerance
        tc = t[window - 1:]
        if within.any():
            first = float(tc[np.argmax(within)])
            outside = np.flatnonzero(~within)
            settled = float(tc[0]) if outside.size == 0 else (
                float(tc[outside[-1] + 1]) if outside[-1] + 1 < len(tc) else None)
    topics = {}
    for rel in GRAPH_TOPICS:
        s = run.series.get(rel)
        topics[rel] = topic_check(s, h) if s is not None else TopicCheck(rel, 0, None, None)
    counts = [c.count for c in topics.values()]
    spread = max(counts) - min(counts)
    messages_ok = all(c.ok for c in topics.values()) and spread <= 1
    if expect == 'converged':
        outcome_ok = converged
    elif expect == 'trapped':
        outcome_ok = (not converged) and d_local <= tolerance
    else:
        outcome_ok = True
    report = {
        'bag': run.path, 'scenario': sc.source, 'mode': sc.node(sc.plant_node)['mode'],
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
    checks = {'messages': messages_ok, 'outcome': outcome_ok}
    if resim is not None:
        report['resimulation'] = resimulate(run, resim, match_tolerance)
        checks['resimulation'] = report['resimulation']['passed']
    report['checks'] = checks
    report['passed'] = all(checks.values())
    return report


def resimulate(run: Run, sc, match_tolerance: float = MATCH_TOLERANCE) -> dict:
    """Run ``sc`` offline for as many samples as the bag's positions and compare:
    the largest |q_recorded(t_k) - q_simulated(t_k)| over the recorded samples k."""
    pos = run['position']
    k = np.rint(np.asarray(pos.log_time, dtype=np.int64) / (sc.h * 1e9)).astype(np.int64)
    if k.min() < 0:
        raise CheckError(f'{run.path}: negative sample times')
    n = int(k.max()) + 1
    tr = simulate.run_digital(sc, duration=n * sc.h)
    if len(tr.t) < n:
        raise CheckError(f'{sc.source}: re-simulation gave {len(tr.t)} samples, the bag has {n}')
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
    for rel in GRAPH_TOPICS:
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
