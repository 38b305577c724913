"""``graspset hands list | show | check``: the hands graspset knows, and checking a hand of your own.

``check HANDFILE`` builds a URDF + hand file exactly as a job would (the HandSpec, then a DART skeleton), prints the
hand-frame pose of every link at each default preshape and fully closed, any self-collisions there, and draws the
open and the closed hand as PNGs. A defect prints one line naming the file, the element and the defect (exit 2).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

EXIT_INVALID_INPUT = 2


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("hands", help="list, show or check robot hands (URDF + hand file)")
    sub = p.add_subparsers(dest="hands_command", metavar="ACTION")
    sub.required = True
    ls = sub.add_parser("list", help="the built-in hands (and with --db a database's uploaded ones)")
    ls.add_argument("--db", metavar="URL", help="also list the hands of this database (SQLAlchemy URL)")
    ls.add_argument("--json", action="store_true", help="JSON instead of a table")
    ls.set_defaults(handler=cmd_list)
    show = sub.add_parser("show", help="one hand's links, joints, motors and preshape DOFs (JSON)")
    show.add_argument("hand", help="a built-in hand's name or a *.hand.toml file")
    show.set_defaults(handler=cmd_show)
    check = sub.add_parser("check", help="build a hand file, print its kinematics, draw it open and closed")
    check.add_argument("hand_file", type=Path, metavar="HANDFILE", help="the *.hand.toml (its URDF beside it)")
    check.add_argument("--out-dir", type=Path, default=Path("."), help="where the PNGs go (default: here)")
    check.add_argument("--size", type=int, default=500, metavar="PX", help="PNG size (default 500)")
    check.set_defaults(handler=cmd_check)


def _err(message: str) -> int:
    print(f"graspset: error: {message}", file=sys.stderr)
    return EXIT_INVALID_INPUT


def resolve_hand(name_or_file: str):
    """A built-in hand by name, or the hand of a ``*.hand.toml`` file."""
    from sim.hands import BUILT_IN_HAND_FILES, get_hand, load_hand_file

    if name_or_file in BUILT_IN_HAND_FILES:
        return get_hand(name_or_file)
    return load_hand_file(Path(name_or_file))


def cmd_list(args: argparse.Namespace) -> int:
    from sim.hands import BUILT_IN_HAND_FILES
    from sim.hands.handfile import parse_hand_file

    rows: list[dict[str, Any]] = []
    for name, path in BUILT_IN_HAND_FILES.items():
        hf = parse_hand_file(path.read_bytes(), path.name)
        rows.append(
            {"name": name, "source": "built-in", "preshape_dofs": list(hf.preshape), "description": hf.description}
        )
    if args.db:
        from worker.hands import hand_rows
        from worker.runtime import get_database

        for row in hand_rows(get_database(args.db, migrate=False)):
            if row["source"] == "upload":
                rows.append({k: row[k] for k in ("name", "source", "description", "id")} | {
                    "preshape_dofs": list(row["preshape_dofs"] or {})})  # fmt: skip
    if args.json:
        print(json.dumps(rows))
        return 0
    for r in rows:
        print(
            f"{r['name']:<16} {r['source']:<9} preshape: {', '.join(r['preshape_dofs']):<24} {r['description'] or ''}"
        )
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from sim.errors import InvalidHand
    from worker.hands import hand_summary

    try:
        hand = resolve_hand(args.hand)
    except InvalidHand as e:
        return _err(str(e))
    out = hand_summary(hand) | {
        "joints": [
            {"name": j.name, "kind": j.kind, "parent": j.parent, "child": j.child, "lower": j.lower, "upper": j.upper,
             "role": j.role} for j in hand.joints
        ],
        "self_collision_ignore": [list(p) for p in hand.self_collision_ignore],
        "hold_rule": hand.hold_rule.description,
        "source": hand.source,
    }  # fmt: skip
    print(json.dumps(out, indent=2))
    return 0


def _pose_line(T) -> str:
    from scipy.spatial.transform import Rotation

    rpy = Rotation.from_matrix(T[:3, :3]).as_euler("xyz")
    xyz = " ".join(f"{v * 1e3:8.1f}" for v in T[:3, 3])
    return f"xyz mm {xyz}   rpy deg {' '.join(f'{math.degrees(v):7.1f}' for v in rpy)}"


def cmd_check(args: argparse.Namespace) -> int:
    import numpy as np
    import trimesh

    from sim.engine import KinematicScene
    from sim.errors import InvalidHand
    from sim.hands.loader import load_hand_file
    from sim.objects import prepare_object
    from sim.visual import hand_png

    try:
        hand = load_hand_file(args.hand_file)
        probe = prepare_object(trimesh.creation.box(extents=(0.02, 0.02, 0.02)), mass_kg=0.1)
        scene = KinematicScene(probe, hand)
    except InvalidHand as e:
        return _err(str(e))
    far = np.eye(4)
    far[2, 3] = 1.0
    print(f"{hand.name}: {len(hand.links)} links, {len(hand.joints)} joints, {len(hand.motors)} motor(s); "
          f"palm z {hand.palm_z_m * 1e3:.1f} mm, TCP z {hand.tcp_z_m * 1e3:.1f} mm, "
          f"reach {hand.approach_depth_m * 1e3:.1f} mm")  # fmt: skip
    configs = [(f"preshape {dict(p) or 'defaults'}", hand.initial_joint_positions(p)) for p in hand.default_preshapes]
    configs = configs or [("preshape defaults", hand.initial_joint_positions({}))]
    configs.append(("closed", hand.closed_joint_positions()))
    for label, q in configs:
        print(f"\n{label}: " + ", ".join(f"{k}={v:.4f}" for k, v in q.items()))
        for link, T in hand.forward_kinematics(q).items():
            print(f"  {link:<28} {_pose_line(T)}")
        scene.set_hand(far, q)
        hits = scene.self_collisions()
        print("  self-collisions: " + (", ".join(f"{a}-{b} {d * 1e3:.1f} mm" for a, b, d in hits) or "none"))
    args.out_dir.mkdir(parents=True, exist_ok=True)
    for label, q in (("open", configs[0][1]), ("closed", configs[-1][1])):
        path = args.out_dir / f"{hand.name}_{label}.png"
        path.write_bytes(hand_png(hand, q, size_px=args.size))
        print(f"wrote {path}")
    return 0
