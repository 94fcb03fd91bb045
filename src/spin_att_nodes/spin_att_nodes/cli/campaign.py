"""``spin-att campaign SPEC.yaml --out DIR``: a Monte Carlo campaign on Dask, one row per run."""
from __future__ import annotations

import argparse

COMMAND = "campaign"
HELP = "run a Monte Carlo campaign (grid or random sampling over scenario and estimator fields) on Dask"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``spin-att campaign``."""
    parser.add_argument("spec", metavar="SPEC.yaml", help="campaign spec (see campaigns/*.yaml)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="campaign directory: runs.parquet, runs/<run_id>/summary.json (resumed when it exists)")
    parser.add_argument("--scheduler", metavar="ADDRESS", default=None,
                        help="an existing Dask scheduler, tcp://HOST:PORT (default: a LocalCluster on 127.0.0.1)")
    parser.add_argument("--workers", type=int, metavar="N", default=None,
                        help="LocalCluster worker processes, one thread each (default: one per core)")
    parser.add_argument("--keep-bags", action="store_true",
                        help="keep each run's simulated and processed bags in DIR/runs/<run_id>/ "
                             "(on a cluster DIR must be on a filesystem the workers share)")
    parser.add_argument("--retry-failed", action="store_true", help="rerun the runs the table holds as failed")
    parser.add_argument("--dashboard-address", default="127.0.0.1:8787", metavar="HOST:PORT",
                        help="LocalCluster dashboard (default: %(default)s; 'none' for no dashboard)")


def run(args: argparse.Namespace) -> int:
    """Run the campaign; exit status 0 when every run is in the table (failed runs included)."""
    from spin_att_nodes.campaign.runner import TABLE, run_campaign
    from spin_att_nodes.campaign.spec import load_spec
    from spin_att_nodes.cli._progress import progress

    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers must be >= 1, got {args.workers}")
    if args.scheduler is not None and args.workers is not None:
        raise ValueError("--workers applies to the LocalCluster; an existing cluster (--scheduler) has its own")
    spec = load_spec(args.spec)
    dashboard = None if args.dashboard_address.lower() == "none" else args.dashboard_address
    result = run_campaign(spec, args.out, scheduler=args.scheduler, workers=args.workers, keep_bags=args.keep_bags,
                          retry_failed=args.retry_failed, dashboard_address=dashboard,
                          progress=lambda items, total, desc: progress(items, total, desc, unit="run"),
                          announce=lambda line: print(line, flush=True))
    if result.done == 0:
        print(f"campaign {spec.name}: all {result.total} runs already in {result.out_dir / TABLE}; nothing to do")
        return 0
    print(f"campaign {spec.name}: {result.done} runs in {result.wall_s:.1f} s wall ({result.failed} failed), "
          f"{result.skipped} skipped; table: {result.out_dir / TABLE}")
    for row in result.rows:
        if row.get("status") != "ok":
            print(f"  failed: {row['run_id']} ({row['variant']}, seed {row['seed']}): {row['error']}")
    print(f"next: spin-att campaign-report {result.out_dir}")
    return 0
