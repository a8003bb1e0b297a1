"""`particle-sim node [ROS ARGS]`: the node, as `ros2 run particle_sim particle_sim_node`."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        'node', help='run the particle_sim node',
        description='Run the particle_sim node (the same as `ros2 run particle_sim '
        'particle_sim_node`), e.g. `particle-sim node --ros-args --params-file '
        'msg_configs/bv_reference.yaml -p real_time_factor:=0.05`.')
    p.set_defaults(func=run, passthrough=True)


def run(args: argparse.Namespace) -> int:
    from ..ros.node import main

    main(['particle-sim'] + args.passthrough_args)
    return 0
