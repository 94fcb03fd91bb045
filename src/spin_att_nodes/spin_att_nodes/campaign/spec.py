"""A campaign SPEC: a base scenario, seeds, and a grid or a random sampling over dotted fields.

A spec (YAML) names a base scenario and an estimator parameter file, the seeds, the steps to
run, fixed changes (``set``) and either a ``grid`` (every combination of its axes) or a
``random`` sampling. A field is a dotted path whose first part says where it lives: a scenario
section (``bursts.duration_s``, ``front_end.cn0_boresight_dbhz``, ``antennas.positions_body_m``)
or a graph stage's parameter section (``attitude.batch_length_s``, ``diff_phase.baseline_body_m``;
``pipeline/registry.py``). Example (``campaigns/duty_cycle.yaml``)::

    name: duty_cycle
    scenario: mica_realistic            # a shipped scenario name, or a YAML path (relative to the spec)
    params: null                        # estimator parameter file (null: the shipped config/params.yaml
                                        # with the run scenario's knowledge, sim/params.py)
    seeds: 5                            # N: seeds 1..N; or an explicit list
    steps: [simulate, process, score]   # a prefix of these
    set: {window.duration_s: 30.0}      # every run
    grid:
      bursts.duration_s: [0.0114, 0.0228, 0.0456]      # one axis: a field and its values
      baseline_m:                                        # a linked axis: several fields move together
        values: [0.15, 0.3, 0.6]                         # what the report plots against
        set:
          antennas.positions_body_m: [[[0.075, 0, 0.4], [-0.075, 0, 0.4]], ...]
          diff_phase.baseline_body_m: [[0.15, 0, 0], ...]

or, instead of ``grid``::

    random:
      samples: 20                       # variants drawn
      seed: 7                           # the draw's own seed
      axes:
        front_end.cn0_boresight_dbhz: {uniform: [40.0, 50.0]}
        rigid_body.spin_rate_hz: {normal: [0.3, 0.02], step: 0.001}   # step: rounded to a multiple
        attitude.batch_length_s: {choice: [6.0, 8.0, 10.0]}

A *variant* is one combination of axis values; a *run* is a variant with one seed. Each run's
id is a hash of its field values, its seed and the project version (:func:`run_id`), so the
same spec gives the same runs, and a changed one gives new ids only for what changed. Every
run's scenario and parameters are built and validated here, before anything runs
(:func:`check_runs`): a typo or a bad value is one line naming the spec and the field.
"""
from __future__ import annotations

import copy
import dataclasses
import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from spin_att_nodes import __version__
from spin_att_nodes.pipeline.config import load_params_file
from spin_att_nodes.pipeline.registry import GRAPH, build_stages, default_params_file, graph_specs
from spin_att_nodes.sim.params import estimator_params
from spin_att_nodes.sim.scenario import DATA_DIR, Scenario, read_yaml, scenario_from_dict

STEPS = ("simulate", "process", "score")
"""The steps of a run, in order; a spec runs a prefix of them."""
SCENARIO_DIR = DATA_DIR / "scenarios"
SCENARIO_SECTIONS = tuple(f.name for f in dataclasses.fields(Scenario) if f.name not in ("name", "seed"))
PARAM_SECTIONS = tuple(s.name for s in GRAPH)
DISTRIBUTIONS = ("uniform", "normal", "choice")
RANDOM_AXIS = "sample"
"""The axis of a random sampling: its label is the sample number; the table has each field too."""


class CampaignSpecError(ValueError):
    """The spec is unreadable or names an unknown field or a bad value; the message says which."""


@dataclasses.dataclass(frozen=True)
class Axis:
    """One swept quantity: its name, the fields it sets and, per step, the value of each field."""

    name: str
    fields: tuple[str, ...]
    labels: tuple[Any, ...]
    """The axis value at each step (what tables and figures show)."""
    values: tuple[tuple[Any, ...], ...]
    """``values[k][i]``: the value of ``fields[i]`` at step k."""


@dataclasses.dataclass(frozen=True)
class Run:
    """One run: a variant (axis name -> label), the fields it sets, its seed and its id."""

    run_id: str
    variant: tuple[tuple[str, Any], ...]
    fields: tuple[tuple[str, Any], ...]
    seed: int

    @property
    def variant_label(self) -> str:
        """``name=value, ...`` of the swept axes (``base`` when nothing is swept)."""
        return ", ".join(f"{k}={_short(v)}" for k, v in self.variant) or "base"


