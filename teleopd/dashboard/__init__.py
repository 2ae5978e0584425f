"""`teleopd dashboard`: a live web view of one sensor, robot and daemon (all assets ship in the package)."""

from __future__ import annotations

import argparse
import asyncio
import sys


def cmd_dashboard(args: argparse.Namespace) -> int:
    from ..bus import apply_zenoh_args, open_session
    from ..config import ZenohConfig
    from ..webauth import WebAuth, WebAuthError
    from .server import Target, parse_http, serve

    try:
        host, _ = parse_http(args.http)
        auth = WebAuth.from_args(args, host)
    except (ValueError, WebAuthError) as e:
        print(f"teleopd dashboard: {e}", file=sys.stderr)
        return 2
    zcfg = apply_zenoh_args(ZenohConfig(), args)
    target = Target(prefix=zcfg.prefix, sensor_id=args.sensor_id, robot_id=args.robot_id, daemon_id=args.daemon_id,
                    depth_width=args.depth_width, depth_fps=args.depth_fps)
    asyncio.run(serve(lambda: open_session(zcfg), target, args.http, auth))
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The `dashboard` subcommand."""
    from ..bus import add_zenoh_args
    from ..webauth import add_web_auth_args

    p = sub.add_parser("dashboard", help="live web dashboard (WebSocket, works offline)")
    p.add_argument("--http", default="127.0.0.1:8080", metavar="HOST:PORT", help="where to serve the page")
    p.add_argument("--sensor-id", default="kinect0")
    p.add_argument("--robot-id", default="arm0")
    p.add_argument("--daemon-id", default="teleopd0")
    p.add_argument("--depth-width", type=int, default=160, help="depth preview width in pixels")
    p.add_argument("--depth-fps", type=float, default=15.0, help="depth preview rate cap")
    add_zenoh_args(p)
    add_web_auth_args(p)
    p.set_defaults(func=cmd_dashboard, log_level_default="warning")
