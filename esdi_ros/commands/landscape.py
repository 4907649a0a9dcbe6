"""``esdi landscape``: can the scenario's dither wash out the local maxima of psi?

Computes the locally averaged signal (psi_bar_M, eq. 31, for source seeking; psi_bar_a,
eq. 15, for the classical loop) over a region, finds its critical points, checks
Assumption 4 (2-D) or Assumption 3 (1-D) and optionally (``--min-radius``) searches
every window of dither sizes in which the check passes -- the smallest size and where
it fails again -- with :class:`esdi_ros.core.landscape.ScenarioLandscape`.  See :mod:`esdi_ros.core.landscape` for the methods
and exactly what is checked.
"""
from __future__ import annotations

import json

import numpy as np

from . import add_scenario_arguments, load_scenario
from ..core import landscape as L

NAME = 'landscape'
HELP = ('the averaged signal psi_bar of a scenario: its critical points, whether Assumption 4 '
        '(Assumption 3 in 1-D) holds, and the windows of dither radii for which it does')


def add_arguments(p):
    add_scenario_arguments(p, duration=False)
    p.add_argument('--region', nargs='+', type=float, metavar='X',
                   help='2-D: X0 X1 Y0 Y1 (m); 1-D: T0 T1 (default: a square around the maximizer '
                   'of psi holding the initial position, see the README)')
    p.add_argument('--grid', type=int, default=None, metavar='N',
                   help='grid points per axis (default 201 in 2-D, 801 in 1-D)')
    p.add_argument('--method', choices=('auto', 'fft', 'quadrature'), default='auto',
                   help='2-D values of psi_bar: FFT with the exact disk/ellipse multiplier, or the '
                   'cone quadrature (auto: FFT where possible)')
    p.add_argument('--json', action='store_true', help='print the report as JSON')
    p.add_argument('--png', metavar='FILE', help='write a plot of psi, psi_bar and the critical points')
    p.add_argument('--min-radius', action='store_true',
                   help='search the disk radii (1-D: amplitude a; other curves: scale factor of M) '
                   'for which the conditions hold: the smallest, and every window of them in the '
                   'range, each edge bisected to --tol')
    p.add_argument('--tol', type=float, default=1e-3, help='--min-radius: tolerance (default 1e-3)')
    p.add_argument('--radius-range', nargs=2, type=float, metavar=('LOW', 'HIGH'),
                   help='--min-radius: search range (default: 2/SCAN .. 2 times the scenario value)')
    p.add_argument('--scan', type=int, default=16,
                   help='--min-radius: number of scanned values before the bisection (default 16)')


# --- the command -------------------------------------------------------------------------------

def run(args) -> int:
    sc = load_scenario(args)
    pr = L.ScenarioLandscape(sc, args.region, args.grid, args.method)
    search = None
    if args.min_radius:                 # first: a bad --scan, --tol or --radius-range fails at once
        lo, hi = args.radius_range if args.radius_range else (None, None)
        search = pr.windows(lo, hi, args.scan, args.tol)
    res = pr.analyze()
    report = {'scenario': sc.source, 'graph': sc.graph, pr.size_name.replace(' ', '_'): pr.size}
    if pr.dim == 2 and pr.ratio != 1.0:
        report['note'] = (f'mu/m = {pr.ratio:g}: the averaged system follows the rescaled curve '
                          '(mu/m) M of eq. (24), which is examined')
    if pr.dim == 1 and pr.decaying:
        report['note'] = ('the amplitude shrinks (a\' = -epsilon^2 a); examined at a(0). Assumption 3 '
                          'fails again once a drops below the threshold (see --min-radius)')
    threshold = None
    if pr.dim == 1 and len(getattr(pr.field, 'coefficients', ())) == 5:
        threshold = L.cubic_threshold(pr.field.coefficients)
        report['closed_form_threshold'] = threshold
    report.update(res.as_dict())
    if search is not None:
        report['min_radius'] = {'variable': pr.size_name, **search.as_dict()}
    if args.png:
        plot(pr, res, args.png, search)
        report['png'] = args.png
    if args.json:
        print(json.dumps(report, indent=2))
    else:
        print_report(pr, res, report, search, threshold)
    return 0


def _fmt(q):
    q = np.atleast_1d(np.asarray(q, dtype=float))
    q = np.where(np.abs(q) < 1e-12, 0.0, q)            # round-off around a symmetric maximizer
    if q.size == 1:
        return f'{q[0]:.6g}'
    return '(' + ', '.join(f'{v:.6g}' for v in q) + ')'


