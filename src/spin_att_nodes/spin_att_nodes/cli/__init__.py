"""``spin-att``: the command-line front end. One module per subcommand in this package.

Each subcommand module defines ``COMMAND`` (its name), ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. Only the module of the subcommand given is
imported (``spin-att --help`` imports none: the names and help lines are read from the
modules' source, :func:`_subcommands`), so a command pays only for its own imports. Project errors (``ValueError``,
``RuntimeError`` subclasses raised for bad input, ``OSError``) are printed as one line, exit
status 2. Any other exception is a bug: one line saying so, exit status 2
(``SPIN_ATT_TRACEBACK=1`` shows the traceback). numpy's floating-point warnings never reach the
user: every result that matters is checked for finiteness where it is used.
"""
from __future__ import annotations

import argparse
import ast
import importlib
import os
import pkgutil
import sys
import warnings
from functools import cache
from pathlib import Path

INTERNAL_ERROR = "internal error"
"""Marks the one line of an unexpected exception (a bug; the fault-injection suite counts these)."""


@cache
def _subcommands() -> dict[str, tuple[str, str]]:
    """COMMAND -> (module, HELP) of every subcommand module, read from the source (no import)."""
    found = {}
    for info in pkgutil.iter_modules(__path__):
        if info.name.startswith("_"):
            continue
        consts = {}
        for node in ast.parse((Path(__path__[0]) / f"{info.name}.py").read_text()).body:
            if isinstance(node, ast.Assign) and isinstance(node.value, ast.Constant) and len(node.targets) == 1:
                target = node.targets[0]
                if isinstance(target, ast.Name) and target.id in ("COMMAND", "HELP"):
                    consts[target.id] = str(node.value.value)
        if "COMMAND" in consts:
            found[consts["COMMAND"]] = (f"{__name__}.{info.name}", consts.get("HELP", ""))
    return dict(sorted(found.items()))


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The top-level parser: every subcommand listed, the arguments of the one ``argv`` names
    (None: of every one) added, importing only its module."""
    parser = argparse.ArgumentParser(
        prog="spin-att",
        description="GPS attitude determination for a spinning sounding rocket from raw RF bursts.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    commands = _subcommands()
    named = next((a for a in argv if not a.startswith("-")), None) if argv is not None else None
    for command, (module, help_line) in commands.items():
        p = sub.add_parser(command, help=help_line, description=help_line)
        if argv is None or command == named:
            mod = importlib.import_module(module)
            mod.add_arguments(p)
            p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``spin-att`` console script."""
    warnings.simplefilter("ignore", RuntimeWarning)
    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        args = build_parser(argv).parse_args(argv)  # imports the subcommand: Ctrl-C may land here
        import numpy as np  # after parsing: --help needs none of it

        np.seterr(all="ignore")
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("spin-att: interrupted", file=sys.stderr)
        return 130
    except (ValueError, RuntimeError, OSError) as exc:
        print(f"spin-att: error: {' '.join(str(exc).split()) or type(exc).__name__}", file=sys.stderr)
        return 2
    except Exception as exc:
        if os.environ.get("SPIN_ATT_TRACEBACK"):
            raise
        print(f"spin-att: {INTERNAL_ERROR}: {type(exc).__name__}: {exc} (a bug; SPIN_ATT_TRACEBACK=1 shows where)",
              file=sys.stderr)
        return 2


EXIT_AT_ONCE = ("process", "graph")
"""Commands after which :func:`console_main` skips the interpreter's teardown: a finished
``process`` has closed and flushed every file it wrote and joined its workers; freeing the modules
it loaded (numpy, scipy, numba) took 0.4-0.75 s of wall on the loaded machine (2 cores, load 3-5;
0.03-0.04 s with ``os._exit``), time that ``make bench`` counts in the command's wall time. A
finished ``graph`` has waited for every node process (record finalized the bag), shut its own
rclpy context down and written the run information: its teardown (rclpy, numba and the stages'
modules, loaded for the nodes it forks) took 0.29-0.32 s of its 8.6-8.9 s on the quiet machine."""


def console_main() -> None:
    """The ``spin-att`` console script and ``python -m spin_att_nodes.cli``: :func:`main`, then exit
    with its status (at once, standard streams flushed, after the commands of :data:`EXIT_AT_ONCE`)."""
    status = main()
    if next((a for a in sys.argv[1:] if not a.startswith("-")), None) in EXIT_AT_ONCE:
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(status)
    sys.exit(status)


if __name__ == "__main__":
    console_main()
