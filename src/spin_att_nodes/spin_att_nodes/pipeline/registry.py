"""The node graph in one place: stage name -> (Stage class, config class), in graph order.

``replay -> tracker -> diff_phase -> attitude (-> mag_hci) -> frames -> record`` is defined here and only
here; ``spin-att process``, ``spin-att graph``, ``make bench`` and ``launch/spin_att.launch.py``
all read it. A stage's name is its ROS node name, its executable name and its section of the
parameter file. Stage modules are imported lazily (``load``), so listing the graph costs nothing
and the core stays importable without any single stage. A stage marked ``optional`` is left out
when its module is not installed (the mag/HCI reference, issue 7); the others are required.
A stage with ``default=False`` (the joint GPS + mag/HCI batch, a second full attitude solve)
runs only when named (``--stages``).
"""
from __future__ import annotations

import difflib
import importlib
import importlib.util
import sys
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from spin_att_nodes import aot
from spin_att_nodes.pipeline.config import ConfigError, config_from_mapping, load_params_file
from spin_att_nodes.pipeline.stage import Stage

SOURCE = "replay"
"""The node that publishes the input bag (``nodes/replay.py``)."""
SINK = "record"
"""The node that writes the output bag (``nodes/record.py``)."""


def preload_shared() -> None:
    """Load the compiled kernels that several stages use (the tracker, attitude, mag/HCI and the
    smoother) by calling one of the tracker's on one-element arrays: the ahead-of-time build
    (:mod:`spin_att_nodes.aot`: ~1 ms) where ``make setup`` made it, else numba's JIT, whose import
    costs 0.2-0.4 CPU s and whose first call of any compiled function builds numba's typing and
    target contexts (~0.4 CPU s, whatever the function; each further kernel then loads from the
    cache in ~15 ms).

    ``spin-att graph`` calls it before forking its nodes, which then share what it loaded.
    ``spin-att process`` does not: on the JIT it would come before the first message (start-up
    1.46-1.63 s against 0.86-1.02 s without, 2026-12-17, quiet machine) and the run took no less
    (5.64-6.34 s against 5.61-5.87 s): the worker's loading it saves is added to the parent's
    before the fork. ``process`` starts its worker first instead and the worker loads while the
    parent starts up (:func:`preload_stages`)."""
    import numpy as np
    import scipy.linalg
    import scipy.sparse.linalg
    import scipy.special  # noqa: F401 (with linalg and sparse: what the stages import on first use)

    aot.kernels("spin_att_nodes.gnss.kernels").copy_vector(np.zeros(1), np.zeros(1))


def preload_stages(names: Collection[str]) -> None:
    """Each named stage class's one-off loading that needs no configuration (its optional static
    ``preload()``: the tracker's compiled kernels), for a worker process started before its
    stages exist (``pipeline.pipelined.Pipelined.ahead``). A name that is not a stage of the
    graph, a stage that is not installed and a preload that raises are passed over here: the
    stages' construction in the parent and their own ``start()`` report them."""
    for spec in GRAPH:
        if spec.name in names and spec.installed():
            try:
                preload = getattr(spec.load()[0], "preload", None)
                if callable(preload):
                    preload()
            except Exception:  # reported where the stage is built and started
                continue


@dataclass(frozen=True)
class StageSpec:
    """One graph node that runs a :class:`Stage`."""

    name: str
    module: str
    stage_class: str
    config_class: str
    optional: bool = False
    default: bool = True
    critical_path: bool = False
    """The stage whose own work sets the length of a run (the tracker: ~3.5 of the ~13 CPU s of a
    ``spin-att graph`` run on the 60 s flight, on one thread, with every later stage waiting for
    its output): ``spin-att graph`` leaves its node at the default priority and lowers the others'
    (``nodes.graph.BACKGROUND_NICE``)."""

    def installed(self) -> bool:
        """True when the stage's module can be imported."""
        return importlib.util.find_spec(self.module) is not None

    def load(self) -> tuple[type, type]:
        """(Stage class, config class), importing the module now."""
        mod = importlib.import_module(self.module)
        return getattr(mod, self.stage_class), getattr(mod, self.config_class)