@dataclasses.dataclass(frozen=True)
class CampaignSpec:
    """A parsed campaign spec (see the module docstring)."""

    name: str
    scenario: dict[str, Any]
    """The base scenario, as parsed YAML (each run applies its fields to a copy)."""
    scenario_name: str
    params: dict[str, dict[str, Any]]
    """The base estimator parameters ``{stage: {param: value}}``."""
    params_source: str
    params_from_knowledge: bool
    """No params file named: each run's parameters come from its scenario's knowledge."""
    seeds: tuple[int, ...]
    steps: tuple[str, ...]
    stages: tuple[str, ...] | None
    fixed: tuple[tuple[str, Any], ...]
    axes: tuple[Axis, ...]
    version: str = __version__

    def runs(self) -> list[Run]:
        """Every run, variant-major (the grid's first axis slowest), then by seed."""
        steps = itertools.product(*(range(len(a.labels)) for a in self.axes))
        out: list[Run] = []
        for combo in steps:
            variant = tuple((a.name, a.labels[k]) for a, k in zip(self.axes, combo, strict=True))
            fields = dict(self.fixed)
            for a, k in zip(self.axes, combo, strict=True):
                fields.update(zip(a.fields, a.values[k], strict=True))
            items = tuple(sorted(fields.items()))
            for seed in self.seeds:
                out.append(Run(run_id(items, seed, self.version), variant, items, seed))
        return out

    def run(self, rid: str) -> Run:
        """The run with id ``rid``."""
        for r in self.runs():
            if r.run_id == rid:
                return r
        raise CampaignSpecError(f"campaign {self.name}: no run {rid} (spec or version {self.version} differ)")

    def scenario_for(self, run: Run) -> Scenario:
        """The run's scenario: the base with the run's scenario fields and seed, validated."""
        data = copy.deepcopy(self.scenario)
        for path, value in run.fields:
            if path.split(".")[0] in SCENARIO_SECTIONS:
                _set_dotted(data, path, value, f"{self.name}: scenario")
        data["seed"] = run.seed
        data["name"] = f"{self.scenario_name}+{self.name}:{run.run_id}"
        try:
            return scenario_from_dict(data)
        except ValueError as exc:
            raise CampaignSpecError(f"{self.name}: run {run.variant_label}, seed {run.seed}: scenario: {exc}") from None

    def params_for(self, run: Run) -> dict[str, dict[str, Any]]:
        """The run's estimator parameters: the base, then (without a params file) what the run
        scenario's flight team knows (``sim.params.estimator_params``: nominal values and
        1-sigmas, never the drawn truth), then the run's parameter fields."""
        params = copy.deepcopy(self.params)
        if self.params_from_knowledge:
            for section, values in estimator_params(self.scenario_for(run)).items():
                params.setdefault(section, {}).update(values)
        for path, value in run.fields:
            section, _, name = path.partition(".")
            if section in PARAM_SECTIONS:
                params.setdefault(section, {})[name] = value
        return params


