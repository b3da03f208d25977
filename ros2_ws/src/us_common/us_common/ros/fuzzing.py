"""Hypothesis strategies for hostile ROS messages of any type, built from the message's own field types
(for tests: ``hypothesis`` is a test dependency).

Every field is drawn from values a broken or malicious publisher could send: floats with NaN, +-Inf,
huge and denormal values; integers at their type's bounds; frame ids that are empty, wrong or odd
text; sequences empty, too short or too long; byte buffers that do not match the image size they
come with; stamps far in the past and the future. A message always has the right *type* (DDS
cannot deliver another) but any content.
"""
from __future__ import annotations

import copy
import importlib
import math
import re
from typing import Any

from hypothesis import strategies as st

# frame ids, and the node names our graph uses in frame_id (/sim/frame_done), right and wrong
FRAME_IDS = ("", "world", "probe", "panda_link0", "map", "base_link", "Wörld", " world", "probe\n",
             "segmentation", "confidence", "navigator", "admittance")
ODD_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 5e-324, 1e-9, 1.0, -1.0, 0.5)
INT_RANGES = {
    "int8": (-2**7, 2**7 - 1), "uint8": (0, 2**8 - 1), "byte": (0, 255), "octet": (0, 255), "char": (0, 255),
    "int16": (-2**15, 2**15 - 1), "uint16": (0, 2**16 - 1), "int32": (-2**31, 2**31 - 1),
    "uint32": (0, 2**32 - 1), "int64": (-2**63, 2**63 - 1), "uint64": (0, 2**64 - 1),
}
MAX_SEQUENCE = 12  # elements of a numeric or string sequence (beyond any size a node expects)
MAX_BYTES = 4096  # of a byte buffer (images: a few rows of any width)


def _floats(width: int) -> st.SearchStrategy[float]:
    odd = [v for v in ODD_FLOATS if width == 64 or abs(v) < 3e38 and (v == 0 or abs(v) > 1.2e-38)]
    return st.one_of(st.sampled_from(odd), st.floats(width=width, allow_nan=True, allow_infinity=True))


def _integers(kind: str) -> st.SearchStrategy[int]:
    lo, hi = INT_RANGES[kind]
    small = st.integers(max(lo, -3), min(hi, 640))
    return st.one_of(small, st.sampled_from(sorted({lo, hi, max(lo, 0), min(hi, 1)})), st.integers(lo, hi))


def _text() -> st.SearchStrategy[str]:
    return st.one_of(st.sampled_from(FRAME_IDS + ("mono8", "rgb8", "16UC1", "bgr8", "nan", "a,b,c")),
                     st.text(alphabet=st.characters(blacklist_categories=("Cs",)), max_size=24))


def _stamp_seconds() -> st.SearchStrategy[int]:
    return st.one_of(st.sampled_from([0, 1, 5, 1000, 2**31 - 1, -2**31]), st.integers(-2**31, 2**31 - 1))


def _field(type_name: str) -> st.SearchStrategy[Any]:
    """A strategy for one field, from its rosidl type string ('double', 'sequence<float>', 'T[3]', 'pkg/Msg')."""
    fixed = re.fullmatch(r"(.+)\[(\d+)\]", type_name)
    if fixed:
        element, size = fixed.group(1), int(fixed.group(2))
        return st.lists(_field(element), min_size=size, max_size=size)
    sequence = re.fullmatch(r"sequence<([^,>]+)(?:, *(\d+))?>", type_name)
    if sequence:
        element, bound = sequence.group(1), sequence.group(2)
        limit = int(bound) if bound else None
        if element in ("uint8", "octet", "byte", "char"):
            return st.binary(max_size=min(limit or MAX_BYTES, MAX_BYTES))
        return st.lists(_field(element), max_size=min(limit or MAX_SEQUENCE, MAX_SEQUENCE))
    bounded_string = re.fullmatch(r"string<(\d+)>", type_name)
    if type_name == "string" or type_name == "wstring" or bounded_string:
        return _text()
    if type_name in ("double", "float"):
        return _floats(64 if type_name == "double" else 32)
    if type_name == "boolean":
        return st.booleans()
    if type_name in INT_RANGES:
        return _integers(type_name)
    return message(type_name)


def message(msg_type: type | str) -> st.SearchStrategy[Any]:
    """Hostile messages of ``msg_type`` (a message class or 'pkg/Msg' / 'pkg/msg/Msg')."""
    if isinstance(msg_type, str):
        package, _, name = msg_type.rpartition("/")
        msg_type = getattr(importlib.import_module(f"{package.split('/')[0]}.msg"), name)
    fields = msg_type.get_fields_and_field_types()
    if msg_type.__name__ == "Time" and set(fields) == {"sec", "nanosec"}:
        strategies = {"sec": _stamp_seconds(), "nanosec": _integers("uint32")}
    else:
        strategies = {name: _field(kind) for name, kind in fields.items()}
    return st.builds(lambda **values: _fill(msg_type(), values), **strategies)


def _fill(msg: Any, values: dict[str, Any]) -> Any:
    for name, value in values.items():
        setattr(msg, name, value)
    return msg


def _leaves(msg: Any, prefix: tuple = ()) -> list[tuple[tuple, str]]:
    """(path, rosidl type) of every field of ``msg``, and of every element of its numeric sequences."""
    out = []
    for name, kind in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        path = (*prefix, name)
        out.append((path, kind))
        if hasattr(value, "get_fields_and_field_types"):
            out += _leaves(value, path)
        element = re.fullmatch(r"sequence<(double|float|string)>|(double|float)\[\d+\]", kind)
        if element:
            out += [((*path, i), element.group(1) or element.group(2)) for i in range(len(value))]
    return out


def _replaced(template: Any, path: tuple, value: Any) -> Any:
    msg = copy.deepcopy(template)
    target = msg
    for step in path[:-1]:
        target = target[step] if isinstance(step, int) else getattr(target, step)
    last = path[-1]
    if isinstance(last, int):
        target[last] = value
    else:
        setattr(target, last, value)
    return msg


def mutated(template: Any) -> st.SearchStrategy[Any]:
    """``template`` (a valid message) with one field or sequence element replaced by a hostile value."""
    leaves = _leaves(template)
    return st.sampled_from(leaves).flatmap(
        lambda leaf: _field(leaf[1]).map(lambda value, path=leaf[0]: _replaced(template, path, value)))


def hostile(msg_type: type, template: Any | None = None) -> st.SearchStrategy[Any]:
    """Any content (`message`), and, given a valid ``template``, that message broken in one place."""
    return message(msg_type) if template is None else st.one_of(message(msg_type), mutated(template))
