"""``spin-att report BAG [--out DIR]``: the paper's Figs. 4-10 as PNGs, summary.json and a terminal summary."""
from __future__ import annotations

import argparse
from pathlib import Path

from spin_att_nodes.cli._output import removed_on_failure

COMMAND = "report"
HELP = "flight report of a processed bag: Figs. 4-10 (PNG), summary.json, terminal summary"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``spin-att report``."""
    parser.add_argument("bag", metavar="BAG", help="a bag written by spin-att process or spin-att graph")
    parser.add_argument("--out", metavar="DIR", default=None, help="output directory (default: BAG_report)")


def run(args: argparse.Namespace) -> int:
    """Write the report and print the summary."""
    from spin_att_nodes.report.summary import terminal_summary, write_report

    out = Path(args.out) if args.out else Path(f"{str(args.bag).rstrip('/')}_report")
    with removed_on_failure(out):
        summary = write_report(args.bag, out)
    print(terminal_summary(summary))
    print(f"figures: {out}/fig04..fig10 ({len(summary['figures'])} PNG files); summary: {out / 'summary.json'}")
    return 0
