"""``esdi plot BAG --out FILE.png``: a recorded run like the paper's Fig. 4 (source
seeking) or Figs. 2-3 (classical extremum seeking).

Source seeking.  Top: the trajectory q(t) over heat maps of psi_bar_M (eq. 31, for the
region the mass's dither traces, (mu/m) u; :func:`esdi_ros.core.landscape.psi_bar_grid`)
and of psi, with the start, the final orbit centre, the global maximizer of psi and the
nearest local maximizer of psi_bar_M.  Below: the time series of the measurement y, the
filter state eta, the high-passed signal y - eta and the force magnitude |f|.

Classical ES (:func:`esdi_ros.figures.plot_es_run`).  Top left, as Fig. 2: psi (eq. 18) and psi_bar_a
(eq. 19 corrected) for a = the amplitude at the end of the run, with theta_hat's
trajectory drawn on psi_bar_a, theta_hat(0), its mean over the last dither period and the
maxima of psi_bar_a.  Top right: with a shrinking amplitude, as Fig. 3, psi_bar_a over
(theta, a) with the trajectory (theta_hat(t), a(t)); with a constant one, theta_hat(t)
(Fig. 2, below).  Below: y and eta, y - eta, theta and theta_hat, and a over time.
A fleet's bag (several robots, one namespace each): every robot's trajectory on one map
(:func:`esdi_ros.figures.plot_fleet`: psi_bar_M if every robot traces the same region M,
else psi, as the title says; one colour per robot, the legend by namespace);
``--namespace NS`` plots robot NS alone, as above.

The panels are :mod:`esdi_ros.figures`' (``psi_bar_panel``, ``theta_hat_panel``,
``amplitude_map_panel``), and so are the plots themselves (:func:`esdi_ros.figures.plot_run`):
plotting lives in one module.
"""
from __future__ import annotations

from .. import figures
from ..core.errors import ParameterError

NAME = 'plot'
HELP = ("plot a recorded run (bag): trajectory over heat maps of psi_bar_M and psi (like the paper's "
        "Fig. 4) and the time series of y, eta, y - eta and |f|; classical ES: psi and psi_bar_a with "
        "theta_hat (like Figs. 2-3) and y, eta, y - eta, theta, a")


def add_arguments(p):
    p.add_argument('bag', help='bag directory (or .mcap file)')
    p.add_argument('--out', '--png', dest='out', required=True, metavar='FILE.png',
                   help='image file to write (.png, .pdf, .svg)')
    p.add_argument('--grid', type=int, default=120, metavar='N', help='heat-map resolution N x N (default 120)')
    p.add_argument('--dpi', type=int, default=130, help='resolution of raster images (default 130)')
    p.add_argument('--namespace', default=None, help="the graph's namespace in the bag (default: the only one; a "
                   "fleet's bag: every robot on one map)")


def run(args) -> int:
    from ..core import recording
    if args.grid < 8:
        raise ParameterError(f'--grid {args.grid}: expected at least 8 points per axis')
    if args.namespace is None:
        runs = recording.read_fleet(args.bag)
        if recording.is_fleet(runs):
            print(f'wrote {figures.plot_fleet(runs, args.out, grid=args.grid, dpi=args.dpi)}')
            return 0
        (r,) = runs.values()
    else:
        r = recording.read_run(args.bag, args.namespace)
    path = figures.plot_run(r, args.out, grid=args.grid, dpi=args.dpi)
    print(f'wrote {path}')
    return 0
