"""``spin-att campaign-report DIR``: per-variant statistics and figures of a campaign's table."""
from __future__ import annotations

import argparse

COMMAND = "campaign-report"
HELP = "per-variant accuracy, convergence, integer success and NEES of a campaign, with figures"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``spin-att campaign-report``."""
    parser.add_argument("dir", metavar="DIR", help="a campaign directory (spin-att campaign --out DIR)")


def run(args: argparse.Namespace) -> int:
    """Write DIR/report/ and print the table."""
    from spin_att_nodes.campaign.report import write_campaign_report

    result = write_campaign_report(args.dir)
    print(f"campaign {result['campaign']}: {result['runs']} runs, {len(result['variants'])} variants")
    print(result["table"])
    t = result["timing"]
    print(f"campaign wall time {t['wall_s']:.1f} s over {t['invocations']} invocation(s); the runs' own times "
          f"add up to {t['sum_of_run_s']:.1f} s (ratio {t['wall_over_sum_of_runs']:.2f})")
    print(f"figures: {', '.join(result['figures'])}")
    return 0
