"""``spin-att error-budget``: the default flight with each error source off in turn (spin_att_nodes.budget)."""
from __future__ import annotations

import argparse
from pathlib import Path

COMMAND = "error-budget"
HELP = "run the default flight with each error source switched off in turn, all off and all on, over seeds"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", default=None, help="scenario YAML or shipped name (default: mica_realistic)")
    parser.add_argument("--seeds", type=int, nargs="+", default=None, help="seeds (default: 11 12 13)")
    parser.add_argument("--start", type=float, default=None, metavar="S", help="window start after launch, s")
    parser.add_argument("--duration", type=float, default=None, metavar="S", help="window duration, s")
    parser.add_argument("--params", default=None, metavar="FILE", help="estimator parameters (default: the shipped file)")
    parser.add_argument("--only", nargs="+", default=None, metavar="WORLD",
                        help="only these worlds, e.g. 'all on' 'no vehicle_multipath'")
    parser.add_argument("--out", default="out/error_budget", metavar="DIR",
                        help="output directory: budget.json, budget.md, runs/ (kept: a rerun resumes)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="run the runs on a Dask LocalCluster of N worker processes on 127.0.0.1 (default: one after another)")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="run the runs on an existing Dask cluster, tcp://HOST:PORT")


def run(args: argparse.Namespace) -> int:
    from spin_att_nodes.budget import DEFAULT_SEEDS, markdown, run_budget
    from spin_att_nodes.cli._progress import progress
    from spin_att_nodes.sim.scenario import load_scenario

    sc = load_scenario(args.scenario).with_window(args.start, args.duration)
    data = run_budget(sc, args.seeds or DEFAULT_SEEDS, Path(args.out), Path(args.params) if args.params else None,
                      args.only, progress, args.workers, args.scheduler)
    print(markdown(data))
    print(f"error budget: {args.out}/budget.md, {args.out}/budget.json")
    return 0
