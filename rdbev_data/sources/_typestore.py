"""The shared rosbags typestore: ROS 2 Humble standard types plus rdbev's sensor types.

Readers register message types they find embedded in a log (MCAP schemas, rosbag2
``message_definitions``, ROS 1 connection headers) into this one store, so
:func:`deserialize` works on every message a reader yields.  A type already in the store
keeps its definition: an embedded definition never replaces a registered one (ROS 1
``std_msgs/Header`` differs from ROS 2's; rosbags converts between them itself).
"""

from __future__ import annotations

import functools

from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg
from rosbags.typesys import get_typestore as _rosbags_typestore
from rosbags.typesys.store import Typestore

from rdbev_data.errors import DecodeError

from ._msgdefs import MSG_DEFINITIONS

__all__ = [
    "deserialize",
    "get_ros1_typestore",
    "get_typestore",
    "message_definition",
    "register_definition",
]


@functools.cache
def get_typestore() -> Typestore:
    """Return the process-wide typestore (created on first use, then shared)."""
    store = _rosbags_typestore(Stores.ROS2_HUMBLE)
    for name, text in MSG_DEFINITIONS.items():
        store.register(get_types_from_msg(text, name))
    return store


@functools.cache
def get_ros1_typestore() -> Typestore:
    """ROS 1 Noetic types plus rdbev's sensor types in their ROS 1 form: the definitions
    and MD5 sums ROS 1 tools expect in a ``.bag`` (``std_msgs/Header`` with ``seq``)."""
    store = _rosbags_typestore(Stores.ROS1_NOETIC)
    for name, text in MSG_DEFINITIONS.items():
        store.register(get_types_from_msg(text.replace("builtin_interfaces/Time", "time"), name))
    return store


def register_definition(msgtype: str, text: str, encoding: str = "ros2msg") -> list[str]:
    """Register the types of an embedded definition that the store lacks.

    ``encoding`` is ``"ros2msg"``, ``"ros1msg"`` or ``"ros2idl"``.  Returns the names newly
    registered.  A definition that does not parse raises :class:`DecodeError`.
    """
    store = get_typestore()
    if msgtype in store.fielddefs or not text.strip():
        return []
    try:
        if encoding == "ros2idl":
            types = get_types_from_idl(text)
        elif encoding in ("ros2msg", "ros1msg", "msg"):
            types = get_types_from_msg(text, msgtype)
        else:
            raise DecodeError(
                f"message definition encoding {encoding!r} of {msgtype!r} is not supported; "
                "expected 'ros2msg', 'ros1msg' or 'ros2idl'"
            )
    except DecodeError:
        raise
    except Exception as exc:  # rosbags raises several parser error types
        raise DecodeError(
            f"cannot parse the embedded definition of {msgtype!r}: {exc}; "
            "re-record with a valid schema or register the type with get_typestore().register()"
        ) from exc
    new = {name: typ for name, typ in types.items() if name not in store.fielddefs}
    if new:
        store.register(new)
    return sorted(new)


def message_definition(msgtype: str) -> str:
    """The ``ros2msg`` definition text of ``msgtype`` with its dependencies appended,
    as MCAP schemas and rosbag2 ``message_definitions`` store it."""
    store = get_typestore()
    if msgtype not in store.fielddefs:
        raise DecodeError(
            f"message type {msgtype!r} is not in the typestore; register it with "
            "get_typestore().register(get_types_from_msg(text, name)) first"
        )
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    return text


def deserialize(msgtype: str, cdr: bytes | memoryview) -> object:
    """Deserialize CDR bytes of ``msgtype`` into a rosbags message object."""
    store = get_typestore()
    if msgtype not in store.fielddefs:
        raise DecodeError(
            f"message type {msgtype!r} is not in the typestore; open the log that embeds its "
            "definition first, or register it with get_typestore().register(...)"
        )
    try:
        return store.deserialize_cdr(cdr, msgtype)
    except Exception as exc:  # struct.error, IndexError, SerdeError from generated code
        raise DecodeError(
            f"cannot deserialize {len(cdr)} bytes as {msgtype!r}: {exc}; "
            "check the stream's message type"
        ) from exc
