"""The ``esdi`` command: one sub-command per module of :mod:`esdi_ros.commands`.

Each command module defines ``NAME``, ``HELP``, ``add_arguments(parser)`` and
``run(args) -> int``.  Errors that esdi_ros raises on purpose (:class:`EsdiError`,
bad files, bad values) are printed as one line ``esdi <command>: error: ...`` with
exit code 2; anything else is a bug and keeps its trace.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from .core.errors import EsdiError

#: sub-commands in the order ``esdi --help`` lists them
COMMANDS = ('simulate', 'run', 'check', 'plot', 'bag', 'replay', 'figures', 'landscape')


def _modules():
    for name in COMMANDS:
        try:
            yield importlib.import_module(f'esdi_ros.commands.{name}')
        except ModuleNotFoundError as err:
            if err.name != f'esdi_ros.commands.{name}':
                raise


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='esdi', description='Extremum-seeking source seeking with double integrators: '
        'offline simulation, the ROS 2 node graph, recorded runs and the paper figures.')
    sub = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for mod in _modules():
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run, _name=mod.NAME)
    return parser


def as_flag(err: EsdiError) -> str:
    """The error's message with the core's argument name (``region = ...``) as the
    command's flag (``--region ...``)."""
    text, arg = str(err), getattr(err, 'argument', None)
    if arg and text.startswith(f'{arg} = '):
        return f'--{arg.replace("_", "-")} {text[len(arg) + 3:]}'
    return text


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except EsdiError as err:
        print(f'esdi {args._name}: error: {as_flag(err)}', file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f'esdi {args._name}: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())
