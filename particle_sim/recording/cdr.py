"""A minimal little-endian CDR (XCDR1, as rmw_fastrtps) writer for messages built from numpy.

rclpy's `publish` takes the CDR bytes of a message, so the hot messages (the live PointCloud2 and
the MarkerArray) are written here straight from numpy arrays, without one Python object per
point, and the same bytes go to the MCAP recorder. Alignment is relative to the end of the
4-byte encapsulation header, as in Fast CDR; tests compare the output with
`rclpy.serialization.serialize_message` byte for byte.
"""

from __future__ import annotations

import struct

import numpy as np

ENCAPSULATION_CDR_LE = b'\x00\x01\x00\x00'


class CdrWriter:
    """Appends CDR primitives, strings and numpy arrays; `bytes()` joins them once."""

    def __init__(self) -> None:
        self._chunks: list[bytes | memoryview] = [ENCAPSULATION_CDR_LE]
        self._size = 0  # bytes after the encapsulation header

    def _align(self, n: int) -> None:
        pad = -self._size % n
        if pad:
            self._chunks.append(b'\x00' * pad)
            self._size += pad

    def _put(self, fmt: str, align: int, *values) -> None:
        self._align(align)
        data = struct.pack('<' + fmt, *values)
        self._chunks.append(data)
        self._size += len(data)

    def uint8(self, value: int) -> None:
        self._put('B', 1, value)

    def boolean(self, value: bool) -> None:
        self._put('?', 1, value)

    def int32(self, value: int) -> None:
        self._put('i', 4, value)

    def uint32(self, value: int) -> None:
        self._put('I', 4, value)

    def float32s(self, *values: float) -> None:
        self._put(f'{len(values)}f', 4, *values)

    def float64s(self, *values: float) -> None:
        self._put(f'{len(values)}d', 8, *values)

    def string(self, text: str) -> None:
        data = text.encode() + b'\x00'
        self.uint32(len(data))
        self._chunks.append(data)
        self._size += len(data)

    def array(self, values: np.ndarray, align: int, count: int | None = None) -> None:
        """A sequence: its element count (default len(values)), then the raw array bytes."""
        values = np.ascontiguousarray(values)
        self.uint32(len(values) if count is None else count)
        if values.size:
            self._align(align)
            self._chunks.append(memoryview(values).cast('B'))
            self._size += values.nbytes

    def header(self, stamp_ns: int, frame_id: str) -> None:
        """std_msgs/Header: builtin_interfaces/Time (int32 sec, uint32 nanosec), frame_id."""
        sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
        self.int32(sec)
        self.uint32(nanosec)
        self.string(frame_id)

    def bytes(self) -> bytes:
        return b''.join(self._chunks)
