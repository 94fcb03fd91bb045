"""Node parameters from a frozen config dataclass: one ROS parameter per field, converted to the
field's annotated type and validated by the dataclass, read once at start-up."""
from __future__ import annotations

import dataclasses
import types
import typing
from collections.abc import Iterable
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.node import Node


class NodeConfigError(ValueError):
    """A node parameter is invalid; the message names the node and the parameter."""


def topic_counts(node: str, parameter: str, entries: Iterable[str]) -> dict[str, int]:
    """``'/topic=N'`` entries (a subscriber wait: ``replay``'s ``wait_for_graph``, a stage node's
    ``wait_for_subscribers``) as topic -> N.

    Raises:
        NodeConfigError: an entry that is not ``/topic=N`` with N >= 1 (one line naming it).
    """
    out = {}
    for entry in entries:
        topic, _, n = entry.partition("=")
        if not topic.startswith("/") or not n.isdigit() or int(n) < 1:
            raise NodeConfigError(f"node {node!r}: parameter {parameter!r}: {entry!r} is not '/topic=N' with N >= 1")
        out[topic] = int(n)
    return out


def _unwrap_optional(hint: Any) -> tuple[Any, bool]:
    args = typing.get_args(hint)
    if typing.get_origin(hint) in (typing.Union, types.UnionType) and type(None) in args:
        rest = [a for a in args if a is not type(None)]
        if len(rest) == 1:
            return rest[0], True
    return hint, False


def coerce_parameter(name: str, hint: Any, value: Any) -> Any:
    """Convert a ROS parameter value to the config field type ``hint``; ValueError naming ``name``."""
    base, optional = _unwrap_optional(hint)
    if value is None:
        if optional:
            return None
        raise ValueError(f"parameter {name!r} is required")
    origin = typing.get_origin(base)
    if origin in (tuple, list):
        args = [a for a in typing.get_args(base) if a is not Ellipsis] or [str]
        if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
            raise ValueError(f"parameter {name!r}: expected a list, got {value!r}")
        items = [coerce_parameter(name, args[0], v) for v in value]
        return tuple(items) if origin is tuple else items
    if base is bool:
        if not isinstance(value, bool):
            raise ValueError(f"parameter {name!r}: expected true/false, got {value!r}")
        return value
    if base is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"parameter {name!r}: expected an integer, got {value!r}")
        return value
    if base is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"parameter {name!r}: expected a number, got {value!r}")
        return float(value)
    if base is str:
        if not isinstance(value, str):
            raise ValueError(f"parameter {name!r}: expected a string, got {value!r}")
        return value
    raise TypeError(f"config field {name!r}: unsupported parameter type {hint!r}")


def _ros_default(value: Any) -> Any:
    if isinstance(value, tuple):
        return list(value)
    return value


def declare_config(node: Node, config_cls: type) -> Any:
    """Declare one parameter per field of ``config_cls`` and build the config from them.

    Raises:
        NodeConfigError: a value has the wrong type, a required one is missing, or the
            config's own validation failed; the message names the node and the parameter.
    """
    hints = typing.get_type_hints(config_cls)
    values: dict[str, Any] = {}
    for field in dataclasses.fields(config_cls):
        if field.default is not dataclasses.MISSING:
            default = field.default
        elif field.default_factory is not dataclasses.MISSING:
            default = field.default_factory()
        else:
            default = None
        descriptor = ParameterDescriptor(
            description=str(field.metadata.get("description", f"{config_cls.__name__}.{field.name}")),
            dynamic_typing=True,
        )
        value = node.declare_parameter(field.name, _ros_default(default), descriptor).value
        try:
            values[field.name] = coerce_parameter(field.name, hints[field.name], value)
        except ValueError as exc:
            raise NodeConfigError(f"node {node.get_name()!r}: {exc}") from None
    try:
        return config_cls(**values)
    except ValueError as exc:
        raise NodeConfigError(f"node {node.get_name()!r}: {exc}") from None


def reject_parameter_changes(node: Node) -> None:
    """Parameters are read once at start-up; refuse later changes with a clear reason."""

    def _callback(params: list[Any]) -> SetParametersResult:
        names = ", ".join(p.name for p in params)
        return SetParametersResult(successful=False, reason=f"{names}: read at start-up; restart the node")

    node.add_on_set_parameters_callback(_callback)
