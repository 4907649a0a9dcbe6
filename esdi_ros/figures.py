"""The project's plots, in one module (matplotlib, Agg): reproductions of the paper's Figs. 2,
3 and 4 from the offline simulator, the plot of a recorded run (:func:`plot_run`, what
``esdi plot`` and ``esdi run --bag`` draw; per graph :func:`plot_ss_run`, :func:`plot_es_run`),
the plot of a fleet's bag (:func:`plot_fleet`: every robot's trajectory on one map, one
colour per robot, legend by namespace), and what a sweep of runs shows (:func:`sweep_figure`,
what ``esdi simulate --grid / --scales --png`` draws: the basin map over psi_bar_M, or the
outcome against the dither size with the windows of Assumption 4 that ``esdi landscape
--min-radius`` finds).

* Fig. 2 (Section 3.3): psi_bar_a (eq. 15 in closed form: eq. 19 with the corrected
  constant term) and psi (eq. 18) for a = 0.4 and a = 0.7, with the trajectory of
  theta_hat (eq. 6b) of the digital classical-ES loop drawn on psi_bar_a, and theta_hat(t).
* Fig. 3: psi_bar_a over (theta, a) as a heat map with the trajectory (theta_hat(t), a(t))
  of the loop with the shrinking amplitude a' = -eps^2 a, a(0) = 1, and theta_hat(t).
* Fig. 4 (Section 4.3): psi (eq. 36) and psi_bar_a (eq. 35) for the disks a = 1/2 and
  a = 1 as heat maps, with the trajectory q(t) of the digital source-seeking loop.

The heat maps of psi_bar_a use :func:`esdi_ros.core.landscape.psi_bar_grid` (FFT with the
exact disk multiplier, agreeing with the quadrature of eq. 31 to 1e-12).  Every function
returns the numbers it drew (orbit centres, period means of theta_hat), so that a test
can compare them with the simulator.
"""
from __future__ import annotations

import os
import pathlib
import sys

import numpy as np
from numpy.polynomial import polynomial as P

from .core import averaging, landscape, scenario, simulate as sim
from .core.errors import ParameterError



def config_dir() -> pathlib.Path:
    """The shipped scenario files: ``config/`` of a source tree (or an editable install),
    else the installed data files ``<prefix>/share/esdi_ros/config`` (setup.py data_files)
    of a pip install (prefix = the venv) or a colcon install (prefix = install/esdi_ros)."""
    here = pathlib.Path(__file__).resolve()
    prefixes = [here.parents[4]] if len(here.parents) > 4 else []   # <prefix>/lib/pythonX.Y/site-packages/esdi_ros
    prefixes += [pathlib.Path(sys.prefix)] + [pathlib.Path(p) for p in os.environ.get('AMENT_PREFIX_PATH', '').split(
        os.pathsep) if p]
    for d in [here.parents[1] / 'config'] + [p / 'share' / 'esdi_ros' / 'config' for p in prefixes]:
        if (d / 'fig4_disk_a1.yaml').is_file():
            return d
    return here.parents[1] / 'config'


CONFIG = config_dir()
#: the Section 3.3 scenarios and the Section 4.3 scenarios
FIG2 = {0.4: 'fig2_a04.yaml', 0.7: 'fig2_a07.yaml'}
FIG3 = 'fig3_decay.yaml'
FIG4 = {0.5: 'fig4_disk_a05.yaml', 1.0: 'fig4_disk_a1.yaml'}
GREEN, BLUE = '#1a9850', '#2166ac'


def _figure(size):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=size, layout='constrained')
    FigureCanvasAgg(fig)
    return fig


def _save(fig, out: pathlib.Path, dpi: int) -> str:
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    return str(out)


def _period_mean(tr, sc, periods=1):
    n = int(round(periods * sc.dither_period() / sc.h))
    return float(tr.theta_hat[-n:].mean())


def psi_bar_1d_closed(sc, a, theta):
    """psi_bar_a(theta) in closed form (eq. 19 corrected) for the scenario's polynomial."""
    return P.polyval(theta, averaging.psi_bar_polynomial(sc.field().coefficients, a))


def _maximizers(sc, a):
    c = averaging.psi_bar_polynomial(sc.field().coefficients, a)
    r = P.polyroots(P.polyder(c))
    r = np.sort(r[np.abs(r.imag) < 1e-9].real)
    return r[P.polyval(r, P.polyder(c, 2)) < 0]


