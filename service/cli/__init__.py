"""The ``graspset`` command line. Each command family lives in its own module exposing ``register(subparsers)``.

Command modules import heavy dependencies (``sim``, dartpy, the web stack) inside their handlers, so
``graspset --help`` stays fast and the API process never needs dartpy.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Modules that contribute sub-commands; a module that is not there yet is skipped.
COMMAND_MODULES = ("service.cli.physics", "service.cli.science", "service.cli.jobs")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="graspset", description="Grasp-set generation by dynamic simulation under pose uncertainty."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    rc = args.handler(args)
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
