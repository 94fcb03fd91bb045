"""``spin-att score-attitude BAG``: the attitude figures of issue 5 (accuracy, NEES, integers, speed).

Scores ``/attitude/*`` of the bag against ``/truth/*``. With ``--run`` the diff_phase and
attitude stages run over the bag's ``/gnss/tracks`` in this process first; with
``--from-truth SIGMA_M`` the attitude stage runs on ``/truth/diff_phase`` plus white noise of
that sigma (correlated as the stage assumes) and a random integer per arc: the estimator
alone, tracker errors excluded. ``--from-truth-crb`` does the same with each arc's noise at the
per-burst Cramér-Rao bound of its true C/N0 (:func:`..scoring.attitude.crb_sigma_m`), one draw
per arc: the accuracy floor of the batch behind a perfect tracker. When the stages ran, their wall times (attitude: per batch
and against the flight time the arcs cover) are printed too.

When the bag holds the flight-long smoother's solution (``/attitude/smoothed/*``, issue 13), its
figures follow (:mod:`..scoring.smoother`: every stream sample against the truth, NEES,
continuity, inertia ratios, phase pattern) next to its Cramér-Rao bound: its information
matrix at the truth on the bag's single differences, with the smoother section of ``--params``
(default: the shipped file). ``--scenario``/``--world-seed`` name the simulated world, whose
drawn inertia the bag does not carry: the ratios' truth and the bound's tensor.
"""
from __future__ import annotations

import argparse
import functools
import json
import math
import time
from typing import Any

import numpy as np

from spin_att_nodes.cli._progress import progress
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.pipeline.config import config_from_mapping, load_params_file
from spin_att_nodes.pipeline.registry import default_params_file
from spin_att_nodes.pipeline.stage import Output
from spin_att_nodes.scoring.attitude import ScoringInputs, crb_sigma_m, noisy_diff_phase_from_truth, read_inputs, score
from spin_att_nodes.scoring.smoother import crb_figures, read_smoother, smoother_lines, world_truth
from spin_att_nodes.scoring.smoother import score as score_smoother
from spin_att_nodes.scoring.tracks import read_tracks

COMMAND = "score-attitude"
HELP = "score /attitude/* against /truth/* (runs diff_phase + attitude first with --run or --from-truth)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``BAG``, ``--run``, ``--from-truth SIGMA_M``, ``--from-truth-crb``, ``--params FILE``, ``--seed``, ``--ratio-threshold``, ``--json``."""
    parser.add_argument("bag", help="rosbag2 bag with /truth/* (and /attitude/* unless a stage runs)")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--run", action="store_true", help="run diff_phase and attitude over /gnss/tracks first")
    mode.add_argument("--from-truth", type=float, metavar="SIGMA_M", default=None,
                      help="run attitude on /truth/diff_phase + white noise of SIGMA_M metres")
    mode.add_argument("--from-truth-crb", action="store_true",
                      help="run attitude on /truth/diff_phase + per-arc noise at the Cramer-Rao bound of the true C/N0")
    parser.add_argument("--params", default=None, help="ROS parameter file (its diff_phase and attitude sections)")
    parser.add_argument("--seed", type=int, default=1, help="seed of the --from-truth(-crb) noise (default 1)")
    parser.add_argument("--ratio-threshold", type=float, default=3.0, help="LAMBDA ratio an arc's batch must pass (default 3)")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")
    parser.add_argument("--scenario", default=None,
                        help="the scenario the bag was simulated from: its drawn truth beyond the bag (the inertia) "
                             "scores the smoother's inertia ratios and bounds it (with --world-seed)")
    parser.add_argument("--world-seed", type=int, default=None, help="the seed the bag was simulated with (default: the scenario's)")


def _collect(inp: ScoringInputs, outs: list[Output]) -> None:
    for o in outs:
        if o.topic == "/attitude/batch":
            inp.batches.append(o.msg)
        elif o.topic == "/attitude/quaternion":
            inp.quaternions.append(o.msg)