def print_report(pr, res, report, search, threshold):
    r = res.region
    if res.dim == 2:
        what = f"the disk of radius a = {pr.size:g} m" if pr.is_disk else f'the {pr.manifold.kind} curve'
        acc = ''
        if res.info['method'] == 'fft':
            acc = (f"FFT, exact multiplier; padding {res.info['fft_padding_m']:.3g} m, edge "
                   f"{res.info['fft_edge']:.1e}, tail {res.info['fft_tail']:.1e}")
        else:
            acc = 'cone quadrature'
        print(f"{report['scenario']}: psi_bar_M (eq. 31) for {what} on [{r[0]:g}, {r[1]:g}] x "
              f"[{r[2]:g}, {r[3]:g}] m, {res.grid} x {res.grid} grid ({acc})")
    else:
        print(f"{report['scenario']}: psi_bar_a (eq. 15) for a = {pr.size:g} on [{r[0]:g}, {r[1]:g}], "
              f"{res.grid} points (critical points {'exact, from eq. 19' if res.checks['scope'] == 'R' else 'by brentq'})")
    if 'note' in report:
        print(f"  note: {report['note']}")
    print(f'  maximizer of psi       {_fmt(res.maximizer_psi)}')
    if res.maximizer is not None:
        print(f'  maximizer of psi_bar   {_fmt(res.maximizer)}   distance {res.distance:.4g}')
    print(f'  critical points        {L.describe_counts(res.critical)}', end='')
    if res.dim == 2:
        c = res.checks
        print(f"  (index sum {c['index_sum']}, winding number of grad psi_bar along the boundary "
              f"{c['winding_number']})")
    else:
        print()
    maxima = res.maxima
    if maxima:
        print(f'  local maxima ({len(maxima)}; psi_bar value):')
        for p in maxima[:12]:
            print(f'    {_fmt(p.q):>28}   {p.value:.8g}')
        if len(maxima) > 12:
            print(f'    ... and {len(maxima) - 12} more (--json lists all)')
    if res.dim == 2:
        c = res.checks
        print('  Assumption 4, checked in the region only:')
        print(f"    (i)   unique maximizer            {'yes' if c['i_unique_maximizer'] else 'no'}")
        print(f"    (ii)  no other critical point     {'yes' if c['ii_no_other_critical_point'] else 'no'}")
        if 'iii_r_C' in c:
            print(f"    (iii) grad psi_bar . (q - q*) <= 0 for |q - q*| > r_C = {c['iii_r_C']:.4g} m "
                  f"(boundary at {c['iii_distance_to_boundary']:.4g} m)   "
                  f"{'yes' if c['iii_inward_outside_C'] else 'no'}")
    else:
        print(f"  Assumption 3 (psi_bar_a'(theta)(theta - theta*) < 0, theta != theta*), on {res.checks['scope']}")
    if threshold is not None:
        print(f"  closed form (discriminant of the cubic psi_bar_a'): Assumption 3 holds for a > {threshold:.6g}")
    verdict = 'HOLDS' if res.holds else 'FAILS'
    print(f'  verdict: {verdict}' + ('' if res.holds else ': ' + '; '.join(res.reasons)))
    if search is not None:
        pattern = ' '.join(f"{a:.3g}{'+' if h else '-'}" for a, h in search.scan)
        print(f'  smallest {pr.size_name}: scan (+ holds, - fails): {pattern}')
        if search.a_fail is not None:
            print(f'    conditions fail at {search.a_fail:.6g} and hold at {search.a_hold:.6g} '
                  f'(tolerance {search.tol:g}, {search.evaluations} evaluations)')
        elif search.a_hold is not None:
            print(f'    conditions already hold at the smallest scanned value {search.a_hold:.6g}')
        else:
            print('    conditions hold nowhere in the scanned range (--radius-range)')
        print('\n'.join(window_lines(pr.size_name, search)))
    if 'png' in report:
        print(f"  plot: {report['png']}")


def window_lines(name, search):
    """The lines of the text report that describe ``search.windows`` (:class:`L.Window`)."""
    lo, hi = search.range
    if not search.windows:
        return [f'  windows of {name} in [{lo:.6g}, {hi:.6g}] where the conditions hold: none']
    lines = [f'  windows of {name} in [{lo:.6g}, {hi:.6g}] where the conditions hold '
             f'(each edge bracketed to {search.tol:g}):']
    for k, w in enumerate(search.windows, 1):
        start = (f'hold already at {w.first:.6g} (the low end)' if w.lower is None else
                 f'fail at {w.lower[0]:.6g}, hold from {w.lower[1]:.6g}')
        end = (f'still hold at {w.last:.6g} (the high end)' if w.upper is None else
               f'hold at {w.upper[0]:.6g}, fail again from {w.upper[1]:.6g}')
        lines.append(f'    {k}. {start}; {end}')
    return lines


# --- the plot -------------------------------------------------------------------------------------

_STYLE = {'maximum': dict(marker='^', color='#d62728', label='maximum'),
          'minimum': dict(marker='v', color='#1f77b4', label='minimum'),
          'saddle': dict(marker='x', color='black', label='saddle'),
          'degenerate': dict(marker='o', color='orange', label='degenerate')}


