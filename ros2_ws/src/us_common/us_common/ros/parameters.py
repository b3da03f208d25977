"""Declare a node's `ParameterSpec`s, validate changes without side effects, apply them after the set.

`NodeParameters` is rclpy's three-step parameter protocol for one tuple of specs:

1. declare each spec with a `descriptor` (type, description with unit, range, read-only flag);
   rclpy itself then refuses read-only and out-of-range values;
2. on-set callback (validation only, no side effects, as rclcpp's design asks): each value is
   checked against its spec and the whole proposed set against the node's own ``validate``;
3. post-set callback: ``values`` is updated and the node's ``apply`` sees the changes.
"""
from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType, \
    SetParametersResult
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from us_common.parameters import ParameterError, ParameterSpec

_ROS_TYPES = {
    (bool, False): ParameterType.PARAMETER_BOOL, (bool, True): ParameterType.PARAMETER_BOOL_ARRAY,
    (int, False): ParameterType.PARAMETER_INTEGER, (int, True): ParameterType.PARAMETER_INTEGER_ARRAY,
    (float, False): ParameterType.PARAMETER_DOUBLE, (float, True): ParameterType.PARAMETER_DOUBLE_ARRAY,
    (str, False): ParameterType.PARAMETER_STRING, (str, True): ParameterType.PARAMETER_STRING_ARRAY,
}


def descriptor(spec: ParameterSpec) -> ParameterDescriptor:
    """ROS descriptor of a spec: type, description with unit, range, constraints, read-only flag."""
    d = ParameterDescriptor(name=spec.name, type=_ROS_TYPES[(spec.kind, spec.length is not None)],
                            description=spec.text, read_only=not spec.dynamic)
    constraints = []
    if spec.length is not None:
        constraints.append(f"exactly {spec.length} elements")
    if spec.low is not None:
        if spec.length is None and spec.kind is float:
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.low), to_value=float(spec.high))]
        elif spec.length is None and spec.kind is int:
            d.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high), step=1)]
        constraints.append(f"{'each element ' if spec.length else ''}in [{spec.low}, {spec.high}]")
    if spec.choices is not None:
        constraints.append(f"one of {list(spec.choices)}")
    d.additional_constraints = "; ".join(constraints)
    return d


def python_value(value: Any) -> Any:
    """A parameter value as plain Python (ROS arrays arrive as array.array or numpy arrays)."""
    return value.tolist() if hasattr(value, "tolist") else value


class NodeParameters:
    """A node's parameters, declared from specs; ``values`` is {name: checked value}.

    Args:
        node: the node that owns them.
        specs: its parameter specs.
        validate: checks a full proposed {name: value} set (cross-field rules); raises
            ParameterError or ValueError, must have no side effects. Also run on the declared values.
        apply: called with {name: value} of the parameters just set (after ``values`` is updated).

    Raises:
        ParameterError: a value given at start-up (parameter file, override) is invalid.
    """

    def __init__(self, node: Node, specs: Iterable[ParameterSpec],
                 validate: Callable[[dict[str, Any]], object] | None = None,
                 apply: Callable[[dict[str, Any]], None] | None = None) -> None:
        self._specs = {s.name: s for s in specs}
        self._validate = validate
        self._apply = apply
        values = {}
        for spec in self._specs.values():
            try:
                param = node.declare_parameter(spec.name, spec.ros_default, descriptor(spec))
            except ParameterException as exc:
                raise ParameterError(spec.name, str(exc)) from None
            values[spec.name] = spec.check(python_value(param.value))
        if validate is not None:
            validate(dict(values))
        self.values = values
        node.add_on_set_parameters_callback(self._on_set)
        node.add_post_set_parameters_callback(self._on_post_set)

    def __getitem__(self, name: str) -> Any:
        return self.values[name]

    def _on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        proposed = dict(self.values)
        try:
            for p in parameters:
                spec = self._specs.get(p.name)
                if spec is not None:
                    proposed[p.name] = spec.check(python_value(p.value))
            if self._validate is not None:
                self._validate(proposed)
        except (ParameterError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _on_post_set(self, parameters: list[Parameter]) -> None:
        changes = {p.name: self._specs[p.name].check(python_value(p.value)) for p in parameters
                   if p.name in self._specs}
        if not changes:
            return
        self.values = {**self.values, **changes}
        if self._apply is not None:
            self._apply(changes)
