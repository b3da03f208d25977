"""One line of text for one ROS message (``usscan echo``): dotted field names, arrays shortened.

    header.stamp.sec=12 header.stamp.nanosec=5 header.frame_id='probe' height=256 width=256
    encoding='mono8' is_bigendian=0 step=256 data=[0, 3, 17, 9, ... (65536 values)]

Works on any generated ROS 2 Python message (anything with ``get_fields_and_field_types``); no
ROS context is needed.
"""
from __future__ import annotations

from typing import Any

SHOWN_ITEMS = 4  # array items printed before "... (N values)"


def _is_message(value: Any) -> bool:
    return hasattr(value, "get_fields_and_field_types")


def _scalar(value: Any) -> str:
    if isinstance(value, float):
        return format(value, ".6g")
    if isinstance(value, (str, bytes)):
        return repr(value)
    if hasattr(value, "item") and getattr(value, "shape", None) == ():  # numpy scalar
        return _scalar(value.item())
    return str(value)


def _value(value: Any, shown: int) -> str:
    if _is_message(value):
        return "{" + " ".join(_fields(value, "", shown)) + "}"
    if isinstance(value, (str, bytes)):
        return _scalar(value)
    try:
        items = list(value)
    except TypeError:
        return _scalar(value)
    text = ", ".join(_value(v, shown) for v in items[:shown])
    if len(items) > shown:
        return f"[{text}, ... ({len(items)} values)]"
    return f"[{text}]"


def _fields(msg: Any, prefix: str, shown: int) -> list[str]:
    parts: list[str] = []
    for name in msg.get_fields_and_field_types():
        value = getattr(msg, name)
        if _is_message(value):
            parts += _fields(value, f"{prefix}{name}.", shown)
        else:
            parts.append(f"{prefix}{name}={_value(value, shown)}")
    return parts


def message_line(msg: Any, shown: int = SHOWN_ITEMS) -> str:
    """The message as ``field=value`` pairs on one line; nested messages as ``outer.inner=value``.

    Args:
        msg: a generated ROS 2 message.
        shown: array items printed before the rest is summarised as ``... (N values)``.

    Raises:
        TypeError: ``msg`` is not a ROS message.
        ValueError: ``shown`` < 1.
    """
    if not _is_message(msg):
        raise TypeError(f"not a ROS message: {type(msg).__name__}")
    if shown < 1:
        raise ValueError(f"shown must be >= 1, got {shown}")
    return " ".join(_fields(msg, "", shown))
