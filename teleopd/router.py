"""`teleopd router`: a Zenoh router in this process, for sites without the zenohd binary."""

from __future__ import annotations

import argparse
import json
import logging
import signal
import threading

import zenoh

from .service import Notifier

log = logging.getLogger("teleopd.router")

DEFAULT_LISTEN = "tcp/0.0.0.0:7447"


def router_config(config_file: str = "", listen: list[str] | None = None, connect: list[str] | None = None,
                  multicast_scouting: bool = False) -> zenoh.Config:
    """Native config in router mode: the JSON5 file first (TLS, auth, ACL), then the command line on top."""
    conf = zenoh.Config.from_file(config_file) if config_file else zenoh.Config()
    conf.insert_json5("mode", '"router"')
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(listen))
    elif not config_file:
        conf.insert_json5("listen/endpoints", json.dumps([DEFAULT_LISTEN]))
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(connect))
    # Off unless asked for on the command line, whatever the file says: cells on one LAN must not cross-talk.
    conf.insert_json5("scouting/multicast/enabled", json.dumps(multicast_scouting))
    return conf


def run(conf: zenoh.Config, stop: threading.Event | None = None, notifier: Notifier | None = None) -> int:
    """Serve until SIGTERM/SIGINT (or `stop` is set); the session is always closed."""
    stop = stop or threading.Event()
    notifier = notifier or Notifier()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            signal.signal(sig, lambda *_: stop.set())
    try:
        session = zenoh.open(conf)
    except zenoh.ZError as e:  # a port in use, a missing certificate: one line, not a traceback
        log.error("router cannot start: %s", e)
        notifier.close()
        return 1
    try:
        listen = json.loads(conf.get_json("listen/endpoints"))
        if isinstance(listen, dict):  # the built-in default is per mode
            listen = listen.get("router", [])
        log.info("router ready: zid=%s listen=%s", session.info.zid(), ",".join(map(str, listen)) or "-")
        notifier.ready(f"zenoh router {session.info.zid()} listening on {', '.join(map(str, listen))}")
        interval = notifier.watchdog_s / 2 if notifier.watchdog_s else None
        while not stop.wait(interval):
            notifier.watchdog()
        notifier.stopping()
        log.info("router stopping")
    finally:
        session.close()
        notifier.close()
    return 0


def cmd_router(args: argparse.Namespace) -> int:
    try:
        conf = router_config(args.config or "", args.listen, args.connect, args.multicast_scouting)
    except Exception as e:  # zenoh reports a bad file or key as a generic error; name the file
        log.error("bad router config %s: %s", args.config or "<command line>", e)
        return 2
    return run(conf)


def add_parser(sub) -> None:
    """Register `teleopd router`."""
    p = sub.add_parser("router", help="run a Zenoh router in-process (sites without zenohd)")
    p.add_argument("--config", "-c", help="native Zenoh JSON5 config, e.g. deploy/zenoh/router.json5")
    p.add_argument("-l", "--listen", action="append", metavar="ENDPOINT",
                   help=f"endpoint to listen on (repeatable; default {DEFAULT_LISTEN} without --config)")
    p.add_argument("-e", "--connect", action="append", metavar="ENDPOINT", help="another router to connect to")
    p.add_argument("--multicast-scouting", action="store_true", help="enable multicast scouting (off by default)")
    p.set_defaults(func=cmd_router)
