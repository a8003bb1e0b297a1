"""The node's QoS profiles, chosen deliberately (all reliable, volatile unless said):

- `~/particles` depth 5: reliable, so a bag or a test sees every frame while the queue stays
  shallow (a slow subscriber gets the newest frames, not a growing backlog); best-effort
  subscribers (RViz's sensor preset) match too.
- `~/markers` depth 2 (particles, trails, impacts, fates: volatile); `~/chamber` depth 1,
  transient local (the latched outline: a late RViz still gets it). Two topics, so that no
  topic mixes durabilities and a transient-local subscriber of either matches.
- `~/events` depth 1000: a boundary crossing of many particles arrives as a burst (echo with
  `--qos-history keep_all --qos-reliability reliable` to see all of it).
- `/tf_static` depth 1, transient local (tf2's static broadcaster profile).
- `/diagnostics` depth 10, `/clock` depth 1; `~/inject`, `~/inject_cloud` and
  `/clicked_point` reliable and KEEP_ALL: a flood waits in the reader (and DDS slows a reliable
  sender) while a tick runs, instead of being overwritten unseen (a request the node never
  takes is one it cannot count: a depth-100 `~/inject_cloud` lost 200 of 477 clouds of a flood
  on a loaded machine, issue 17).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ..recording.mcap_writer import qos_profile_yaml

CLOUD_QOS = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
MARKER_QOS = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
EVENT_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
CLOCK_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE)
INPUT_QOS = QoSProfile(depth=1000, history=HistoryPolicy.KEEP_ALL,
                       reliability=ReliabilityPolicy.RELIABLE)


def qos_yaml(qos: QoSProfile) -> str:
    """The offered_qos_profiles YAML of a bag's topic for `qos`."""
    return qos_profile_yaml(
        depth=qos.depth,
        history='keep_all' if qos.history == HistoryPolicy.KEEP_ALL else 'keep_last',
        durability='transient_local'
        if qos.durability == DurabilityPolicy.TRANSIENT_LOCAL else 'volatile')
