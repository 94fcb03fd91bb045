"""Stage configuration: frozen dataclasses parsed once at the edge.

The same parameter file feeds the ROS nodes (``--params-file``) and ``spin-att process
--params``; it uses the ROS layout ``<node_name>: {ros__parameters: {name: value}}``.
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any, TypeVar

import yaml

from spin_att_nodes.io import yaml_safe

C = TypeVar("C")


class ConfigError(ValueError):
    """A parameter value or parameter file is invalid; the message names it."""


def load_params_file(path: str | Path | None) -> dict[str, dict[str, Any]]:
    """Read a ROS-style parameter file into ``{node_name: {param: value}}`` (empty if None)."""
    if path is None:
        return {}
    path = Path(path)
    try:
        raw = yaml_safe.safe_load(path.read_text()) or {}
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"{path}: cannot read parameter file: {' '.join(str(exc).split())}") from None
    if not isinstance(raw, dict):
        raise ConfigError(f"{path}: parameter file must map node names to ros__parameters")
    out: dict[str, dict[str, Any]] = {}
    for node, body in raw.items():
        body = {} if body is None else body
        params = body.get("ros__parameters") if isinstance(body, dict) else None
        params = {} if params is None and isinstance(body, dict) else params
        if not isinstance(params, dict) or set(body) - {"ros__parameters"}:
            raise ConfigError(f"{path}: '{node}' must hold exactly one mapping, ros__parameters")
        out[str(node).lstrip("/")] = params
    return out


def config_from_mapping(cls: type[C], values: dict[str, Any], where: str = "") -> C:
    """Build the frozen config dataclass ``cls`` from ``values``; unknown names are an error.

    Values are converted to the field's default type (int -> float, list -> tuple) so that a
    YAML ``1`` for a float parameter works; a float that is not finite (``.inf``, ``.nan``) is
    an error; the dataclass ``__post_init__`` validates ranges.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ConfigError(f"{where or cls.__name__}: unknown parameter(s) {', '.join(unknown)}")
    kwargs: dict[str, Any] = {}
    for name, value in values.items():
        default = getattr(cls(), name)
        try:
            if isinstance(default, bool):
                if not isinstance(value, bool):
                    raise TypeError
                kwargs[name] = value
            elif isinstance(default, float):
                if isinstance(value, bool):
                    raise TypeError
                kwargs[name] = float(value)
                if not math.isfinite(kwargs[name]):
                    raise ConfigError(f"{where or cls.__name__}: parameter '{name}' must be finite, got {value!r}")
            elif isinstance(default, int):
                if isinstance(value, bool) or int(value) != value:
                    raise TypeError
                kwargs[name] = int(value)
            elif isinstance(default, tuple):
                if isinstance(value, (str, bytes, dict)):
                    raise TypeError
                kwargs[name] = tuple(value)
                if any(isinstance(v, float) and not math.isfinite(v) for v in kwargs[name]):
                    raise ConfigError(f"{where or cls.__name__}: parameter '{name}' must hold finite values, "
                                      f"got {value!r}")
            else:
                kwargs[name] = type(default)(value)
        except ConfigError:
            raise
        except (TypeError, ValueError):
            raise ConfigError(
                f"{where or cls.__name__}: parameter '{name}' must be {type(default).__name__}, got {value!r}"
            ) from None
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"{where or cls.__name__}: {exc}") from None