def run_stages(args: argparse.Namespace, inp: ScoringInputs) -> dict[str, float]:
    """Run the stages the mode asks for; fill the estimates into ``inp``; return the timing."""
    from spin_att_nodes.pipeline.attitude import AttitudeConfig, AttitudeStage
    from spin_att_nodes.pipeline.diff_phase import DiffPhaseConfig, DiffPhaseStage

    params = load_params_file(args.params)
    att = AttitudeStage(config_from_mapping(AttitudeConfig, params.get("attitude", {}), "attitude"))
    inp.batches.clear()
    inp.quaternions.clear()
    busy = {"diff_phase": 0.0, "attitude": 0.0}

    def timed(name: str, call: Any) -> list[Output]:
        start = time.perf_counter()
        outs = call()
        busy[name] += time.perf_counter() - start
        return outs

    if args.from_truth is not None or args.from_truth_crb:
        rng = np.random.default_rng(args.seed)
        if args.from_truth_crb:
            sigma = crb_sigma_m(inp.truth_diff_phase, read_tracks(args.bag, "/truth/tracks"))
            seen = np.isfinite(sigma)
            truth = [m for m, ok in zip(inp.truth_diff_phase, seen, strict=True) if ok]
            inp.diff_phase = noisy_diff_phase_from_truth(truth, sigma[seen], rng, correlation_time_s=math.inf)
        else:
            inp.diff_phase = noisy_diff_phase_from_truth(inp.truth_diff_phase, args.from_truth, rng)
        produced: list[Output] = [Output("/gnss/diff_phase", "spin_att_msgs/msg/DiffPhase", m, 0) for m in inp.diff_phase]
    else:
        dp_stage = DiffPhaseStage(config_from_mapping(DiffPhaseConfig, params.get("diff_phase", {}), "diff_phase"))
        produced = []
        with BagReader(args.bag) as reader:
            topics = list(dp_stage.input_topics)
            total = sum(reader.topics.get(t, ("", 0))[1] for t in topics)
            for topic, _, t_ns, msg in progress(reader.messages(topics), total, "diff_phase", "msg"):
                produced += timed("diff_phase", functools.partial(dp_stage.on_message, topic, msg, t_ns))
        produced += timed("diff_phase", dp_stage.finish)
        inp.diff_phase = [o.msg for o in produced]
    for o in progress(produced, len(produced), "attitude", "arc"):
        _collect(inp, timed("attitude", functools.partial(att.on_message, o.topic, o.msg, o.log_time_ns)))
    _collect(inp, timed("attitude", att.finish))
    stamps = [m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec for m in inp.diff_phase]
    flight = (max(stamps) - min(stamps) + 0.5) if stamps else 0.0
    n = len(inp.batches)
    out = {"flight_s": flight}
    if args.run:
        out["diff_phase_wall_s"] = busy["diff_phase"]
    out.update(
        attitude_wall_s=busy["attitude"],
        attitude_speed_x_real_time=flight / busy["attitude"] if busy["attitude"] > 0 else math.inf,
        mean_time_per_batch_s=busy["attitude"] / n if n else math.nan,
    )
    return out


def smoother_figures(args: argparse.Namespace) -> dict[str, Any] | None:
    """The flight-long smoother's figures (``/attitude/smoothed/*``) with its Cramér-Rao bound at
    the truth (``crb``), None when the bag has no smoother solution."""
    from spin_att_nodes.pipeline.smoother import SmootherConfig

    inp = read_smoother(args.bag)
    if not inp.solutions:
        return None
    world = world_truth(args.scenario, args.world_seed) if args.scenario else None
    params_file = args.params if args.params is not None else default_params_file()
    config = config_from_mapping(SmootherConfig, load_params_file(params_file).get("attitude_smoother", {}), "attitude_smoother")
    return {**score_smoother(inp, world, config.phase_centre()), "crb": crb_figures(inp, config, world)}


def run(args: argparse.Namespace) -> int:
    """Print the figures."""
    inp = read_inputs(args.bag)
    figures: dict[str, Any] = {}
    if args.run or args.from_truth is not None or args.from_truth_crb:
        figures["timing"] = run_stages(args, inp)
    figures.update(score(inp, ratio_threshold=args.ratio_threshold))
    smoothed = smoother_figures(args)
    if smoothed is not None:
        figures["smoother"] = smoothed
    if args.json:
        print(json.dumps(figures, sort_keys=True))
    else:
        for group, values in figures.items():
            if group == "smoother":
                print("\n".join(smoother_lines(group, values, values["crb"])))
                continue
            if isinstance(values, dict):
                print(f"{group}: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in values.items()))
            else:
                print(f"{group}: {values:.4g}" if isinstance(values, float) else f"{group}: {values}")
    return 0
