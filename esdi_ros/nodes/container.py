"""The ``container`` executable: several of the package's nodes in one process, on one
executor -- rclpy's equivalent of a component container.

Usage (a ROS install; ``esdi run --compose`` starts it the same way)::

    ros2 run esdi_ros container --nodes plant sensor highpass controller \\
        --ros-args --params-file config/fig4_disk_a1.yaml

``--nodes`` names nodes of the package by their default names (those of the graphs in
:mod:`esdi_ros.core.graphs` and the tool nodes: recorder, field_map, fleet_clock), each
optionally in a namespace (``a05/plant``: the plant of robot a05, whose fully qualified
name is /a05/plant); each is created with that name and reads its section of the
parameter files, exactly as when it runs alone.  In one process the messages between the
nodes are handed over directly while no subscriber outside the process listens
(:mod:`esdi_ros.nodes.intraprocess`; else through Fast DDS, without network stack or
second interpreter), the nodes on /clock share one time source, and the loop runs several
times faster than with one process per node (bench/graph.py).  The process
runs until every node has ended by itself or it gets SIGINT / SIGTERM; then the nodes
stop in order: the recorder last, after the others' messages are acknowledged
(:func:`esdi_ros.nodes.runtime.run_nodes`).  A node that fails is named in the error line
and on the status channel (:mod:`esdi_ros.nodes.status`).  Exit codes as for one node:
0, 1 (a node failed), 2 (bad command line or parameters).
"""
from __future__ import annotations

import argparse
import importlib
import sys

from ..core import graphs
from .runtime import run_nodes

NAME = 'container'


def node_classes(names) -> list:
    """[(rclpy Node class, namespace or None)] of ``names`` ('plant', 'a05/plant';
    ValueError naming the bad one)."""
    known = graphs.composable_nodes()
    seen, out = set(), []
    for full in names:
        ns, _, name = full.strip('/').rpartition('/')
        if name not in known:
            raise ValueError(f'--nodes: no node {name!r} in the package (nodes: {", ".join(sorted(known))})')
        if full.strip('/') in seen:
            raise ValueError(f'--nodes: node {full!r} is named twice')
        seen.add(full.strip('/'))
        spec = known[name]
        out.append((getattr(importlib.import_module(spec.module), spec.cls), f'/{ns}' if ns else None))
    return out


def main(args=None) -> int:
    argv = list(sys.argv if args is None else args)
    own = argv[1:argv.index('--ros-args')] if '--ros-args' in argv else argv[1:]
    parser = argparse.ArgumentParser(prog=NAME, description='several esdi_ros nodes in one process')
    parser.add_argument('--nodes', nargs='+', required=True, metavar='NODE')
    try:
        opts = parser.parse_args(own)
        classes = node_classes(opts.nodes)
    except ValueError as err:
        print(f'{NAME}: error: {err}', file=sys.stderr)
        return 2
    except SystemExit as exit_:                     # argparse printed its usage
        return int(exit_.code or 0)
    return run_nodes([c for c, _ in classes], argv, label=NAME, namespaces=[ns for _, ns in classes])


if __name__ == '__main__':
    sys.exit(main())
