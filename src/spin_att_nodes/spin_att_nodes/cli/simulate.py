"""``spin-att simulate``: simulate the MICA-like flight into a rosbag2 MCAP bag."""
from __future__ import annotations

import argparse
import time

from spin_att_nodes.cli._progress import progress
from spin_att_nodes.sim.scenario import DEFAULT_SCENARIO, load_scenario

COMMAND = "simulate"
HELP = "simulate the two-antenna RF bursts, sensors and truth of a spinning rocket into a bag"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=None, help=f"scenario YAML (default: {DEFAULT_SCENARIO.name})")
    parser.add_argument("--start", type=float, default=None, metavar="S",
                        help="window start after launch, s (default: the scenario's)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="window duration, s (default: the scenario's)")
    parser.add_argument("--seed", type=int, default=None, help="random seed (default: the scenario's)")
    parser.add_argument("--continuous", action="store_true",
                        help="record continuously (bursts of one period back to back) instead of bursts")
    parser.add_argument("--out", required=True, metavar="BAG", help="output bag directory (must not exist)")
    parser.add_argument("--params-out", default=None, metavar="FILE",
                        help="also write the estimators' parameter file from the scenario's knowledge (nominal values "
                             "and 1-sigmas, never its truth), for `spin-att process --params`")


def run(args: argparse.Namespace) -> int:
    from spin_att_nodes.sim.simulate import simulate

    sc = load_scenario(args.scenario).with_window(args.start, args.duration)
    if args.seed is not None:
        sc = sc.replace_seed(args.seed)
    if args.continuous:
        sc = sc.replace("bursts", mode="continuous", duration_s=sc.bursts.period_s)
    t0 = time.perf_counter()
    counts = simulate(sc, args.out, progress)
    if args.params_out:
        from spin_att_nodes.sim.params import write_params_file

        print(f"wrote {write_params_file(sc, args.params_out)}: the estimators' parameters of {sc.name}'s knowledge")
    wall = time.perf_counter() - t0
    print(f"wrote {args.out}: {counts.get('/rf/bursts', 0)} bursts, {sum(counts.values())} messages, "
          f"{sc.window.duration_s:g} s of flight in {wall:.1f} s wall")
    return 0