def plot_stride(n: int) -> int:
    """Plot every stride-th sample: at most ~4000 points per curve."""
    return max(1, n // 4000)


def psi_bar_panel(ax, sc, a, th, mean, theta, ylim=None, title=None):
    """Fig. 2's upper panel on ``ax``: psi (eq. 18, dashed) and psi_bar_a (eq. 19 corrected)
    over the grid ``theta`` (1-D array), the trajectory of theta_hat ``th`` (N,) drawn on
    psi_bar_a, theta_hat(0), the period mean ``mean`` and the maxima of psi_bar_a (dotted).
    Returns the maxima (sorted)."""
    stride = plot_stride(len(th))
    maxima = _maximizers(sc, a)
    ax.plot(theta, sc.field().psi(theta[:, None]), color='0.6', ls='--', lw=1.2, label=r'$\psi$ (eq. 18)')
    ax.plot(theta, psi_bar_1d_closed(sc, a, theta), color=BLUE, lw=2.2,
            label=rf'$\bar\psi_{{{a:.4g}}}$ (eq. 19, corrected)')
    ax.plot(th[::stride], psi_bar_1d_closed(sc, a, th[::stride]), color=GREEN, lw=3.5, alpha=0.8,
            label=r'trajectory of $\hat\theta$ on $\bar\psi_a$')
    ax.plot(th[0], psi_bar_1d_closed(sc, a, th[0]), 'o', color=GREEN, mec='black', ms=8,
            label=rf'$\hat\theta(0) = {th[0]:g}$')
    ax.plot(mean, psi_bar_1d_closed(sc, a, mean), 'X', color=GREEN, mec='black', ms=10,
            label=rf'mean of $\hat\theta$, last period: {mean:.3f}')
    for m in maxima:
        ax.axvline(m, color=BLUE, lw=0.8, ls=':')
    if title is None:
        title = rf'$a = {a:.4g}$: maxima of $\bar\psi_{{{a:.4g}}}$ at ' + ', '.join(f'{m:.3f}' for m in maxima)
    ax.set(title=title, xlabel=r'$\theta$', ylabel='steady-state output', xlim=(theta[0], theta[-1]), ylim=ylim)
    ax.grid(alpha=0.3)
    ax.legend(loc='lower center', fontsize=8.5)
    return maxima


def theta_hat_panel(ax, t, th, maxima):
    """Fig. 2's lower panel on ``ax``: theta_hat(t) with the maxima of psi_bar_a (dotted)."""
    stride = plot_stride(len(t))
    ax.plot(t[::stride], th[::stride], color=GREEN, lw=1.2, label=r'$\hat\theta(t)$')
    for m in maxima:
        ax.axhline(m, color=BLUE, lw=0.8, ls=':')
    ax.set(xlabel='t [s]', ylabel=r'$\hat\theta$', xlim=(0, t[-1]))
    ax.grid(alpha=0.3)


def amplitude_map_panel(fig, ax, sc, th, a, theta, amps, vmin=None, levels=14):
    """Fig. 3's left panel on ``ax``: psi_bar_a(theta) over the grid ``theta`` x ``amps`` as a
    heat map (colour bar on ``fig``), the maxima of psi_bar_a in theta for each a, and the
    trajectory (theta_hat(t), a(t)) of ``th``, ``a`` (N,)."""
    stride = plot_stride(len(th))
    vals = np.array([psi_bar_1d_closed(sc, s, theta) for s in amps])
    im = ax.pcolormesh(theta, amps, vals, cmap='Blues', shading='gouraud', vmin=vmin, rasterized=True)
    ax.contour(theta, amps, vals, levels=levels, colors='white', linewidths=0.4)
    fig.colorbar(im, ax=ax, label=r'$\bar\psi_a(\theta)$ (eq. 19, corrected)')
    ridge = [(m, s) for s in amps[amps > 0] for m in _maximizers(sc, s)]
    ax.plot(*np.array(ridge).T, '.', color='#b2182b', ms=1.5, label=r'maxima of $\bar\psi_a$ in $\theta$')
    ax.plot(th[::stride], a[::stride], color=GREEN, lw=2.2, label=r'$(\hat\theta(t), a(t))$')
    ax.plot(th[0], a[0], 'o', color=GREEN, mec='black', ms=8)
    ax.set(xlabel=r'$\theta$', ylabel='dither amplitude $a$', title=r'$\bar\psi_a$ and the trajectory, '
           r"$a' = -\epsilon^2 a$, " + f'$a(0) = {a[0]:g}$')
    ax.legend(loc='lower left', fontsize=8.5)


def _load(name, config_dir):
    return scenario.load(pathlib.Path(config_dir) / name)


def figure2(out: pathlib.Path, config_dir=CONFIG, dpi: int = 120) -> dict:
    """Fig. 2: psi_bar_0.4 and psi_bar_0.7 with the trajectory of theta_hat; returns, per a,
    the mean of theta_hat over the last dither period and the maximizers of psi_bar_a."""
    fig = _figure((11, 7.2))
    grid = fig.add_gridspec(2, 2, height_ratios=[2.2, 1])
    theta = np.linspace(-1.4, 1.5, 600)
    numbers = {}
    for j, (a, name) in enumerate(FIG2.items()):
        sc = _load(name, config_dir)
        tr = sim.run_digital(sc)
        th, t = tr.theta_hat, tr.t
        mean = _period_mean(tr, sc)
        maxima = _maximizers(sc, a)
        numbers[a] = {'theta_hat_last_period_mean': mean, 'psi_bar_maximizers': maxima.tolist(),
                      'duration_s': float(t[-1] + sc.h)}
        psi_bar_panel(fig.add_subplot(grid[0, j]), sc, a, th, mean, theta, ylim=(8.6, 10.8))
        theta_hat_panel(fig.add_subplot(grid[1, j]), t, th, maxima)
    fig.suptitle(r'Fig. 2: classical extremum seeking, eqs. (6), (7), (17); $\epsilon = 0.01$, '
                 r'$\omega_h = \omega_l = k = 0.01$; dotted: maxima of $\bar\psi_a$', fontsize=11)
    numbers['file'] = _save(fig, out, dpi)
    return numbers


def figure3(out: pathlib.Path, config_dir=CONFIG, dpi: int = 120) -> dict:
    """Fig. 3: psi_bar_a over (theta, a) with the trajectory (theta_hat(t), a(t)) of the loop
    with a' = -eps^2 a; returns the final theta_hat (mean over the last dither period)."""
    sc = _load(FIG3, config_dir)
    tr = sim.run_digital(sc)
    th, a, t = tr.theta_hat, tr.a, tr.t
    stride = plot_stride(len(t))
    mean = _period_mean(tr, sc)
    fig = _figure((11, 4.8))
    amplitude_map_panel(fig, fig.add_subplot(1, 2, 1), sc, th, a, np.linspace(-1.4, 1.5, 300),
                        np.linspace(0.0, 1.05, 220), vmin=8.5, levels=np.arange(9.0, 10.8, 0.1))
    ax2 = fig.add_subplot(1, 2, 2)
    ax2.plot(t[::stride], th[::stride], color=GREEN, lw=1.2, label=r'$\hat\theta(t)$')
    ax2.axhline(1.0, color='0.3', ls='--', lw=0.9, label=r'global maximizer of $\psi$, $\theta = 1$')
    ax2.set(xlabel='t [s]', ylabel=r'$\hat\theta$', xlim=(0, t[-1]),
            title=rf'$\hat\theta$ ends at {mean:.4f} (mean over the last period)')
    ax2.grid(alpha=0.3)
    ax3 = ax2.twinx()
    ax3.plot(t[::stride], a[::stride], color='0.5', lw=1.0, label='$a(t)$')
    ax3.set_ylabel('$a$', color='0.4')
    h1, l1 = ax2.get_legend_handles_labels()
    h2, l2 = ax3.get_legend_handles_labels()
    ax2.legend(h1 + h2, l1 + l2, loc='center right', fontsize=8.5)
    fig.suptitle('Fig. 3: classical extremum seeking with a shrinking dither amplitude', fontsize=11)
    return {'theta_hat_last_period_mean': mean, 'final_amplitude': float(a[-1]),
            'duration_s': float(t[-1] + sc.h), 'file': _save(fig, out, dpi)}


def figure4(out: pathlib.Path, config_dir=CONFIG, dpi: int = 120, grid: int = 221,
            region=(-11.0, 11.0, -11.0, 11.0)) -> dict:
    """Fig. 4: psi, and psi_bar_a (a = 1/2, 1) with the trajectory q(t); returns the final
    orbit centre, radius and distance to the source of each run."""
    reg = landscape.Region(*region)
    fig = _figure((16, 5.4))
    numbers = {}
    runs = {}
    for a, name in FIG4.items():
        sc = _load(name, config_dir)
        runs[a] = (sc, sim.run_digital(sc))
    sc0 = runs[1.0][0]
    field = sc0.field()
    panels = [(None, r'$\psi$ (eq. 36) $= \lim_{a \downarrow 0} \bar\psi_a$')]
    panels += [(a, rf'$\bar\psi_{{{a:g}}}$ (eq. 35) and $q(t)$, $a = {a:g}$') for a in FIG4]
    for j, (a, title) in enumerate(panels):
        ax = fig.add_subplot(1, 3, j + 1)
        manifold = (runs[a][0] if a else sc0).manifold()
        gv = landscape.psi_bar_grid(field, manifold, reg, grid)
        vals = gv.psi if a is None else gv.psi_bar
        im = ax.pcolormesh(gv.x, gv.y, vals, cmap='magma', shading='gouraud', vmin=0.0, vmax=8.0,
                           rasterized=True)
        fig.colorbar(im, ax=ax, shrink=0.85, pad=0.02, label=r'$\psi$' if a is None else rf'$\bar\psi_{{{a:g}}}$')
        ax.plot(0, 0, marker='*', ms=15, mfc='white', mec='black', ls='', label=r'global max of $\psi$')
        if a is not None:
            sc, tr = runs[a]
            o = tr.orbit()
            numbers[a] = {'centre': o.centre.tolist(), 'radius': o.radius, 'distance_to_source': o.distance}
            ax.plot(tr.q[:, 0], tr.q[:, 1], color='#4dac26', lw=0.35, alpha=0.95, label='$q(t)$, 200 s')
            ax.plot(*tr.q[0], 'o', ms=7, mfc='white', mec='black', ls='', label='$q(0) = (-9, 7)$')
            ax.plot(*o.centre, 'X', ms=10, mfc='#4dac26', mec='white', ls='',
                    label=f'orbit centre ({o.centre[0]:.2f}, {o.centre[1]:.2f})')
            # the drift of eq. (37) over 5 s: (m/kappa)(1 - e^{-5 kappa/m}) a [1, -10]
            p = sc.node('plant')
            tau = p['mass'] / p['damping']
            drift = tau * (1 - np.exp(-5.0 / tau)) * a * np.array([1.0, -10.0])
            ax.annotate('', xy=tr.q[0] + drift, xytext=tr.q[0],
                        arrowprops=dict(arrowstyle='->', color='white', lw=1.4))
            ax.text(*(tr.q[0] + 0.5 * drift + [0.3, 0.0]), 'drift $a[1,-10]$\n(eq. 37), 5 s',
                    color='white', fontsize=8.5)
        ax.set(title=title, xlabel='$q_1$ [m]', ylabel='$q_2$ [m]', aspect='equal',
               xlim=region[:2], ylim=region[2:])
        ax.legend(loc='lower right', fontsize=7.5, framealpha=0.85)
    fig.suptitle(r'Fig. 4: source seeking with a disk dither, $m = \kappa = c = \omega_H = 1$, '
                 r'$\epsilon = 0.1$, digital loop at h = 5 ms', fontsize=11)
    numbers['file'] = _save(fig, out, dpi)
    return numbers


def write_all(out_dir, config_dir=CONFIG, dpi: int = 120, grid: int = 221) -> dict:
    """Write fig2.png, fig3.png and fig4.png into ``out_dir``; return their numbers."""
    out_dir = pathlib.Path(out_dir)
    return {'fig2': figure2(out_dir / 'fig2.png', config_dir, dpi),
            'fig3': figure3(out_dir / 'fig3.png', config_dir, dpi),
            'fig4': figure4(out_dir / 'fig4.png', config_dir, dpi, grid)}


# --- recorded runs (esdi plot, esdi run --bag): the plot of a Run, per graph --------------------

def _region(q, extras, margin):
    pts = np.vstack([q, np.atleast_2d(extras)])
    lo, hi = pts.min(axis=0) - margin, pts.max(axis=0) + margin
    c, half = (lo + hi) / 2, (hi - lo).max() / 2
    return c[0] - half, c[0] + half, c[1] - half, c[1] + half


def plot_run(run, out, grid: int = 120, dpi: int = 130, report: dict | None = None) -> str:
    """Draw the figure of a :class:`~esdi_ros.core.recording.Run` into ``out``; ``report`` is
    :func:`esdi_ros.core.checks.check_run`'s (computed if not given).  The graph's
    ``impl['plot']`` draws it (:func:`plot_ss_run`, :func:`plot_es_run`)."""
    from .core import checks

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

    from .core import checks, landscape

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
    return _save_run_plot(fig, out, dpi)


def _save_run_plot(fig, out, dpi, argument: str = 'out') -> str:
    """Write ``fig`` to ``out``; a ParameterError naming ``argument`` if it cannot."""
    out = pathlib.Path(out)
    try:
        if out.parent and not out.parent.exists():
            out.parent.mkdir(parents=True)
        fig.savefig(out, dpi=dpi)
    except (OSError, ValueError) as err:
        raise ParameterError(f'{argument} = {out}: cannot write the image: {err}', argument) from None
    return str(out)


def plot_es_run(run, out, grid: int = 120, dpi: int = 130, report: dict | None = None) -> str:
    """Draw the figure of a classical-ES :class:`~esdi_ros.core.recording.Run` (module
    docstring) into ``out``; ``report`` is :func:`esdi_ros.core.checks.check_run`'s."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .core import checks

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
    bar = psi_bar_1d_closed(sc, a_end, theta)
    top = max(float(bar.max()), float(sc.field().psi(theta[:, None]).max()))
    low = float(psi_bar_1d_closed(sc, a_end, th).min())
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
    maxima = psi_bar_panel(
        fig.add_subplot(gs[0, 0]), sc, a_end, th, mean, theta, ylim=ylim,
        title=rf'$\psi$ and $\bar\psi_a$, $a = {a_end:.4g}$ (at the end): maxima at '
              + ', '.join(f'{m:.3f}' for m in report['psi_bar_maxima']))
    right = fig.add_subplot(gs[0, 1])
    amp = series.get('amplitude')
    if report['amplitude_decay'] and amp is not None and len(amp) == len(th):
        a = np.asarray(amp.values, dtype=float)
        amplitude_map_panel(fig, right, sc, th, a, theta, np.linspace(0.0, 1.05 * a.max(), 160),
                                    vmin=ylim[0], levels=np.linspace(ylim[0], top, 15))
    else:
        theta_hat_panel(right, t, th, maxima)
        right.axhline(psi_max, color='0.3', ls='--', lw=0.9)
        right.set_title(r'$\hat\theta(t)$; dotted: maxima of $\bar\psi_a$, dashed: maximizer of $\psi$')
    axes = [fig.add_subplot(gs[1 + i, :]) for i in range(4)]
    stride = plot_stride(len(t))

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
    line(axes[2], 'theta_hat', lw=1.4, color=GREEN, label=r'$\hat\theta$')
    for m in maxima:
        axes[2].axhline(m, color=BLUE, lw=0.8, ls=':')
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
    return _save_run_plot(fig, out, dpi)


# --- fleets (esdi plot on a fleet's bag): every robot on one map -----------------------------

def _same_region(manifolds) -> bool:
    """Whether the traced regions (mu/m) M of the robots are one and the same curve."""
    m0, *rest = manifolds
    return all(m.kind == m0.kind and np.array_equal(m.wavenumbers, m0.wavenumbers)
               and np.shape(m.coefficients) == np.shape(m0.coefficients)
               and np.allclose(m.coefficients, m0.coefficients, rtol=0.0, atol=1e-12) for m in rest)


def robot_colours(n: int) -> list:
    """n distinct colours (tab10, tab20 beyond 10 robots, a hue wheel beyond 20)."""
    import matplotlib
    if n <= 10:
        return [matplotlib.colormaps['tab10'](i) for i in range(n)]
    if n <= 20:
        return [matplotlib.colormaps['tab20'](i) for i in range(n)]
    return [matplotlib.colormaps['hsv'](i / n) for i in range(n)]


def fleet_figure(runs: dict, grid: int = 120, reports: dict | None = None):
    """The figure of a fleet's bag (``runs`` {namespace: Run} of
    :func:`esdi_ros.core.recording.read_fleet`, source seeking): every robot's q(t) on ONE
    map, one colour per robot, the legend by namespace (a line labelled exactly with the
    robot's namespace, '/' for the root), with its start (o), final orbit centre (X) and,
    if it is not the global one, the local maximum of its psi_bar_M that it ends near
    (hollow circle).

    The map, and the title says which: all robots trace the same region M (the fleet
    shares the field): psi_bar_M (eq. 31) of that M.  Robots with different regions M
    (Fig. 4's a = 1/2 beside a = 1) have no common psi_bar_M -- each climbs its own; the
    map of the first robot's M would show the others on a landscape they do not see, so
    the map is then psi itself, the field every robot shares, and each robot's own local
    maximum of psi_bar_M is marked.  ``reports``: :func:`esdi_ros.core.checks.check_fleet`'s
    (computed, expect any, if not given).  Returns (figure, axes, {namespace: line})."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from .core import checks, landscape as land

    for ns, run in runs.items():
        if run.scenario is None:
            raise ParameterError(f'{run.path}: the bag stores no scenario for robot {ns or "/"}; the map needs '
                                 'its field')
        if run.graph != 'source_seeking':
            raise ParameterError(f'{run.path}: a fleet plot draws source-seeking robots on a map of the plane; '
                                 f'robot {ns or "/"} runs the {run.graph} graph: plot one robot with --namespace')
    if reports is None:
        reports = checks.check_fleet(runs, expect='any')
    drawn = {ns: r for ns, r in runs.items() if 'error' not in reports[ns]}
    if not drawn:
        raise ParameterError(f'{next(iter(runs.values())).path}: no robot has a run to draw ('
                             + '; '.join(f'{ns or "/"}: {r["error"]}' for ns, r in reports.items()) + ')')
    first = next(iter(drawn.values()))
    sc0 = first.scenario
    field = sc0.field()
    traced = {ns: r.scenario.traced_manifold() for ns, r in drawn.items()}
    same = _same_region(list(traced.values()))
    qs = {ns: r['position'].values[:, :2] for ns, r in drawn.items()}
    gmax = np.asarray(field.global_maximizer(), dtype=float)
    locals_ = [reports[ns]['local_maximum_psi_bar'] for ns in drawn]
    extent = max(m.extent for m in traced.values())
    x0, x1, y0, y1 = _region(np.vstack(list(qs.values())), [gmax, *locals_], max(1.0, 1.5 * extent))
    m0 = next(iter(traced.values()))
    gv = land.psi_bar_grid(field, m0, land.Region(x0, x1, y0, y1), grid)
    name = pathlib.Path(first.path).name
    duration = max(reports[ns]['duration_s'] for ns in drawn)
    head = f'{name}: fleet of {len(runs)} robots, {duration:g} s'
    if same:
        vals, bar = gv.psi_bar, r'$\bar\psi_M$'
        title = (head + rf'; map: $\bar\psi_M$ (eq. 31), M the traced {m0.kind} of extent {m0.extent:.3g} m, '
                 'the same for every robot')
    else:
        regions = ', '.join(f'{ns or "/"}: {m.kind} {m.extent:.3g} m' for ns, m in traced.items())
        vals, bar = gv.psi, r'$\psi$'
        title = (head + rf'; map: $\psi$ ({sc0.node(sc0.spec.field_node)["field.type"]}), not $\bar\psi_M$: the '
                 f'robots trace different regions M ({regions})' + '\nand each climbs its own '
                 + r'$\bar\psi_M$; hollow white circles: the local maximum of its own $\bar\psi_M$ a robot ends near')
    skipped = [ns or '/' for ns in runs if ns not in drawn]
    if skipped:
        title += f'\nnot drawn (no run to draw): {", ".join(skipped)}'
    fig = Figure(figsize=(10, 9), layout='constrained')
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    im = ax.pcolormesh(gv.x, gv.y, vals, cmap='viridis', shading='gouraud', rasterized=True)
    ax.contour(gv.x, gv.y, vals, levels=14, colors='white', linewidths=0.4, alpha=0.5)
    fig.colorbar(im, ax=ax, shrink=0.85, pad=0.01, label=bar)
    lines = {}
    for (ns, q), colour in zip(qs.items(), robot_colours(len(qs))):
        r = reports[ns]
        stride = max(1, len(q) // 20000)
        lines[ns], = ax.plot(q[::stride, 0], q[::stride, 1], color=colour, lw=0.6, alpha=0.95, label=ns or '/')
        ax.plot(*q[0], 'o', ms=7, mfc='white', mec=colour, mew=1.5, ls='')
        ax.plot(*r['centre'], 'X', ms=10, mfc=colour, mec='black', ls='')
        if not r['local_maximum_is_global']:
            ax.plot(*r['local_maximum_psi_bar'], 'o', ms=16, mfc='none', mec='white', mew=1.8, ls='')
    ax.plot(*gmax, marker='*', ms=17, mfc='white', mec='black', ls='', label=r'global max of $\psi$')
    ax.set(title=title, xlabel='$q_1$ [m]', ylabel='$q_2$ [m]', xlim=(x0, x1), ylim=(y0, y1), aspect='equal')
    ax.title.set_fontsize(9)
    ax.legend(loc='lower left', fontsize=8, framealpha=0.85, title='robot (namespace); o start, X final centre',
              title_fontsize=8, ncols=1 if len(qs) <= 8 else 2)
    return fig, ax, lines


def plot_fleet(runs: dict, out, grid: int = 120, dpi: int = 130, reports: dict | None = None) -> str:
    """Draw :func:`fleet_figure` into ``out``; returns the path."""
    fig, _, _ = fleet_figure(runs, grid, reports)
    return _save_run_plot(fig, out, dpi)


# --- batch runs (esdi simulate --grid / --scales --png): what a sweep shows ------------------------

RED = '#d73027'


def sweep_kind(res) -> str:
    """'basin' if the :class:`~esdi_ros.core.simulate.BatchResult` ``res`` is a set of
    initial positions at one dither scale (``esdi simulate --grid``), 'scales' if it is one
    initial position at several scales (``--scales``); a ParameterError otherwise."""
    q0, s = np.asarray(res.initial_position, float), np.asarray(res.scale, float)
    if q0.ndim != 2 or q0.shape[1] != 2 or s.shape != (q0.shape[0],) or q0.shape[0] < 1:
        raise ParameterError(f'res: expected initial_position (B, 2) and scale (B,), got shapes '
                             f'{q0.shape} and {s.shape}')
    if np.all(s == s[0]):
        return 'basin'
    if np.all(q0 == q0[0]):
        return 'scales'
    raise ParameterError('res: neither a grid of initial positions at one dither scale nor one initial '
                         'position at several scales (both vary)')


def sweep_figure(sc, res, tolerance: float, path, windows=None, *, grid: int = 161,
                 landscape_grid: int | None = None, scan: int = 16, tol: float = 1e-3,
                 dpi: int = 120) -> dict:
    """The figure of a batch of runs (:func:`esdi_ros.core.simulate.run_batch`) of the
    source-seeking scenario ``sc`` into the PNG ``path``; a run has converged when the
    centre of its final orbit is within ``tolerance`` (m) of psi's global maximizer
    (``res.distance <= tolerance``, as ``esdi simulate`` counts).

    * A grid of initial positions at one dither scale s (:func:`sweep_kind` 'basin'): the
      basin map -- each start coloured converged / trapped, the final orbit centres, over
      psi_bar_M (eq. 31; :func:`~esdi_ros.core.landscape.psi_bar_grid` on ``grid`` points
      per axis) for the traced curve s (mu/m) M (eq. 24), on the square spanned by the
      starts and the source, padded by half the spacing of the starts; the source marked.
    * One start at several scales s ('scales'): outcome against the dither size s * a
      (a: the radius of the traced disk, or 1 for other curves, so the size is the scale
      factor of M; :class:`~esdi_ros.core.landscape.ScenarioLandscape`): the fraction of
      the runs at each size that converged, and the distance of the final centre from
      the source, with every window of sizes in which Assumption 4 holds shaded.
      ``windows`` (a list of :class:`~esdi_ros.core.landscape.Window` in those sizes):
      default the windows ``esdi landscape --min-radius`` finds over the sizes of the
      sweep -- ``ScenarioLandscape(sc, grid=landscape_grid).windows(min, max, scan,
      tol)``, i.e. ``esdi landscape SC --min-radius --radius-range MIN MAX --scan SCAN
      --tol TOL [--grid N]``.

    Returns the numbers drawn: 'kind', 'runs', 'converged' (count), 'tolerance_m', 'file';
    for a basin map 'trapped' and 'region'; for a sweep 'variable', 'sizes' (B,),
    'converged_runs' (B,), 'distance' (B,), 'fraction_converged' per distinct size, the
    'windows' (as dicts), 'shaded' (the (x0, x1) spans drawn) and 'search' (the search's
    range, scan, tol and grid; None when ``windows`` was given)."""
    from .core import landscape

    if not (np.isfinite(tolerance) and tolerance > 0):
        raise ParameterError(f'tolerance = {tolerance!r}: expected a distance > 0 m', 'tolerance')
    field = sc.field()
    if field.dim != 2:
        raise ParameterError(f'{sc.source}: sweep figures are for the source-seeking graph (a 2-D field), '
                             f'not {sc.graph}')
    kind = sweep_kind(res)
    dist = np.asarray(res.distance, float)
    ok = dist <= tolerance
    star = field.global_maximizer()
    out = {'kind': kind, 'runs': int(ok.size), 'converged': int(ok.sum()), 'tolerance_m': float(tolerance)}
    fig = _figure((8.6, 7.4) if kind == 'basin' else (9.0, 7.0))
    if kind == 'basin':
        out.update(_basin_panel(fig, sc, res, ok, star, grid, landscape))
    else:
        out.update(_scales_panels(fig, sc, res, ok, dist, tolerance, windows, landscape_grid, scan, tol,
                                   landscape))
    fig.suptitle(f"{sc.source}: {out['converged']} of {out['runs']} runs converged\n(final orbit centre "
                 f"within {tolerance:g} m of the source after {res.steps * sc.h:g} s)", fontsize=10.5)
    out['file'] = _save_run_plot(fig, path, dpi, 'png')
    return out


def _basin_panel(fig, sc, res, ok, star, grid, landscape) -> dict:
    q0 = np.asarray(res.initial_position, float)
    pts = np.vstack([q0, star[None]])
    gaps = [np.diff(np.unique(q0[:, i])) for i in range(2)]
    pad = 0.5 * min([float(g.min()) for g in gaps if g.size] or [1.0])     # half the starts' spacing
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    centre, half = (lo + hi) / 2, float((hi - lo).max()) / 2
    region = landscape.Region(centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half)
    s = float(res.scale[0])
    manifold = sc.traced_manifold().scaled(s)
    gv = landscape.psi_bar_grid(sc.field(), manifold, region, grid)
    ax = fig.add_subplot(1, 1, 1)
    im = ax.pcolormesh(gv.x, gv.y, gv.psi_bar, cmap='viridis', shading='gouraud', rasterized=True)
    ax.contour(gv.x, gv.y, gv.psi_bar, levels=14, colors='white', linewidths=0.4, alpha=0.5)
    size = f'disk radius {s * sc.traced_manifold().extent:.4g} m' if sc.manifold().kind == 'disk' \
        else f'{manifold.kind} curve, scale {s:g}'
    fig.colorbar(im, ax=ax, shrink=0.85, label=rf'$\bar\psi_M$ (eq. 31), traced {size}')
    centres = np.asarray(res.centre, float)
    for mask, colour, name in ((ok, GREEN, 'converged'), (~ok, RED, 'trapped')):
        if mask.any():
            ax.plot(q0[mask, 0], q0[mask, 1], 'o', ms=6, mfc=colour, mec='black', mew=0.5, ls='',
                    label=f'start, {name} ({int(mask.sum())})')
            ax.plot(centres[mask, 0], centres[mask, 1], 'x', ms=5, color=colour, ls='',
                    label=f'final orbit centre, {name}')
    ax.plot(*star, marker='*', ms=16, mfc='white', mec='black', ls='', label=r'source (global max of $\psi$)')
    ax.set(xlim=(region.x0, region.x1), ylim=(region.y0, region.y1), aspect='equal',
           xlabel='$q_1$ [m]', ylabel='$q_2$ [m]', title='basin map: where the runs end')
    ax.legend(loc='lower left', fontsize=7.5, framealpha=0.85)
    return {'trapped': int((~ok).sum()), 'region': [float(v) for v in (region.x0, region.x1, region.y0, region.y1)]}


def _scales_panels(fig, sc, res, ok, dist, tolerance, windows, landscape_grid, scan, tol, landscape) -> dict:
    pr = landscape.ScenarioLandscape(sc, grid=landscape_grid)
    sizes = np.asarray(res.scale, float) * pr.size
    search = None
    if windows is None:
        lo, hi = float(sizes.min()), float(sizes.max())
        found = pr.windows(lo, hi, scan, tol)
        windows = found.windows
        search = {'range': [lo, hi], 'scan': scan, 'tol': tol, 'grid': pr.grid,
                  'evaluations': found.evaluations}
    uniq = np.unique(sizes)
    frac = np.array([ok[sizes == v].mean() for v in uniq])
    top, bottom = fig.add_subplot(2, 1, 1), fig.add_subplot(2, 1, 2)
    bottom.sharex(top)
    shaded = []
    for k, w in enumerate(windows):
        for ax in (top, bottom):
            span = ax.axvspan(w.first, w.last, color=BLUE, alpha=0.15, lw=0,
                              label='Assumption 4 holds (esdi landscape)' if k == 0 else None)
        shaded.append((float(span.get_x()), float(span.get_x() + span.get_width())))
    top.plot(uniq, frac, 'o-', color=GREEN, mec='black', ms=6, lw=1.2, label='fraction converged')
    top.set(ylim=(-0.05, 1.05), ylabel='fraction converged')
    for mask, colour, name in ((ok, GREEN, 'converged'), (~ok, RED, 'not converged')):
        if mask.any():
            bottom.semilogy(sizes[mask], np.maximum(dist[mask], 1e-9), 'o', color=colour, mec='black', label=name)
    bottom.axhline(tolerance, color='0.3', ls='--', lw=0.9, label=f'tolerance {tolerance:g} m')
    if pr.is_disk:
        xlabel = f'radius a of the traced disk [m] (scale x {pr.size:.4g} m' + \
            (', (mu/m) times the controller\'s, eq. 24)' if pr.ratio != 1.0 else ')')
    else:
        xlabel = f'scale factor of the dither curve M ({sc.manifold().kind})'
    bottom.set(xlabel=xlabel, ylabel='distance of the final orbit\ncentre from the source [m]')
    for ax in (top, bottom):
        ax.axvline(pr.size, color='0.4', ls=':', lw=1.0)
        ax.grid(alpha=0.3)
        ax.legend(loc='best', fontsize=8, framealpha=0.85)
    q0 = np.asarray(res.initial_position, float)[0]
    top.set_title(f"one start q(0) = ({q0[0]:g}, {q0[1]:g}), {len(uniq)} dither sizes; dotted: the scenario's")
    return {'variable': pr.size_name, 'sizes': sizes.tolist(), 'converged_runs': ok.tolist(),
            'distance': dist.tolist(), 'fraction_converged': [[float(v), float(f)] for v, f in zip(uniq, frac)],
            'windows': [w.as_dict() for w in windows], 'shaded': shaded, 'search': search}