def plot(pr, res, path, search=None):
    """PNG of psi and psi_bar with the critical points (2-D: two panels; 1-D: curves)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    verdict = 'Assumption %d %s' % (4 if res.dim == 2 else 3, 'holds' if res.holds else 'fails')
    if res.dim == 1:
        theta, psi, pb, dpsi, dpb = res.values
        fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4.6), constrained_layout=True)
        ax.plot(theta, psi, color='0.55', lw=1.5, label=r'$\psi$')
        ax.plot(theta, pb, color='#1f77b4', lw=2, label=rf'$\bar\psi_a$ (eq. 15), $a={pr.size:g}$')
        bx.plot(theta, dpsi, color='0.55', lw=1.5, label=r"$\psi'$")
        bx.plot(theta, dpb, color='#1f77b4', lw=2, label=r"$\bar\psi_a'$")
        bx.axhline(0.0, color='black', lw=0.8)
        for kind, st in _STYLE.items():
            pts = [p for p in res.critical if p.kind == kind]
            if pts:
                lab = f'{st["label"]} of ' + r'$\bar\psi_a$'
                ax.plot([p.q[0] for p in pts], [p.value for p in pts], ls='none', ms=9, mew=2,
                        **{**st, 'label': lab})
                bx.plot([p.q[0] for p in pts], [0.0] * len(pts), ls='none', ms=9, mew=2, **{**st, 'label': lab})
        for a_ in (ax, bx):
            a_.axvline(pr.start[0], color='#2ca02c', ls='--', lw=1, label=r'$\hat\theta(0)$')
            a_.axvline(res.maximizer_psi[0], color='0.3', ls=':', lw=1, label=r'maximizer of $\psi$')
            a_.set_xlabel(r'$\theta$')
            a_.grid(alpha=0.3)
        ax.set_ylabel('steady-state output')
        bx.set_ylabel('derivative')
        # zoom on the top of the curves, where the local maxima are
        hi = max(pb.max(), psi.max())
        lo = min([float(np.interp(pr.start[0], theta, pb))] + [p.value for p in res.critical])
        ax.set_ylim(lo - 0.25 * (hi - lo), hi + 0.1 * (hi - lo))
        span = np.percentile(np.abs(dpb), 60)
        bx.set_ylim(-1.5 * span, 1.5 * span)
        ax.legend(fontsize=8, loc='best')
        bx.legend(fontsize=8, loc='best')
        fig.suptitle(f"{pr.sc.source}: {verdict} (" + r"$\bar\psi_a'(\theta)(\theta-\theta^*)<0$"
                     f" for $\\theta\\neq\\theta^*$; {L.describe_counts(res.critical)})", fontsize=10)
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return
    gv = res.values
    ext = [gv.x[0], gv.x[-1], gv.y[0], gv.y[-1]]
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.4), constrained_layout=True)
    panels = ((gv.psi, r'$\psi$'), (gv.psi_bar, r'$\bar\psi_M$ (eq. 31), ' +
                                     (f'disk $a={pr.size:g}$ m' if pr.is_disk else pr.manifold.kind)))
    tau = np.linspace(0, 2 * np.pi, 200)
    vmin = min(gv.psi.min(), gv.psi_bar.min())
    vmax = max(gv.psi.max(), gv.psi_bar.max())
    levels = np.linspace(vmin, vmax, 17)[1:-1]
    for ax, (z, title) in zip(axes, panels):
        im = ax.imshow(z, origin='lower', extent=ext, cmap='viridis', aspect='equal',
                       interpolation='bilinear', vmin=vmin, vmax=vmax)
        ax.contour(gv.x, gv.y, z, levels=levels, colors='white', linewidths=0.4, alpha=0.5)
        fig.colorbar(im, ax=ax, shrink=0.85, label='signal (common scale)')
        ax.plot(*res.maximizer_psi, marker='*', ms=11, color='white', mec='black', ls='none',
                label=r'maximizer of $\psi$')
        ax.plot(*pr.start, marker='o', ms=8, color='#2ca02c', mec='black', ls='none', label='q(0)')
        ax.set_title(title)
        ax.set_xlabel('$q_1$ [m]')
        ax.set_ylabel('$q_2$ [m]')
    ax = axes[1]
    for kind, st in _STYLE.items():
        pts = np.array([p.q for p in res.critical if p.kind == kind])
        if len(pts):
            name = st['label'] if len(pts) == 1 else L._PLURAL[kind]
            ax.plot(pts[:, 0], pts[:, 1], ls='none', ms=7, mew=1.5,
                    mec='white' if kind != 'saddle' else None, **{**st, 'label': f'{len(pts)} {name}'})
    m = pr.manifold_for(pr.size)
    curve = m.u(tau) + pr.start
    ax.plot(curve[:, 0], curve[:, 1], color='#ff7f0e', lw=1.8, label=r'$M$ around q(0) (to scale)')
    ax.set_xlim(ext[0], ext[1])
    ax.set_ylim(ext[2], ext[3])
    ax.legend(fontsize=8, loc='upper right', framealpha=0.85)
    axes[0].legend(fontsize=8, loc='upper right', framealpha=0.85)
    counts = L.describe_counts(res.critical)
    fig.suptitle(f'{pr.sc.source}: {verdict} in the region ({counts})', fontsize=11)
    fig.savefig(path, dpi=110)
    plt.close(fig)
