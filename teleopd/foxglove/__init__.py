"""`teleopd foxglove`: the bus live in Foxglove (WebSocket protocol, foxglove-sdk): depth, skeleton, arm, states."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
import threading

__all__ = ["add_parser"]

log = logging.getLogger("teleopd.foxglove")


def cmd_foxglove(args: argparse.Namespace) -> int:
    try:
        import foxglove
    except ImportError:
        print("teleopd foxglove: needs the foxglove extra (pip install 'teleopd[foxglove]')", file=sys.stderr)
        return 2
    from ..bus import apply_zenoh_args, open_session
    from ..config import ZenohConfig
    from .convert import CameraPose, Converter
    from .server import BusView

    try:
        camera = CameraPose.parse(args.camera_pose)
        tls = {}
        if bool(args.tls_cert) != bool(args.tls_key):
            raise ValueError("--tls-cert and --tls-key go together")
        if args.tls_cert:
            with open(args.tls_cert, "rb") as cert, open(args.tls_key, "rb") as key:
                tls = {"tls_cert": cert.read(), "tls_key": key.read()}
    except (ValueError, OSError) as e:
        print(f"teleopd foxglove: {e}", file=sys.stderr)
        return 2
    if args.host not in ("127.0.0.1", "localhost", "::1") and not tls:
        log.warning("serving %s without TLS: anyone who reaches this port sees the cell's cameras", args.host)
    zcfg = apply_zenoh_args(ZenohConfig(), args)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    session = open_session(zcfg)
    try:
        server = foxglove.start_server(name="teleopd", host=args.host, port=args.port, **tls)
    except Exception as e:  # the SDK raises its own error types (port in use, bad certificate)
        session.close()
        print(f"teleopd foxglove: cannot serve on {args.host}:{args.port}: {e}", file=sys.stderr)
        return 1
    view = BusView(session, zcfg.prefix, Converter(camera))
    view.start()
    scheme = "wss" if tls else "ws"
    print(f"foxglove: {scheme}://{args.host}:{server.port} (subprotocol foxglove.sdk.v1); "
          f"open it in Foxglove with deploy/foxglove-layout.json", file=sys.stderr, flush=True)
    try:
        stop.wait()
    finally:
        view.close()
        server.stop()
        session.close()
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The `foxglove` subcommand."""
    from ..bus import add_zenoh_args

    p = sub.add_parser("foxglove", help="serve the bus to Foxglove (WebSocket protocol)")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default: loopback only)")
    p.add_argument("--port", type=int, default=8765, help="WebSocket port (default 8765; 0 = any free port)")
    p.add_argument("--camera-pose", default="3.5,0,0.8,180", metavar="X,Y,Z,YAW_DEG",
                   help="where the depth camera sits relative to the robot base, for the 3D view")
    p.add_argument("--tls-cert", metavar="PEM", help="serve wss:// with this certificate (with --tls-key)")
    p.add_argument("--tls-key", metavar="PEM", help="PKCS#8 private key of --tls-cert")
    add_zenoh_args(p)
    p.set_defaults(func=cmd_foxglove, log_level_default="warning")
