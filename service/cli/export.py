"""``graspset export SET_ID --format … --out FILE``: a stored grasp set in a file, from the configured database (the
same bytes as ``GET /v1/grasp-sets/{id}?format=…``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from worker.defaults import EXPORT_FORMATS

EXIT_NOT_FOUND = 1


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "export",
        help="write a stored grasp set: json, csv, acronym (HDF5), graspgen (JSON), moveit (moveit_msgs/Grasp JSON)",
    )
    p.add_argument(
        "grasp_set_id", type=int, metavar="SET_ID", help="the grasp set's id (GET /v1/jobs/{id}: grasp_set_id)"
    )
    p.add_argument("--format", required=True, choices=EXPORT_FORMATS)
    p.add_argument("--out", required=True, metavar="FILE", help="output file ('-' = standard output)")
    p.add_argument(
        "--db",
        metavar="URL",
        help="SQLAlchemy database URL (default: GRASPSET_DATABASE_URL or sqlite:///<GRASPSET_DATA_DIR>/graspset.db)",
    )
    p.set_defaults(handler=cmd_export)


def cmd_export(args: argparse.Namespace) -> int:
    from service.exports import export_grasp_set
    from worker.errors import NotFound
    from worker.runtime import get_database
    from worker.settings import Settings

    settings = Settings(**({"database_url": args.db} if args.db else {}))
    db = get_database(settings.database_url, migrate=settings.auto_migrate)
    try:
        with db.session() as s:
            out = export_grasp_set(s, args.grasp_set_id, args.format)
    except NotFound as exc:
        print(f"graspset: error: {exc}", file=sys.stderr)
        return EXIT_NOT_FOUND
    if args.out == "-":
        sys.stdout.buffer.write(out.content)
    else:
        Path(args.out).write_bytes(out.content)
        print(f"grasp set {args.grasp_set_id} ({args.format}, {len(out.content)} bytes) written to {args.out}")
    return 0
