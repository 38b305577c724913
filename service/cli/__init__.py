"""The ``graspset`` command line. Each command family lives in its own module exposing ``register(subparsers)``.

Command modules import heavy dependencies (``sim``, dartpy, the web stack) inside their handlers, so
``graspset --help`` stays fast and the API process never needs dartpy.
"""

from __future__ import annotations

import argparse
import sys

from . import export, hands, jobs, physics, science

#: The modules that contribute sub-commands, in the order of ``graspset --help``.
COMMAND_MODULES = (physics, science, jobs, export, hands)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspset", description="Grasp-set generation by dynamic simulation under pose uncertainty."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for module in COMMAND_MODULES:
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    rc = args.handler(args)
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
