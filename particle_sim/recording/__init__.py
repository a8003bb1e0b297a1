"""particle_sim.recording: MCAP (rosbag2-compatible) and Rerun recordings of a run, and replay.

See docs/RECORDING.md. ``RerunRecorder`` and ``mcap_to_rrd`` are imported on first use, so that
MCAP-only users do not pay for importing ``rerun`` (~0.4 s).
"""

from typing import Any

from .mcap_reader import RecordedMessage, decode, is_complete, iter_messages, read_metadata
from .mcap_writer import McapRecorder, RecordingError, qos_profile_yaml
from .schemas import SchemaError, message_definition

__all__ = [
    "McapRecorder",
    "RecordedMessage",
    "RecordingError",
    "RerunRecorder",
    "SchemaError",
    "decode",
    "is_complete",
    "iter_messages",
    "mcap_to_rrd",
    "message_definition",
    "qos_profile_yaml",
    "read_metadata",
]


def __getattr__(name: str) -> Any:
    if name in ("RerunRecorder", "mcap_to_rrd"):
        from . import rerun_recorder

        return getattr(rerun_recorder, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
