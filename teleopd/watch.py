"""`teleopd watch`: decode and print teleop messages live, one line each."""

from __future__ import annotations

import argparse
import time

from . import messages
from .bus import add_zenoh_args, apply_zenoh_args, open_session
from .config import ZenohConfig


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
    session = open_session(apply_zenoh_args(ZenohConfig(), args))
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


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register `teleopd watch`."""
    p = sub.add_parser("watch", help="print teleop messages live")
    p.add_argument("keyexpr", nargs="?", default="teleop/**")
    p.add_argument("--seconds", type=float, default=0, help="stop after this long (default: until Ctrl-C)")
    add_zenoh_args(p)
    p.set_defaults(func=cmd_watch, log_level_default="warning")
