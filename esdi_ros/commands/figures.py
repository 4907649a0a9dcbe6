"""``esdi figures --out DIR``: the paper's Figs. 2, 3 and 4 reproduced as PNG files."""
from __future__ import annotations

import json
import pathlib

from ..core.errors import ParameterError

NAME = 'figures'
HELP = ("write PNG reproductions of the paper's Figs. 2, 3 and 4 (psi_bar_a with the simulated "
        'trajectories) and print the numbers they show')


def add_arguments(p):
    p.add_argument('--out', required=True, metavar='DIR', help='directory for fig2.png, fig3.png, fig4.png')
    p.add_argument('--dpi', type=int, default=120, help='image resolution (default 120)')
    p.add_argument('--grid', type=int, default=221, metavar='N',
                   help='Fig. 4 heat-map resolution N x N (default 221: 0.1 m on [-11, 11]^2)')
    p.add_argument('--json', action='store_true', help='print the numbers as JSON')


def run(args) -> int:
    from .. import figures
    if args.dpi < 20 or args.dpi > 600:
        raise ParameterError(f'--dpi {args.dpi}: expected 20 .. 600')
    if args.grid < 8:
        raise ParameterError(f'--grid {args.grid}: expected at least 8 points per axis')
    try:
        pathlib.Path(args.out).mkdir(parents=True, exist_ok=True)     # fail before simulating
        numbers = figures.write_all(args.out, dpi=args.dpi, grid=args.grid)
    except OSError as err:
        raise ParameterError(f'--out {args.out}: cannot write the figures: {err.strerror or err}') from None
    if args.json:
        print(json.dumps(numbers, indent=2))
        return 0
    f2, f3, f4 = numbers['fig2'], numbers['fig3'], numbers['fig4']
    print(f"wrote {f2['file']}, {f3['file']}, {f4['file']}")
    for a in (0.4, 0.7):
        m = ', '.join(f'{x:.4f}' for x in f2[a]['psi_bar_maximizers'])
        print(f"  Fig. 2, a = {a:g}: theta_hat (mean over the last dither period, t = "
              f"{f2[a]['duration_s']:g} s) = {f2[a]['theta_hat_last_period_mean']:.4f}; maxima of psi_bar_a: {m}")
    print(f"  Fig. 3, a(0) = 1, a' = -eps^2 a: theta_hat = {f3['theta_hat_last_period_mean']:.4f} at "
          f"{f3['duration_s']:g} s (a = {f3['final_amplitude']:.2g}); global maximizer of psi: 1")
    for a in (0.5, 1.0):
        c = f4[a]['centre']
        print(f"  Fig. 4, a = {a:g}: orbit centre ({c[0]:.4g}, {c[1]:.4g}) m, radius {f4[a]['radius']:.4g} m, "
              f"{f4[a]['distance_to_source']:.3g} m from the source")
    return 0
