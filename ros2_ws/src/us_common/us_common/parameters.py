"""Node parameter specs (ROS-free): name, default, range, unit, description; checks; parameter files.

Every node describes its parameters as a tuple of `ParameterSpec`. `us_common.ros.parameters`
declares them on a node (with ROS descriptors and ranges) and validates changes with `check`;
`parameter_file_mismatches` keeps a node's ``config/*.yaml`` in step with its specs.
"""
from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

KINDS = (bool, int, float, str)


class ParameterError(ValueError):
    """A parameter value that cannot be used; ``name`` is the ROS parameter name.

    Args:
        name: the ROS parameter name.
        message: what is wrong (the error reads "parameter 'name': message").
    """

    def __init__(self, name: str, message: str) -> None:
        super().__init__(f"parameter '{name}': {message}")
        self.name = name


@dataclass(frozen=True)
class ParameterSpec:
    """One ROS parameter.

    Args:
        name: ROS parameter name (dots for nesting, as in the YAML file).
        default: default value; its type (bool, int, float, str; for arrays the element type)
            fixes the ROS type.
        description: what it does, for ``ros2 param describe``.
        unit: SI unit of the value ('' for none).
        low: inclusive lower bound of a number (of each element of an array).
        high: inclusive upper bound, given with ``low``.
        length: number of elements of an array parameter; None for a scalar.
        choices: allowed values of a string parameter.
        dynamic: may change while the node runs (else read-only).
    """

    name: str
    default: Any
    description: str
    unit: str = ""
    low: float | None = None
    high: float | None = None
    length: int | None = None
    choices: tuple[str, ...] | None = None
    dynamic: bool = False

    def __post_init__(self) -> None:
        if (self.low is None) != (self.high is None):
            raise ValueError(f"spec '{self.name}': give both low and high, or neither")
        if self.kind not in KINDS:
            kinds = [k.__name__ for k in KINDS]
            raise ValueError(f"spec '{self.name}': default {self.default!r} is not one of {kinds}")
        self.check(self.default)

    @property
    def kind(self) -> type:
        """Element type: bool, int, float or str."""
        return type(self.default[0]) if self.length is not None else type(self.default)

    @property
    def ros_default(self) -> Any:
        """The default as ROS takes it (arrays as lists)."""
        return list(self.default) if self.length is not None else self.default

    @property
    def text(self) -> str:
        """Description with the unit."""
        return self.description + (f" [{self.unit}]" if self.unit else "")

    def check(self, value: Any) -> Any:
        """The value normalised (ints given for floats as floats, arrays as tuples).

        Raises:
            ParameterError: wrong type, length, a value outside the range or the choices, or
                a non-finite number; the message names the parameter and the rule.
        """
        if self.length is None:
            return self._element(value, value)
        if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != self.length:
            raise ParameterError(self.name, f"must be a list of exactly {self.length} {self.kind.__name__} "
                                            f"values, got {value!r}")
        shown = list(value)
        return tuple(self._element(v, shown) for v in shown)

    def _element(self, item: Any, shown: Any) -> Any:
        kind = self.kind
        if kind is str:
            if not isinstance(item, str):
                raise ParameterError(self.name, f"must be a string, got {shown!r}")
            if self.choices is not None and item not in self.choices:
                raise ParameterError(self.name, f"must be one of {list(self.choices)}, got {item!r}")
            return item
        if kind is bool:
            if not isinstance(item, bool):
                raise ParameterError(self.name, f"must be true or false, got {shown!r}")
            return item
        if isinstance(item, bool) or not isinstance(item, (int, float)):
            raise ParameterError(self.name, f"must be a number, got {shown!r}")
        if not math.isfinite(item):
            raise ParameterError(self.name, f"must be finite, got {shown!r}")
        if kind is int and not float(item).is_integer():
            raise ParameterError(self.name, f"must be an integer, got {shown!r}")
        number = kind(item)
        if self.low is not None and not self.low <= number <= self.high:
            raise ParameterError(self.name, f"{number} is outside [{self.low}, {self.high}] {self.unit}".rstrip())
        return number


