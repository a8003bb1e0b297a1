"""ROS 2 message definitions (``ros2msg`` schema text) for MCAP recording.

The text is built the way rosbag2's MCAP storage plugin builds it: the ``.msg`` file of the type,
then each nested type once, depth first in sorted order, as a line of 80 ``=``, a line
``MSG: pkg/Type`` and that type's ``.msg`` file. Files are looked up in ``share/<pkg>/msg/`` under
every prefix of ``AMENT_PREFIX_PATH`` and ``sys.prefix``, then through ``ament_index_python``.
"""

from __future__ import annotations

import functools
import json
import os
import sys
from pathlib import Path

__all__ = ["SchemaError", "message_definition", "type_hash"]

_PRIMITIVES = frozenset(
    "bool byte char float32 float64 int8 uint8 int16 uint16 int32 uint32 int64 uint64 "
    "string wstring".split()
)
_SEPARATOR = "=" * 80


class SchemaError(LookupError):
    """A message type name is malformed or its ``.msg`` file is not installed."""


def _split(type_name: str) -> tuple[str, str]:
    """``'pkg/msg/Type'`` or ``'pkg/Type'`` -> ``('pkg', 'Type')``."""
    parts = type_name.split("/")
    if len(parts) == 3 and parts[1] == "msg":
        parts = [parts[0], parts[2]]
    if len(parts) != 2 or not all(p.isidentifier() for p in parts):
        raise SchemaError(f"not a ROS 2 message type name: {type_name!r}")
    return parts[0], parts[1]


@functools.cache
def _share_dir(package: str) -> Path:
    """``share/<package>`` under AMENT_PREFIX_PATH, this Python's prefix, or the ament index."""
    prefixes = os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) + [sys.prefix]
    for prefix in filter(None, prefixes):
        share = Path(prefix, "share", package)
        if share.is_dir():
            return share
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory(package))
    except (ImportError, LookupError, OSError) as exc:
        raise SchemaError(f"ROS package {package!r} not found: {exc}") from exc


def _msg_text(package: str, name: str) -> str:
    path = _share_dir(package) / "msg" / f"{name}.msg"
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise SchemaError(f"no definition for {package}/msg/{name}: {exc}") from exc


def _dependencies(text: str, package: str) -> list[str]:
    """Sorted nested type names (``pkg/Type``) used by the fields of a ``.msg`` text."""
    deps = set()
    for line in text.splitlines():
        tokens = line.split("#", 1)[0].split()
        if len(tokens) < 2:
            continue
        base = tokens[0].split("[", 1)[0].split("<=", 1)[0]
        if base in _PRIMITIVES:
            continue
        deps.add(base if "/" in base else f"{package}/{base}")
    return sorted(deps)


@functools.cache
def message_definition(type_name: str) -> str:
    """Full concatenated ``ros2msg`` definition of e.g. ``'sensor_msgs/msg/PointCloud2'``.

    Raises SchemaError if the type or one of its nested types is not installed.
    """
    package, name = _split(type_name)
    seen: set[str] = set()

    def expand(pkg: str, typ: str) -> str:
        text = _msg_text(pkg, typ)
        for dep in _dependencies(text, pkg):
            if dep not in seen:
                seen.add(dep)
                text += f"\n{_SEPARATOR}\nMSG: {dep}\n" + expand(*_split(dep))
        return text

    return expand(package, name)


@functools.cache
def type_hash(type_name: str) -> str | None:
    """The ``RIHS01_...`` type hash of an installed message type, or None if unknown."""
    package, name = _split(type_name)
    try:
        path = _share_dir(package) / "msg" / f"{name}.json"
        hashes = json.loads(path.read_text(encoding="utf-8"))["type_hashes"]
    except (SchemaError, OSError, ValueError, KeyError):
        return None
    full = f"{package}/msg/{name}"
    return next((h["hash_string"] for h in hashes if h.get("type_name") == full), None)
