"""``esdi plot BAG --out FILE.png``: a recorded run like the paper's Fig. 4 (source
seeking) or Figs. 2-3 (classical extremum seeking).

Source seeking.  Top: the trajectory q(t) over heat maps of psi_bar_M (eq. 31, for the
region the mass's dither traces, (mu/m) u; :func:`esdi_ros.core.landscape.psi_bar_grid`)
and of psi, with the start, the final orbit centre, the global maximizer of psi and the
nearest local maximizer of psi_bar_M.  Below: the time series of the measurement y, the
filter state eta, the high-passed signal y - eta and the force magnitude |f|.

Classical ES (:func:`plot_es_run`).  Top left, as Fig. 2: psi (eq. 18) and psi_bar_a
(eq. 19 corrected) for a = the amplitude at the end of the run, with theta_hat's
trajectory drawn on psi_bar_a, theta_hat(0), its mean over the last dither period and the
maxima of psi_bar_a.  Top right: with a shrinking amplitude, as Fig. 3, psi_bar_a over
(theta, a) with the trajectory (theta_hat(t), a(t)); with a constant one, theta_hat(t)
(Fig. 2, below).  Below: y and eta, y - eta, theta and theta_hat, and a over time.
The panels are :mod:`esdi_ros.figures`' (``psi_bar_panel``, ``theta_hat_panel``,
``amplitude_map_panel``).
"""
from __future__ import annotations

import pathlib

import numpy as np

from ..core.errors import ParameterError

NAME = 'plot'
HELP = ("plot a recorded run (bag): trajectory over heat maps of psi_bar_M and psi (like the paper's "
        "Fig. 4) and the time series of y, eta, y - eta and |f|; classical ES: psi and psi_bar_a with "
        "theta_hat (like Figs. 2-3) and y, eta, y - eta, theta, a")


def add_arguments(p):
    p.add_argument('bag', help='bag directory (or .mcap file)')
    p.add_argument('--out', required=True, metavar='FILE.png', help='image file to write (.png, .pdf, .svg)')
    p.add_argument('--grid', type=int, default=120, metavar='N', help='heat-map resolution N x N (default 120)')
    p.add_argument('--dpi', type=int, default=130, help='resolution of raster images (default 130)')
    p.add_argument('--namespace', default=None, help="the graph's namespace in the bag (default: the only one)")


def run(args) -> int:
    from ..core import recording
    if args.grid < 8:
        raise ParameterError(f'--grid {args.grid}: expected at least 8 points per axis')
    r = recording.read_run(args.bag, args.namespace)
    path = plot_run(r, args.out, grid=args.grid, dpi=args.dpi)
    print(f'wrote {path}')
    return 0


def _region(q, extras, margin):
    pts = np.vstack([q, np.atleast_2d(extras)])
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    c, half = (lo + hi) / 2, (hi - lo).max() / 2
    return c[0] - half, c[0] + half, c[1] - half, c[1] + half


def plot_run(run, out, grid: int = 120, dpi: int = 130, report: dict | None = None) -> str:
    """Draw the figure of a :class:`~esdi_ros.core.recording.Run` into ``out``; ``report`` is
    :func:`esdi_ros.core.checks.check_run`'s (computed if not given).  The graph's
    ``impl['plot']`` draws it (:func:`plot_ss_run`, :func:`plot_es_run`)."""
    from ..core import checks

    sc = run.scenario
    if sc is None:
        raise ParameterError(f'{run.path}: the bag stores no scenario; the heat maps need its field')
    if report is None:
        report = checks.check_run(run, expect='any')
    return run.spec.function('plot')(run, out, grid=grid, dpi=dpi, report=report)