GRAPH: tuple[StageSpec, ...] = (
    StageSpec("tracker", "spin_att_nodes.pipeline.tracker", "TrackerStage", "TrackerConfig", critical_path=True),
    StageSpec("diff_phase", "spin_att_nodes.pipeline.diff_phase", "DiffPhaseStage", "DiffPhaseConfig"),
    StageSpec("attitude", "spin_att_nodes.pipeline.attitude", "AttitudeStage", "AttitudeConfig"),
    StageSpec("mag_hci", "spin_att_nodes.pipeline.mag_hci", "MagHciStage", "MagHciConfig", optional=True),
    StageSpec("attitude_joint", "spin_att_nodes.pipeline.mag_hci", "JointAttitudeStage", "JointAttitudeConfig",
              optional=True, default=False),
    StageSpec("attitude_smoother", "spin_att_nodes.pipeline.smoother", "SmootherStage", "SmootherConfig"),
    StageSpec("frames", "spin_att_nodes.pipeline.frames", "FramesStage", "FramesConfig"),
)
"""The stage nodes between replay and record, in graph order (each consumes only earlier outputs)."""


def graph_specs(names: Sequence[str] | None = None) -> list[StageSpec]:
    """The stages to run, in graph order: ``names`` (None = the installed default graph).

    Raises:
        ConfigError: an unknown name, or a required or named stage that is not installed.
    """
    known = {s.name: s for s in GRAPH}
    unknown = sorted(set(names or ()) - set(known))
    if unknown:
        raise ConfigError(f"unknown stage(s) {', '.join(unknown)}; the graph has {', '.join(known)}")
    wanted = [s for s in GRAPH if (s.default if names is None else s.name in names)]
    missing = [s.name for s in wanted if (names is not None or not s.optional) and not s.installed()]
    if missing:
        raise ConfigError(f"stage(s) {', '.join(missing)} not installed (module missing)")
    return [s for s in wanted if s.installed()]


def build_stages(
    params: Mapping[str, Mapping[str, Any]], specs: Sequence[StageSpec], where: str = "parameters"
) -> list[Stage]:
    """Construct each stage from its section of ``params`` (``{node: {param: value}}``).

    Raises:
        ConfigError: a parameter is unknown or invalid; the message names the node and parameter.
    """
    stages: list[Stage] = []
    for spec in specs:
        stage_cls, config_cls = spec.load()
        config: Any = config_from_mapping(config_cls, dict(params.get(spec.name, {})), where=f"{where}: {spec.name}")
        stages.append(stage_cls(config))
    return stages


def default_params_file() -> Path | None:
    """The shipped ``config/params.yaml`` (source tree or ``share/spin_att_nodes``), None if absent."""
    here = Path(__file__).resolve()
    candidates = [here.parents[2] / "config" / "params.yaml"]
    candidates += [p / "share" / "spin_att_nodes" / "config" / "params.yaml" for p in here.parents]
    return next((c for c in candidates if c.is_file()), None)


def _stderr_warning(line: str) -> None:
    print(f"spin-att: warning: {line}", file=sys.stderr)


def stages_from_file(
    params_file: str | Path | None, names: Sequence[str] | None = None,
    warn: Callable[[str], None] = _stderr_warning,
) -> list[Stage]:
    """The graph's stages configured from a ROS-style parameter file (None = defaults).

    A section that names no node of the graph (``trackr:``) is an error: its parameters would
    silently not apply. A file without parameters costs a warning (``warn``): the defaults are used.

    Raises:
        ConfigError: an unknown section, parameter or value; the message names it.
    """
    where = str(params_file) if params_file is not None else "defaults"
    params = load_params_file(params_file)
    known = [SOURCE, *(s.name for s in GRAPH), SINK]
    unknown = sorted(set(params) - set(known))
    if unknown:
        hints = [f"'{u}' (did you mean '{m[0]}'?)" if (m := difflib.get_close_matches(u, known, 1)) else f"'{u}'"
                 for u in unknown]
        raise ConfigError(f"{where}: unknown section(s) {', '.join(hints)}; the nodes are {', '.join(known)}")
    if params_file is not None and not any(params.values()):
        warn(f"{where}: the file sets no parameters: every stage uses its defaults")
    return build_stages(params, graph_specs(names), where=where)
