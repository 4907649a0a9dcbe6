"""Sub-commands of the ``esdi`` tool (see :mod:`esdi_ros.cli`)."""
import argparse


def add_scenario_arguments(p: argparse.ArgumentParser, duration: bool = True):
    """The arguments that every scenario-driven command shares."""
    p.add_argument('scenario', help='scenario parameter file (config/*.yaml)')
    p.add_argument('--set', dest='sets', action='append', default=[], metavar='NODE.PARAM=VALUE',
                   help='override a parameter, e.g. --set controller.manifold.radius=0.5 (repeatable)')
    if duration:
        p.add_argument('--duration', type=float, default=None, metavar='SECONDS',
                       help="simulated time (default: the plant's duration parameter)")


def load_scenario(args):
    """The scenario of ``args`` with --set and --duration applied."""
    from ..core import scenario
    sets = list(args.sets)
    sc = scenario.load(args.scenario, sets)
    if getattr(args, 'duration', None) is not None:
        sc = sc.with_overrides(sets + [f'{sc.plant_node}.duration={args.duration!r}'])
    return sc