def run_id(fields: Sequence[tuple[str, Any]], seed: int, version: str) -> str:
    """A run's id: the first 12 hex digits of SHA-256 over its sorted fields, seed and version."""
    text = json.dumps({"fields": [[k, v] for k, v in fields], "seed": seed, "version": version},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


def _short(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else json.dumps(value, separators=(",", ":"))


def _set_dotted(data: dict[str, Any], path: str, value: Any, where: str) -> None:
    node: Any = data
    parts = path.split(".")
    for depth, key in enumerate(parts):
        if not isinstance(node, dict) or key not in node:
            raise CampaignSpecError(f"{where}: unknown field {'.'.join(parts[:depth + 1])!r} in {path!r}")
        if depth == len(parts) - 1:
            node[key] = value
        else:
            node = node[key]


def _plain(value: Any, where: str) -> Any:
    """YAML value -> JSON-able Python (numbers stay numbers; 5.714e6 strings become floats)."""
    if isinstance(value, (list, tuple)):
        return [_plain(v, where) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, int):
        return value
    if isinstance(value, float):
        if not math.isfinite(value):
            raise CampaignSpecError(f"{where}: must be finite, got {value!r}")
        return value
    if isinstance(value, str):  # YAML 1.1 reads 5.714e6 (no dot before e) as a string
        try:
            number = float(value)
        except ValueError:
            return value
        return _plain(number, where)
    raise CampaignSpecError(f"{where}: expected a number, string or list, got {value!r}")


def _check_path(path: Any, where: str) -> str:
    if not isinstance(path, str) or "." not in path:
        raise CampaignSpecError(f"{where}: {path!r} is not a dotted field (e.g. bursts.duration_s)")
    section = path.split(".")[0]
    if section not in SCENARIO_SECTIONS + PARAM_SECTIONS:
        raise CampaignSpecError(
            f"{where}: {path!r}: {section!r} is neither a scenario section ({', '.join(SCENARIO_SECTIONS)}) "
            f"nor a stage ({', '.join(PARAM_SECTIONS)})")
    return path


def _grid_axes(grid: Any, where: str) -> list[Axis]:
    if not isinstance(grid, Mapping) or not grid:
        raise CampaignSpecError(f"{where}: expected a mapping of fields (or named axes) to values")
    axes = []
    for name, body in grid.items():
        at = f"{where}.{name}"
        if isinstance(body, Mapping):
            if set(body) != {"values", "set"}:
                raise CampaignSpecError(f"{at}: a linked axis has exactly 'values' and 'set'")
            labels = _plain(body["values"], f"{at}.values")
            if not isinstance(labels, list) or not labels or not isinstance(body["set"], Mapping):
                raise CampaignSpecError(f"{at}: 'values' must be a non-empty list and 'set' a mapping")
            fields = [_check_path(p, f"{at}.set") for p in body["set"]]
            columns = [_plain(body["set"][p], f"{at}.set.{p}") for p in fields]
            if any(not isinstance(c, list) or len(c) != len(labels) for c in columns):
                raise CampaignSpecError(f"{at}.set: every field needs one value per entry of 'values' ({len(labels)})")
            axes.append(Axis(str(name), tuple(fields), tuple(labels), tuple(zip(*columns, strict=True))))
        else:
            values = _plain(body, at)
            if not isinstance(values, list) or not values:
                raise CampaignSpecError(f"{at}: expected a non-empty list of values")
            axes.append(Axis(_check_path(name, where), (str(name),), tuple(values), tuple((v,) for v in values)))
    return axes


def _draw(dist: Any, rng: np.random.Generator, n: int, at: str) -> list[Any]:
    if not isinstance(dist, Mapping) or not (set(dist) - {"step"}) <= set(DISTRIBUTIONS) or len(set(dist) - {"step"}) != 1:
        raise CampaignSpecError(f"{at}: expected one of {{{': ..., '.join(DISTRIBUTIONS)}: ...}} (and optional step)")
    (kind,) = set(dist) - {"step"}
    args = _plain(dist[kind], f"{at}.{kind}")
    if kind == "choice":
        if not isinstance(args, list) or not args:
            raise CampaignSpecError(f"{at}.choice: expected a non-empty list")
        return [args[int(i)] for i in rng.integers(0, len(args), n)]
    if not (isinstance(args, list) and len(args) == 2 and all(isinstance(a, (int, float)) for a in args)):
        raise CampaignSpecError(f"{at}.{kind}: expected [low, high] (uniform) or [mean, sigma] (normal)")
    x = rng.uniform(args[0], args[1], n) if kind == "uniform" else rng.normal(args[0], args[1], n)
    step = dist.get("step")
    if step is not None:
        if not isinstance(step, (int, float)) or step <= 0:
            raise CampaignSpecError(f"{at}.step: must be a positive number, got {step!r}")
        x = np.round(x / step) * step
        digits = max(0, -math.floor(math.log10(step)) + 1)
        x = np.round(x, digits)
    return [float(v) for v in x]


def _random_axes(body: Any, where: str) -> list[Axis]:
    if not isinstance(body, Mapping) or set(body) != {"samples", "seed", "axes"}:
        raise CampaignSpecError(f"{where}: expected samples, seed and axes")
    n, seed, axes = body["samples"], body["seed"], body["axes"]
    if not isinstance(n, int) or n < 1 or not isinstance(seed, int) or not isinstance(axes, Mapping) or not axes:
        raise CampaignSpecError(f"{where}: samples must be a positive integer, seed an integer, axes a mapping")
    rng = np.random.default_rng(seed)
    columns = {_check_path(p, f"{where}.axes"): _draw(d, rng, n, f"{where}.axes.{p}") for p, d in axes.items()}
    fields = tuple(columns)
    rows = tuple(zip(*columns.values(), strict=True))
    return [Axis(RANDOM_AXIS, fields, tuple(range(n)), rows)]


def _seeds(value: Any, where: str) -> tuple[int, ...]:
    if isinstance(value, int) and not isinstance(value, bool) and value >= 1:
        return tuple(range(1, value + 1))
    if (isinstance(value, list) and value and all(isinstance(s, int) and not isinstance(s, bool) and s >= 0
                                                  for s in value) and len(set(value)) == len(value)):
        return tuple(value)
    raise CampaignSpecError(f"{where}.seeds: expected a positive count or a list of distinct seeds >= 0, got {value!r}")


def _base_scenario(value: Any, spec_dir: Path, where: str) -> tuple[str, dict[str, Any]]:
    if not isinstance(value, str) or not value:
        raise CampaignSpecError(f"{where}.scenario: expected a scenario name or path, got {value!r}")
    named = SCENARIO_DIR / f"{value}.yaml"
    path = named if "/" not in value and not value.endswith((".yaml", ".yml")) else spec_dir / value
    if not path.is_file():
        shipped = ", ".join(sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml")))
        raise CampaignSpecError(f"{where}.scenario: {value!r}: no such scenario (shipped: {shipped}; or a YAML path)")
    try:
        data = read_yaml(path, "scenario")
        scenario_from_dict(data)
    except ValueError as exc:
        raise CampaignSpecError(f"{where}.scenario: {exc}") from None
    return str(data.get("name", path.stem)), data


def spec_from_dict(data: Any, where: str = "spec", spec_dir: Path = Path(".")) -> CampaignSpec:
    """Parse and check a spec mapping; raises :class:`CampaignSpecError` naming the bad entry."""
    known = {"name", "scenario", "params", "seeds", "steps", "stages", "set", "grid", "random"}
    if not isinstance(data, Mapping):
        raise CampaignSpecError(f"{where}: expected a mapping")
    unknown = sorted(set(data) - known)
    if unknown:
        raise CampaignSpecError(f"{where}: unknown key(s) {', '.join(unknown)} (expected {', '.join(sorted(known))})")
    for key in ("name", "scenario", "seeds"):
        if key not in data:
            raise CampaignSpecError(f"{where}.{key}: missing")
    if ("grid" in data) == ("random" in data):
        raise CampaignSpecError(f"{where}: give either 'grid' or 'random'")
    name = data["name"]
    if not isinstance(name, str) or not name:
        raise CampaignSpecError(f"{where}.name: expected a non-empty string")
    scenario_name, scenario = _base_scenario(data["scenario"], spec_dir, where)
    params_file = data.get("params")
    params_path = (spec_dir / params_file) if params_file else default_params_file()
    try:
        params = load_params_file(params_path)
    except ValueError as exc:
        raise CampaignSpecError(f"{where}.params: {exc}") from None
    steps = tuple(data.get("steps", STEPS))
    if not steps or steps != STEPS[:len(steps)]:
        raise CampaignSpecError(f"{where}.steps: must be a prefix of {list(STEPS)}, got {list(steps)}")
    stages = data.get("stages")
    if stages is not None:
        if not isinstance(stages, list) or not all(isinstance(s, str) for s in stages):
            raise CampaignSpecError(f"{where}.stages: expected a list of stage names")
        try:
            graph_specs(stages)
        except ValueError as exc:
            raise CampaignSpecError(f"{where}.stages: {exc}") from None
        stages = tuple(stages)
    fixed_raw = data.get("set") or {}
    if not isinstance(fixed_raw, Mapping):
        raise CampaignSpecError(f"{where}.set: expected a mapping of dotted fields to values")
    fixed = tuple((_check_path(p, f"{where}.set"), _plain(v, f"{where}.set.{p}")) for p, v in fixed_raw.items())
    axes = _grid_axes(data["grid"], f"{where}.grid") if "grid" in data else _random_axes(data["random"], f"{where}.random")
    swept = [f for a in axes for f in a.fields]
    dup = sorted({f for f in swept if swept.count(f) > 1} | (set(swept) & {p for p, _ in fixed}))
    if dup:
        raise CampaignSpecError(f"{where}: field(s) {', '.join(dup)} set more than once")
    return CampaignSpec(name=name, scenario=scenario, scenario_name=scenario_name, params=params,
                        params_source=str(params_path), params_from_knowledge=not params_file, seeds=_seeds(data["seeds"], where), steps=steps,
                        stages=stages, fixed=fixed, axes=tuple(axes))


def load_spec(path: str | Path) -> CampaignSpec:
    """Read a campaign spec YAML (see the module docstring)."""
    path = Path(path)
    data = read_yaml(path, "campaign spec", CampaignSpecError)
    return spec_from_dict(data, where=str(path), spec_dir=path.parent)


def check_runs(spec: CampaignSpec) -> list[Run]:
    """Every run, with its scenario and estimator parameters built and validated now."""
    runs = spec.runs()
    checked: set[str] = set()
    for run in runs:
        spec.scenario_for(run)
        key = json.dumps(run.fields)
        if key not in checked:
            try:
                build_stages(spec.params_for(run), graph_specs(spec.stages), where=f"{spec.name}: {run.variant_label}")
            except ValueError as exc:
                raise CampaignSpecError(str(exc)) from None
            checked.add(key)
    return runs
