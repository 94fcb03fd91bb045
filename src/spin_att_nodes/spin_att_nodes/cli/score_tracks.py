"""``spin-att score-tracks BAG``: tracking figures of issue 4 (detection, NEES, slips, speed).

Scores ``/gnss/tracks`` against ``/truth/tracks``. With ``--run`` (or when the bag holds no
``/gnss/tracks``) the tracker stage is run over the bag in this process first, and the tracking
wall time is reported against the flight time the bursts cover.
"""
from __future__ import annotations

import argparse
import json
import time
from typing import TYPE_CHECKING, Any

from spin_att_nodes.cli._progress import progress
from spin_att_nodes.io.bag import BagReader
from spin_att_nodes.pipeline.config import config_from_mapping, load_params_file
from spin_att_nodes.scoring.tracks import read_tracks, score_tracks

if TYPE_CHECKING:
    from spin_att_nodes.pipeline.tracker import TrackerConfig

COMMAND = "score-tracks"
HELP = "score /gnss/tracks against /truth/tracks (runs the tracker first with --run)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``BAG``, ``--run``, ``--params FILE``, ``--json``."""
    parser.add_argument("bag", help="rosbag2 bag with /truth/tracks (and /gnss/tracks unless --run)")
    parser.add_argument("--run", action="store_true", help="run the tracker stage over the bag first")
    parser.add_argument("--params", default=None, help="ROS parameter file (its 'tracker' section is used)")
    parser.add_argument("--json", action="store_true", help="print the figures as one JSON object")


def run_tracker(bag: str, config: TrackerConfig) -> tuple[dict[tuple[int, str, int], Any], float, float, float]:
    """Run :class:`TrackerStage` over ``bag``: (tracks by key, wall s, CPU s, flight time s).

    The times count the stage's work only (decoding the bag is excluded); CPU is this process's
    (all threads), which is what a machine shared with other jobs still measures fairly.
    """
    from spin_att_nodes.pipeline.tracker import TrackerStage

    stage = TrackerStage(config)
    topics = list(stage.input_topics)
    tracks: dict[tuple[int, str, int], Any] = {}
    busy = cpu = 0.0
    t_first = t_last = None
    with BagReader(bag) as reader:
        total = sum(reader.topics.get(t, ("", 0))[1] for t in topics)
        for topic, _, t_ns, msg in progress(reader.messages(topics), total, "tracking", "msg"):
            if topic == "/rf/bursts":
                t_first = t_ns if t_first is None else t_first
                t_last = t_ns + int(1e9 * int(msg.samples_per_antenna) / float(msg.sample_rate_hz))
            start, start_cpu = time.perf_counter(), time.process_time()
            outs = stage.on_message(topic, msg, t_ns)
            busy += time.perf_counter() - start
            cpu += time.process_time() - start_cpu
            tracks.update(((int(o.msg.burst_index), str(o.msg.antenna_id), int(o.msg.prn)), o.msg) for o in outs)
    start, start_cpu = time.perf_counter(), time.process_time()
    outs = stage.finish()
    busy += time.perf_counter() - start
    cpu += time.process_time() - start_cpu
    tracks.update(((int(o.msg.burst_index), str(o.msg.antenna_id), int(o.msg.prn)), o.msg) for o in outs)
    flight = (t_last - t_first) * 1e-9 if t_first is not None and t_last is not None else 0.0
    return tracks, busy, cpu, flight


def run(args: argparse.Namespace) -> int:
    """Print the figures (and the speed when the tracker ran)."""
    figures: dict[str, float] = {}
    with BagReader(args.bag) as reader:
        has_tracks = "/gnss/tracks" in reader.topics
    if args.run or not has_tracks:
        params = load_params_file(args.params).get("tracker", {})
        from spin_att_nodes.pipeline.tracker import TrackerConfig

        config = config_from_mapping(TrackerConfig, params, "tracker")
        estimates, busy, cpu, flight = run_tracker(args.bag, config)
        figures.update({
            "tracking_wall_s": busy,
            "tracking_cpu_s": cpu,
            "flight_s": flight,
            "speed_x_real_time": flight / busy if busy > 0 else float("inf"),
            "speed_x_real_time_cpu": flight / cpu if cpu > 0 else float("inf"),
        })
    else:
        estimates = read_tracks(args.bag, "/gnss/tracks")
    figures.update(score_tracks(estimates, read_tracks(args.bag, "/truth/tracks")))
    if args.json:
        print(json.dumps(figures, sort_keys=True))
    else:
        for name, value in figures.items():
            print(f"{name:28s} {value:.4g}")
    return 0
