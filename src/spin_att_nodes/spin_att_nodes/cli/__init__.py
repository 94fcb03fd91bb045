"""``spin-att``: the command-line front end. One module per subcommand in this package.

Each subcommand module defines ``COMMAND`` (its name), ``HELP`` (one line),
``add_arguments(parser)`` and ``run(args) -> int``. Project errors (``ValueError``,
``RuntimeError`` subclasses raised for bad input, ``OSError``) are printed as one line, exit
status 2. Any other exception is a bug: one line saying so, exit status 2
(``SPIN_ATT_TRACEBACK=1`` shows the traceback). numpy's floating-point warnings never reach the
user: every result that matters is checked for finiteness where it is used.
"""
from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys
import warnings
from types import ModuleType

import numpy as np

INTERNAL_ERROR = "internal error"
"""Marks the one line of an unexpected exception (a bug; the fault-injection suite counts these)."""


def _subcommands() -> list[ModuleType]:
    mods = []
    for info in pkgutil.iter_modules(__path__):
        if not info.name.startswith("_"):
            mod = importlib.import_module(f"{__name__}.{info.name}")
            if hasattr(mod, "COMMAND"):
                mods.append(mod)
    return sorted(mods, key=lambda m: m.COMMAND)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    parser = argparse.ArgumentParser(
        prog="spin-att",
        description="GPS attitude determination for a spinning sounding rocket from raw RF bursts.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for mod in _subcommands():
        p = sub.add_parser(mod.COMMAND, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``spin-att`` console script."""
    warnings.simplefilter("ignore", RuntimeWarning)
    np.seterr(all="ignore")
    try:
        args = build_parser().parse_args(argv)  # imports every subcommand: Ctrl-C may land here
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


if __name__ == "__main__":
    sys.exit(main())