def check_values(specs: Iterable[ParameterSpec], values: Mapping[str, Any]) -> dict[str, Any]:
    """{name: checked value} of every spec, defaults for the names ``values`` lacks.

    Args:
        specs: the parameter specs.
        values: {name: value} given.

    Returns:
        {name: checked value} of every spec.

    Raises:
        ParameterError: a value fails its spec, or ``values`` names a parameter no spec has.
    """
    specs = tuple(specs)
    known = {s.name for s in specs}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ParameterError(unknown[0], f"unknown parameter (known: {sorted(known)})")
    return {s.name: s.check(values[s.name] if s.name in values else s.default) for s in specs}


def flatten_parameters(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested YAML mapping -> {dotted name: value}.

    Args:
        tree: the nested mapping.
        prefix: prepended to every name (ends with "." when not empty).

    Returns:
        {dotted name: value}.
    """
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten_parameters(value, name + "."))
        else:
            out[name] = value
    return out


def read_parameter_file(path: str | Path, node: str = "/**") -> dict[str, Any]:
    """{dotted name: value} of one node's ``ros__parameters`` in a ROS parameter file.

    Args:
        path: the YAML parameter file.
        node: the node's key in the file (default "/**", every node).

    Returns:
        {dotted name: value}.

    Raises:
        ValueError: not a readable YAML file (`check_parameter_file`), or no ``ros__parameters`` for ``node``.
    """
    doc = check_parameter_file(path)
    if node not in doc:
        raise ValueError(f"{path}: no '{node}: ros__parameters' section")
    return flatten_parameters(doc[node]["ros__parameters"])


def check_parameter_file(path: str | Path) -> dict[str, Any]:
    """The document of a ROS parameter file, checked as rcl will read it: ``{node: {ros__parameters: {...}}}``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: not UTF-8 text, not valid YAML, or not that shape (naming the file and the problem).
    """
    import yaml

    from .text_file import read_text

    try:
        doc = yaml.safe_load(read_text(path, "parameter file"))
    except yaml.YAMLError as exc:
        raise ValueError(f"{path}: not valid YAML ({' '.join(str(exc).split())})") from None
    if not isinstance(doc, dict) or not doc:
        raise ValueError(f"{path}: no '<node>: ros__parameters' section (empty, or not a mapping)")
    for node, section in doc.items():
        if not isinstance(section, dict) or not isinstance(section.get("ros__parameters"), dict):
            raise ValueError(f"{path}: '{node}' has no 'ros__parameters' mapping")
    return doc


def _same_type(a: Any, b: Any) -> bool:
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(type(x) is type(y) for x, y in zip(a, b))
    return type(a) is type(b)


def parameter_file_mismatches(values: Mapping[str, Any], specs: Iterable[ParameterSpec],
                              ignore: Iterable[str] = ("use_sim_time",)) -> list[str]:
    """What keeps a parameter file's ``values`` (flattened) from listing exactly the specs' defaults.

    Args:
        values: {dotted name: value}, e.g. from `read_parameter_file`.
        specs: the node's parameter specs.
        ignore: names the file may set that are not the node's own (rclpy's ``use_sim_time``).

    Returns:
        One line per problem (a missing or extra name, a value or a type that differs from the
        default); empty when the file is in step.
    """
    specs = {s.name: s for s in specs}
    values = {k: v for k, v in values.items() if k not in set(ignore)}
    problems = [f"'{name}' is missing" for name in specs if name not in values]
    problems += [f"'{name}' is not a parameter of the node" for name in values if name not in specs]
    for name, value in values.items():
        spec = specs.get(name)
        if spec is None:
            continue
        if value != spec.ros_default or not _same_type(value, spec.ros_default):
            problems.append(f"'{name}' is {value!r}, the default is {spec.ros_default!r}")
    return problems
