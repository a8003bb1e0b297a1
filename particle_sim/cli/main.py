"""`particle-sim`: the command line (SPEC §6), one module per subcommand.

Each subcommand module has `add_parser(subparsers)`, which adds its parser and sets `func`, the
function that runs it with the parsed arguments and returns the exit status. A subcommand that
passes unparsed arguments on (`node`: the ROS arguments) sets `passthrough=True` and finds them in
`args.passthrough_args` (argparse.REMAINDER cannot start with an option such as --ros-args).
"""

from __future__ import annotations

import argparse
import sys

from . import (
    demo_cmd,
    inject_cmd,
    node_cmd,
    replay_cmd,
    run_cmd,
    study_cmd,
    sweep_cmd,
    threshold_cmd,
    warm_up_cmd,
)

SUBCOMMANDS = (node_cmd, run_cmd, inject_cmd, study_cmd, demo_cmd, replay_cmd, sweep_cmd,
               threshold_cmd, warm_up_cmd)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='particle-sim',
        description='Lagrangian particle tracer for rocket-chamber flows (ROS 2 node and tools).')
    subparsers = parser.add_subparsers(dest='command', required=True, metavar='COMMAND')
    for module in SUBCOMMANDS:
        module.add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(sys.argv[1:] if argv is None else argv)
    if extra and not getattr(args, 'passthrough', False):
        parser.error(f'unrecognized arguments: {" ".join(extra)}')
    args.passthrough_args = extra
    return args.func(args)


if __name__ == '__main__':
    sys.exit(main())
