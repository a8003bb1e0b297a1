"""`particle-sim inject FILE`: publish an injection request file to a running node."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

DEFAULT_TOPIC = '/particle_sim/inject'
DELIVERY_TIMEOUT = 2.0  # s to wait for the node to acknowledge the request


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        'inject', help='publish an injection request to a running node',
        description='Publish the text of an injection request file (YAML or JSON, SPEC §4) once '
        'on the node\'s inject topic, as soon as the node subscribes.')
    p.add_argument('file', type=Path, help='request file (YAML or JSON)')
    p.add_argument('--topic', default=DEFAULT_TOPIC, help=f'topic (default {DEFAULT_TOPIC})')
    p.add_argument('--wait', type=float, default=10.0, metavar='S',
                   help='seconds to wait for a subscriber (default 10)')
    p.set_defaults(func=run)


def publish_requests(node, publisher, texts: list[str], wait: float) -> bool:
    """Publish each of `texts` once `publisher` has a subscriber (waiting up to `wait` s,
    spinning `node`), then wait until they are acknowledged. False if no subscriber appeared."""
    import rclpy
    from rclpy.duration import Duration
    from std_msgs.msg import String

    deadline = time.monotonic() + wait
    while publisher.get_subscription_count() == 0:
        if time.monotonic() > deadline:
            return False
        rclpy.spin_once(node, timeout_sec=0.05)
    for text in texts:
        publisher.publish(String(data=text))
    publisher.wait_for_all_acked(Duration(seconds=DELIVERY_TIMEOUT))
    return True


def run(args: argparse.Namespace) -> int:
    try:
        text = args.file.read_text()
    except OSError as exc:
        print(f'particle-sim inject: cannot read {args.file}: {exc.strerror}', file=sys.stderr)
        return 2
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String

    rclpy.init()
    try:
        node = rclpy.create_node('particle_sim_inject', start_parameter_services=False)
        publisher = node.create_publisher(
            String, args.topic, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
        if not publish_requests(node, publisher, [text], args.wait):
            print(f'particle-sim inject: no subscriber on {args.topic} within {args.wait} s '
                  '(is the node running, with the same ROS_DOMAIN_ID?)', file=sys.stderr)
            return 1
        print(f'published {args.file} on {args.topic}')
        return 0
    finally:
        rclpy.try_shutdown()
