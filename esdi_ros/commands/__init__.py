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
    """The scenario of ``args`` with --set and --duration applied: one robot's (sections
    resolved as :mod:`esdi_ros.core.fleet` resolves them, ``/**/plant`` included; a fleet
    of several robots is an error naming the commands that take fleets)."""
    from ..core import fleet
    from ..core.errors import ScenarioError
    sets = list(args.sets)
    fl = fleet.load(args.scenario, sets, getattr(args, 'namespace', None))
    if len(fl) > 1 or fl.fleet:
        raise ScenarioError(f'{args.scenario}: esdi.robots: a fleet file; this takes the scenario of one robot '
                            '(esdi run, esdi simulate, esdi check and esdi plot take fleets)')
    sc = fl.first
    if getattr(args, 'duration', None) is not None:
        sc = sc.with_overrides(sets + [f'{sc.plant_node}.duration={args.duration!r}'])
    return sc


def add_namespace_argument(p: argparse.ArgumentParser):
    p.add_argument('--namespace', default=None, metavar='NS',
                   help="run a single-robot scenario's graph under the ROS namespace NS (/NS/position, ...; "
                   '/clock stays global); a fleet file (esdi.robots) names its own namespaces')


def load_fleet(args):
    """The scenario or fleet of ``args`` (:func:`esdi_ros.core.fleet.load`) with --set,
    --duration and --namespace applied (the file read and validated once)."""
    import os

    from ..core import fleet, graphs, scenario
    path = os.fspath(args.scenario)
    doc = scenario.read_document(path)
    esdi = next((v for k, v in doc.items() if str(k).lstrip('/') == 'esdi'), None) if isinstance(doc, dict) else None
    params = esdi.get('ros__parameters') if isinstance(esdi, dict) else None
    plant = graphs.GRAPHS[fleet._graph_of(params if isinstance(params, dict) else {})].plant
    extra = [f'/**/{plant}.{k}={v!r}' for k, v in (('duration', getattr(args, 'duration', None)),
                                                   ('mode', getattr(args, 'mode', None))) if v is not None]
    return fleet.from_fleet_document(doc, path, list(args.sets) + extra, getattr(args, 'namespace', None))
