"""`teleopd foxglove`: the bus live in Foxglove (WebSocket protocol, foxglove-sdk): depth, skeleton, arm, states."""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys

__all__ = ["add_parser"]


def cmd_foxglove(args: argparse.Namespace) -> int:
    try:
        import foxglove
    except ImportError:
        print("teleopd foxglove: needs the foxglove extra (pip install 'teleopd[foxglove]')", file=sys.stderr)
        return 2
    from ..bus import apply_zenoh_args, open_session
    from ..webauth import WebAuth, WebAuthError
    from .convert import CameraPose, Converter
    from .gateway import serve_gateway
    from .server import BusView

    try:
        camera = CameraPose.parse(args.camera_pose)
        auth = WebAuth.from_args(args, args.host)
    except (ValueError, WebAuthError) as e:
        print(f"teleopd foxglove: {e}", file=sys.stderr)
        return 2
    from ..config import ZenohConfig

    zcfg = apply_zenoh_args(ZenohConfig(), args)
    session = open_session(zcfg)
    try:
        # Loopback only: every client comes through the gateway, which checks token, TLS and origin.
        server = foxglove.start_server(name="teleopd", host="127.0.0.1", port=0)
    except Exception as e:  # the SDK raises its own error types
        session.close()
        print(f"teleopd foxglove: cannot start the Foxglove server: {e}", file=sys.stderr)
        return 1
    view = BusView(session, zcfg.prefix, Converter(camera))
    view.start()

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await serve_gateway(auth, f"ws://127.0.0.1:{server.port}/", args.host, args.port, stop)

    try:
        asyncio.run(main())
    except OSError as e:  # the public port is taken
        print(f"teleopd foxglove: cannot serve on {args.host}:{args.port}: {e}", file=sys.stderr)
        return 1
    finally:
        view.close()
        server.stop()
        session.close()
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The `foxglove` subcommand."""
    from ..bus import add_zenoh_args
    from ..webauth import add_web_auth_args

    p = sub.add_parser("foxglove", help="serve the bus to Foxglove (WebSocket protocol)")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default: loopback only)")
    p.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765; 0 = any free port)")
    p.add_argument("--camera-pose", default="3.5,0,0.8,180", metavar="X,Y,Z,YAW_DEG",
                   help="where the depth camera sits relative to the robot base, for the 3D view")
    add_web_auth_args(p)  # --token-file, --insecure-public, --tls-cert/--tls-key
    add_zenoh_args(p)
    p.set_defaults(func=cmd_foxglove, log_level_default="warning")
