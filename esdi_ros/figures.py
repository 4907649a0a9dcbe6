"""Reproductions of the paper's Figs. 2, 3 and 4 from the offline simulator (matplotlib, Agg).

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

import pathlib

import numpy as np
from numpy.polynomial import polynomial as P

from .core import averaging, landscape, scenario, simulate as sim

CONFIG = pathlib.Path(__file__).resolve().parents[1] / 'config'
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
