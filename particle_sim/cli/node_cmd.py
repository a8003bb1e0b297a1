"""`particle-sim node [--serve-web [PORT]] [ROS ARGS]`: the node, as `ros2 run particle_sim
particle_sim_node`; `--serve-web` also serves Rerun's web viewer of the live run (the
`record.web_port` parameter)."""

from __future__ import annotations

import argparse

WEB_PORT = 9090


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        'node', help='run the particle_sim node',
        description='Run the particle_sim node (the same as `ros2 run particle_sim '
        'particle_sim_node`), e.g. `particle-sim node --ros-args --params-file '
        'msg_configs/bv_reference.yaml -p real_time_factor:=0.05`.')
    p.add_argument('--serve-web', type=int, nargs='?', const=WEB_PORT, default=0, metavar='PORT',
                   help='serve the Rerun web viewer of the live particles on '
                   f'http://localhost:PORT (default {WEB_PORT}; its data stream on PORT + 1); '
                   'the same as -p record.web_port:=PORT')
    p.set_defaults(func=run, passthrough=True)


def run(args: argparse.Namespace) -> int:
    from ..ros.node_start import main

    ros_args = list(args.passthrough_args)
    if args.serve_web:
        ros_args += ['--ros-args', '-p', f'record.web_port:={args.serve_web}']
    main(['particle-sim'] + ros_args)
    return 0
