"""``spin-att score-solutions BAG``: the GPS, mag/HCI and joint solutions against the truth (issue 7)."""
from __future__ import annotations

import argparse
import json

from spin_att_nodes.scoring.mag_hci import score_solutions, table

COMMAND = "score-solutions"
HELP = "score /attitude/batch, /attitude/mag_hci/* and /attitude/joint/* against /truth/* side by side"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", metavar="BAG", help="a processed bag with truth (e.g. from simulate + process)")
    parser.add_argument("--json", action="store_true", help="print the full figures as JSON")


def run(args: argparse.Namespace) -> int:
    solutions = score_solutions(args.bag)
    print(json.dumps(solutions, indent=2) if args.json else table(solutions))
    return 0