def plot_ss_run(run, out, grid: int = 120, dpi: int = 130, report: dict | None = None) -> str:
    """The plot of a recorded source-seeking run (see :func:`plot_run`)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from ..core import checks, landscape

    sc = run.scenario
    if report is None:
        report = checks.check_run(run, expect='any')
    pos = run['position']
    q, t = pos.values[:, :2], pos.t
    field = sc.field()
    manifold = sc.traced_manifold()
    gmax = np.asarray(report['global_maximum'])
    centre = np.asarray(report['centre'])
    local = np.asarray(report['local_maximum_psi_bar'])
    x0, x1, y0, y1 = _region(q, [gmax, local], max(1.0, 1.5 * manifold.extent))
    gv = landscape.psi_bar_grid(field, manifold, landscape.Region(x0, x1, y0, y1), grid)
    xs, ys = gv.x, gv.y
    maps = [(gv.psi_bar,
             rf'$\bar\psi_M$ (eq. 31), M: the traced {manifold.kind}, extent {manifold.extent:.3g} m'),
            (gv.psi, rf'$\psi$ ({sc.node("sensor")["field.type"]})')]

    fig = Figure(figsize=(12, 10.2), layout='constrained')
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(4, 2, height_ratios=[5.2, 1, 1, 1])
    mode = report['mode']
    verdict = 'converged to the global maximum' if report['converged'] else 'did not converge to the global maximum'
    fig.suptitle(f"{pathlib.Path(run.path).name}: {mode} run, {report['duration_s']:g} s, {verdict} "
                 f"(centre {report['distance_to_source']:.3g} m from it)", fontsize=12)
    for j, (vals, title) in enumerate(maps):
        ax = fig.add_subplot(gs[0, j])
        im = ax.pcolormesh(xs, ys, vals, cmap='viridis', shading='gouraud', rasterized=True)
        ax.contour(xs, ys, vals, levels=14, colors='white', linewidths=0.4, alpha=0.6)
        fig.colorbar(im, ax=ax, shrink=0.8, pad=0.01)
        ax.plot(q[:, 0], q[:, 1], color='#ff5a36', lw=0.5, alpha=0.9, label='q(t)')
        ax.plot(*q[0], 'o', ms=7, mfc='white', mec='black', label=f'start ({q[0, 0]:.3g}, {q[0, 1]:.3g})')
        ax.plot(*gmax, marker='*', ms=17, mfc='white', mec='black', ls='', label=r'global max of $\psi$')
        ax.plot(*centre, marker='X', ms=10, mfc='#ff5a36', mec='black', ls='',
                label=f"final orbit centre ({centre[0]:.3g}, {centre[1]:.3g})")
        if not report['local_maximum_is_global']:
            ax.plot(*local, marker='o', ms=16, mfc='none', mec='white', mew=1.5, ls='',
                    label=rf'local max of $\bar\psi_M$ ({local[0]:.3g}, {local[1]:.3g})')
        ax.set(title=title, xlabel='$q_1$ [m]', ylabel='$q_2$ [m]', xlim=(x0, x1), ylim=(y0, y1), aspect='equal')
        if j == 0:
            ax.legend(loc='lower left', fontsize=8, framealpha=0.85)
    series = run.series
    axes = [fig.add_subplot(gs[1 + i, :]) for i in range(3)]
    if 'signal' in series:
        axes[0].plot(series['signal'].t, series['signal'].values, lw=0.6, label=r'$y$ (measurement of $\psi(q)$)')
    if 'eta' in series:
        axes[0].plot(series['eta'].t, series['eta'].values, lw=1.2, label=r'$\eta$ (high-pass state)')
    axes[0].legend(loc='lower right', fontsize=8)
    axes[0].set_ylabel('signal')
    if 'signal_hp' in series:
        axes[1].plot(series['signal_hp'].t, series['signal_hp'].values, lw=0.5, color='tab:green')
    axes[1].set_ylabel(r'$y - \eta$')
    if 'force' in series:
        f = series['force']
        axes[2].plot(f.t, np.linalg.norm(f.values[:, :2], axis=1), lw=0.5, color='tab:purple')
    axes[2].set_ylabel('|f| [N]')
    axes[2].set_xlabel('simulated time t [s]')
    first = report['first_within_tolerance_s']
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_xlim(t[0], t[-1])
        if first is not None:
            ax.axvline(first, color='0.35', ls='--', lw=0.8)
    if first is not None:
        axes[0].annotate(f" one-period mean of q within {report['tolerance_m']:g} m of the final centre",
                         (first, 1.0), xycoords=('data', 'axes fraction'), va='bottom', fontsize=8, color='0.3')
    axes[0].sharex(axes[2])
    axes[1].sharex(axes[2])
    return _save(fig, out, dpi)


def _save(fig, out, dpi) -> str:
    out = pathlib.Path(out)
    if out.parent and not out.parent.exists():
        out.parent.mkdir(parents=True)
    try:
        fig.savefig(out, dpi=dpi)
    except (OSError, ValueError) as err:
        raise ParameterError(f'--out {out}: cannot write the image: {err}') from None
    return str(out)


def plot_es_run(run, out, grid: int = 120, dpi: int = 130, report: dict | None = None) -> str:
    """Draw the figure of a classical-ES :class:`~esdi_ros.core.recording.Run` (module
    docstring) into ``out``; ``report`` is :func:`esdi_ros.core.checks.check_run`'s."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .. import figures
    from ..core import checks

    sc = run.scenario
    if sc is None:
        raise ParameterError(f'{run.path}: the bag stores no scenario; the plot needs its psi')
    if report is None:
        report = checks.check_run(run, expect='any')
    series = run.series
    est = series['theta_hat']
    th, t = np.asarray(est.values, dtype=float), est.t
    a_end = report['amplitude_final']
    mean = report['theta_hat_mean']
    psi_max = report['psi_maximizer']
    marks = [th.min(), th.max(), psi_max, *report['psi_bar_maxima']]
    span = max(marks) - min(marks)
    theta = np.linspace(min(marks) - 0.25 * span - 0.2, max(marks) + 0.25 * span + 0.2, 600)
    # the value axis as in Fig. 2: from below the trajectory's lowest psi_bar_a to the top
    # of psi and psi_bar_a (the quartic falls steeply outside; that part is cut)
    bar = figures.psi_bar_1d_closed(sc, a_end, theta)
    top = max(float(bar.max()), float(sc.field().psi(theta[:, None]).max()))
    low = float(figures.psi_bar_1d_closed(sc, a_end, th).min())
    ylim = (low - 0.6 * (top - low) - 1e-9, top + 0.1 * (top - low) + 1e-9)

    fig = Figure(figsize=(12, 11.5), layout='constrained')
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(5, 2, height_ratios=[4.2, 1, 1, 1, 1])
    if report['converged']:
        verdict = f"converged to the global maximizer of psi_bar_a ({report['psi_bar_maximizer']:.4g})"
    elif report['local_maximum_found'] and report['distance_to_local_maximum'] <= report['tolerance']:
        verdict = f"trapped at the local maximizer {report['local_maximum_psi_bar']:.4g} of psi_bar_a"
    else:
        verdict = 'not (yet) at a maximizer of psi_bar_a'
    fig.suptitle(f"{pathlib.Path(run.path).name}: {report['mode']} run, {report['duration_s']:g} s, a = {a_end:.4g} "
                 f"at the end; {verdict} (tolerance {report['tolerance']:g})", fontsize=12)
    maxima = figures.psi_bar_panel(
        fig.add_subplot(gs[0, 0]), sc, a_end, th, mean, theta, ylim=ylim,
        title=rf'$\psi$ and $\bar\psi_a$, $a = {a_end:.4g}$ (at the end): maxima at '
              + ', '.join(f'{m:.3f}' for m in report['psi_bar_maxima']))
    right = fig.add_subplot(gs[0, 1])
    amp = series.get('amplitude')
    if report['amplitude_decay'] and amp is not None and len(amp) == len(th):
        a = np.asarray(amp.values, dtype=float)
        figures.amplitude_map_panel(fig, right, sc, th, a, theta, np.linspace(0.0, 1.05 * a.max(), 160),
                                    vmin=ylim[0], levels=np.linspace(ylim[0], top, 15))
    else:
        figures.theta_hat_panel(right, t, th, maxima)
        right.axhline(psi_max, color='0.3', ls='--', lw=0.9)
        right.set_title(r'$\hat\theta(t)$; dotted: maxima of $\bar\psi_a$, dashed: maximizer of $\psi$')
    axes = [fig.add_subplot(gs[1 + i, :]) for i in range(4)]
    stride = figures.plot_stride(len(t))

    def line(ax, rel, **kw):
        s = series.get(rel)
        if s is not None and len(s):
            ax.plot(s.t[::stride], np.asarray(s.values)[::stride], **kw)
    line(axes[0], 'signal', lw=0.8, label=r'$y = \psi(x_1 + 3 x_2)$ (eq. 17)')
    line(axes[0], 'eta', lw=1.2, label=r'$\eta$ (high-pass state)')
    axes[0].set_ylabel('signal')
    line(axes[1], 'signal_hp', lw=0.6, color='tab:green')
    axes[1].set_ylabel(r'$y - \eta$')
    line(axes[2], 'theta', lw=0.6, color='0.55', label=r'$\theta = \hat\theta + a \sin \epsilon t$')
    line(axes[2], 'theta_hat', lw=1.4, color=figures.GREEN, label=r'$\hat\theta$')
    for m in maxima:
        axes[2].axhline(m, color=figures.BLUE, lw=0.8, ls=':')
    axes[2].set_ylabel(r'$\theta$')
    line(axes[3], 'amplitude', lw=1.2, color='tab:purple')
    axes[3].set_ylabel('$a$')
    axes[3].set_xlabel('simulated time t [s]')
    first = report['first_within_tolerance_s']
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.set_xlim(0.0, t[-1])
        if first is not None:
            ax.axvline(first, color='0.35', ls='--', lw=0.8)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc='upper left', fontsize=8, framealpha=0.85)
        if ax is not axes[-1]:
            ax.sharex(axes[-1])
    if first is not None:
        axes[-1].set_xlabel(rf"simulated time t [s]; dashed: the one-period mean of $\hat\theta$ first within "
                            f"{report['tolerance']:g} of its final mean, t = {first:.6g} s")
    return _save(fig, out, dpi)
