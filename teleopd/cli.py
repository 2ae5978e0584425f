"""The `teleopd` command: run the daemon and its companion tools."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import sys
import time

from . import __version__, messages
from .bus import add_zenoh_args, apply_zenoh_args, open_session
from .config import Config, ConfigError, ZenohConfig, load


def _setup_logging(level: str) -> None:
    logging.basicConfig(level=level.upper(), stream=sys.stderr,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")


def _zenoh_from(args: argparse.Namespace, base: ZenohConfig | None = None) -> ZenohConfig:
    return apply_zenoh_args(base or ZenohConfig(), args)


def cmd_run(args: argparse.Namespace) -> int:
    from . import logs, service

    def configure() -> Config:  # also what SIGHUP re-runs, so CLI overrides survive a reload
        config = load(args.config) if args.config else Config()
        config = dataclasses.replace(config, zenoh=_zenoh_from(args, config.zenoh))
        if args.daemon_id:
            config = dataclasses.replace(config, daemon_id=args.daemon_id)
        if args.log_level:
            config = dataclasses.replace(config, log_level=args.log_level)
        return config

    try:
        config = configure()
    except ConfigError as e:
        print(f"teleopd: bad config: {e}", file=sys.stderr)
        return 2
    logs.setup(config.log_level)
    code = asyncio.run(service.serve(config, configure if args.config else None))
    service.exit_process(code)  # ends the process: interpreter teardown after torch takes seconds
    return code


def cmd_check_config(args: argparse.Namespace) -> int:
    try:
        config = load(args.file)
    except ConfigError as e:
        print(f"{args.file}: {e}", file=sys.stderr)
        return 1
    print(f"{args.file}: ok ({len(config.bindings)} binding(s): "
          + ", ".join(f"{b.sensor_id}->{b.robot_id}" for b in config.bindings) + ")")
    return 0


def summarize(msg: dict) -> str:
    """One line per message; depth and crop images summarized, not dumped."""
    body = {k: v for k, v in msg.items() if k not in ("schema", "v", "data", "depth", "image")}
    if "depth" in msg:
        d = msg["depth"]
        valid = d[d > 0]
        body["depth"] = (f"{d.shape[1]}x{d.shape[0]} valid={valid.size / d.size:.0%}"
                         + (f" range={valid.min()}..{valid.max()}mm" if valid.size else ""))
    if "image" in msg:
        body["image"] = f"{msg['width']}x{msg['height']} mono8"
    if "bodies" in msg:
        body["bodies"] = [f"id={b['body_id']} hand_right={[round(c, 3) for c in b['joints']['hand_right']]}"
                          for b in msg["bodies"]]
    return f"{msg['schema'].removeprefix('teleop.')} {body}"


def cmd_watch(args: argparse.Namespace) -> int:
    _setup_logging(args.log_level or "warning")
    session = open_session(_zenoh_from(args))
    deadline = time.monotonic() + args.seconds if args.seconds else None

    def on_sample(sample) -> None:
        try:
            line = summarize(messages.decode(sample.payload.to_bytes()))
        except messages.MessageError as e:
            line = f"INVALID ({e.kind}): {e}"
        print(f"{sample.key_expr}: {line}", flush=True)

    try:
        sub = session.declare_subscriber(args.keyexpr, on_sample)
        while deadline is None or time.monotonic() < deadline:
            time.sleep(0.1)
        sub.undeclare()
    except KeyboardInterrupt:
        pass
    finally:
        session.close()
    return 0


def cmd_sim(args: argparse.Namespace) -> int:
    from .sim.publisher import run_publisher

    _setup_logging(args.log_level or "info")
    return asyncio.run(run_publisher(args, _zenoh_from(args))) or 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="teleopd", description=__doc__)
    parser.add_argument("--version", action="version", version=f"teleopd {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run the daemon")
    run.add_argument("--config", "-c", help="TOML config (default: built-in defaults, see deploy/teleopd.toml)")
    run.add_argument("--daemon-id", help="override daemon_id")
    run.add_argument("--log-level", choices=["debug", "info", "warning", "error"])
    add_zenoh_args(run)
    run.set_defaults(func=cmd_run)

    check = sub.add_parser("check-config", help="validate a TOML config and report the bad key")
    check.add_argument("file")
    check.set_defaults(func=cmd_check_config)

    watch = sub.add_parser("watch", help="print teleop messages live")
    watch.add_argument("keyexpr", nargs="?", default="teleop/**")
    watch.add_argument("--seconds", type=float, default=0, help="stop after this long (default: until Ctrl-C)")
    watch.add_argument("--log-level", choices=["debug", "info", "warning", "error"])
    add_zenoh_args(watch)
    watch.set_defaults(func=cmd_watch)

    sim = sub.add_parser("sim", help="simulated Kinect sensor host")
    sim.add_argument("--scenario", default="mix",
                     choices=["pick_and_place", "gestures", "idle", "walk_turn", "two_people", "dropouts", "mix"])
    sim.add_argument("--seed", type=int, default=0)
    sim.add_argument("--fps", type=float, default=30.0)
    sim.add_argument("--seconds", type=float, default=0, help="stop after this long (default: until stopped)")
    sim.add_argument("--sensor-id", default="kinect0")
    sim.add_argument("--log-level", choices=["debug", "info", "warning", "error"])
    add_zenoh_args(sim)
    sim.set_defaults(func=cmd_sim)
    from . import recording
    recording.add_parser(sub)  # record, replay, info
    from . import dashboard
    dashboard.add_parser(sub)  # dashboard
    from . import router
    router.add_parser(sub)  # router
    from . import demo
    demo.add_parser(sub)  # demo
    from . import robothost
    robothost.add_parser(sub)  # robot
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.func(args)
