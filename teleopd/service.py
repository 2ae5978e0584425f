"""Running as a systemd service: the notify protocol, the watchdog, and SIGHUP reloads."""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import logging
import os
import signal
import socket
import sys
import time
from typing import Callable

from .config import Config, ConfigError, to_dict

log = logging.getLogger("teleopd.service")

# How often the STATUS= line (what `systemctl status` shows) is refreshed from the daemon's Status.
STATUS_EVERY_S = 5.0


class Notifier:
    """systemd's notify protocol: datagrams to $NOTIFY_SOCKET; without that variable it does nothing."""

    def __init__(self, env: dict[str, str] | None = None):
        env = os.environ if env is None else env
        address = env.get("NOTIFY_SOCKET", "")
        self._sock: socket.socket | None = None
        self._address: str | bytes = ""
        if address.startswith("@"):  # Linux abstract namespace socket
            self._address = b"\0" + address[1:].encode()
        elif address.startswith("/"):
            self._address = address
        if self._address:
            # Non-blocking: the sends come from the event loop, and a listener that stops reading (a full
            # receive queue) must cost a dropped notification, not a frozen loop.
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC | socket.SOCK_NONBLOCK)
        self.watchdog_s = _watchdog_seconds(env)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def send(self, *fields: str) -> bool:
        """Send `KEY=value` fields in one datagram; False when not under systemd or the socket is gone."""
        if self._sock is None:
            return False
        try:
            self._sock.sendto("\n".join(fields).encode(), self._address)
        except OSError as e:  # systemd restarted, the socket vanished or its queue is full: never stall for it
            log.debug("notify failed: %s", e)
            return False
        return True

    def ready(self, status: str = "") -> bool:
        return self.send("READY=1", *([f"STATUS={status}"] if status else []))

    def reloading(self) -> bool:
        # MONOTONIC_USEC lets systemd (>= 253) tell this reload from an earlier one.
        return self.send("RELOADING=1", f"MONOTONIC_USEC={time.clock_gettime_ns(time.CLOCK_MONOTONIC) // 1000}")

    def stopping(self) -> bool:
        return self.send("STOPPING=1")

    def status(self, text: str) -> bool:
        return self.send(f"STATUS={text}")

    def watchdog(self) -> bool:
        return self.send("WATCHDOG=1")

    async def keepalive(self, describe: Callable[[], str] | None = None) -> None:
        """From the event loop: WATCHDOG=1 at half of WATCHDOG_USEC, so a stalled loop gets restarted."""
        interval = self.watchdog_s / 2 if self.watchdog_s else STATUS_EVERY_S
        last_status = time.monotonic()
        while True:
            if self.watchdog_s:
                self.watchdog()
            if describe is not None and time.monotonic() - last_status >= STATUS_EVERY_S:
                self.status(describe())
                last_status = time.monotonic()
            await asyncio.sleep(min(interval, STATUS_EVERY_S))

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def exit_process(code: int) -> None:
    """End the process now that every session is closed: flush the logs and skip interpreter finalization.

    Tearing down the interpreter after torch was imported takes 1-5 s on a busy 2-core host (measured with
    tests/test_multihost.py), which would break "SIGTERM exits within 1 s" and look like a hang to systemd;
    nothing is left to release by then (sessions, sockets and files are closed explicitly).
    """
    logging.shutdown()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):
            pass
    os._exit(code)


def _watchdog_seconds(env: dict[str, str]) -> float:
    """WATCHDOG_USEC in seconds, 0 when unset or meant for another process (WATCHDOG_PID)."""
    try:
        usec = int(env.get("WATCHDOG_USEC", "0"))
        pid = int(env.get("WATCHDOG_PID", "0"))
    except ValueError:
        return 0.0
    if usec <= 0 or (pid and pid != os.getpid()):
        return 0.0
    return usec / 1e6


def describe(status: dict) -> str:
    """One STATUS= line from a Status message: what `systemctl status teleopd` shows."""
    c = status["counters"]
    states = ", ".join(f"{b['robot_id']}:{b.get('state', '-')}" for b in status["bindings"])
    return (f"serving {len(status['bindings'])} binding(s) [{states}]; frames processed={c['frames_processed']} "
            f"overwritten={c['frames_overwritten']} decode errors={c['decode_errors_total']}")


def describe_daemon(daemon) -> str:
    try:
        return describe(daemon.status())
    except AttributeError:  # between a reload's stop and the new runtime's start
        return "reloading"


def prepare_stages(config: Config) -> list:
    """Each binding's stages; raises when one cannot be built (a model or URDF file that does not load).

    With the recognition process the hand and gesture models are its to load: here they are checked from their
    weights' headers, as at start, so a reload does not put the inference runtime into the daemon's interpreter.
    """
    from .stages import build_stages

    return [build_stages(binding, lazy=config.recognition_process) for binding in config.bindings]


def config_changes(old: Config, new: Config) -> list[str]:
    """Dotted keys whose value differs between two configs (what a reload would change)."""
    changes: list[str] = []

    def walk(a, b, path: str) -> None:
        if isinstance(a, dict) and isinstance(b, dict):
            for key in sorted(set(a) | set(b)):
                walk(a.get(key), b.get(key), f"{path}.{key}" if path else str(key))
        elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b) and a and isinstance(a[0], dict):
            for i, (x, y) in enumerate(zip(a, b)):
                walk(x, y, f"{path}[{i}]")
        elif a != b:
            changes.append(path)

    walk(to_dict(old), to_dict(new), "")
    return changes


async def serve(config: Config, reload_config: Callable[[], Config] | None = None,
                notifier: Notifier | None = None) -> int:
    """Run the daemon under the notify protocol; SIGHUP re-reads the config and restarts the runtime in-process.

    A reload validates the new file first: a bad file is logged and the running config is kept, so a typo
    never takes a working cell down. A good one with changes closes the Zenoh session and opens it again
    with the new config (sessions, models and URDFs are reloaded; pipeline state such as the hand filter
    restarts; the arm sees a short gap in commands, which a driver treats like any stale input). Its models
    and URDFs are loaded first, beside the running daemon: one that does not load is refused like a bad
    file. If the new config still cannot start (say its Zenoh session cannot open), the daemon goes back to
    the config it was running.
    """
    from .daemon import Daemon

    notifier = notifier or Notifier()
    loop = asyncio.get_running_loop()
    reload_requested = False
    prepared: list | None = None  # stages loaded by the reload check, for the next daemon
    daemon = Daemon(config)

    def on_hup() -> None:
        nonlocal config, reload_requested
        if reload_config is None:
            log.warning("SIGHUP ignored: the daemon was started without a config file")
            return
        try:
            new = reload_config()
        except ConfigError as e:
            log.error("reload rejected, keeping the running config: %s", e)
            return
        changes = config_changes(config, new)
        if not changes:
            log.info("reload: config unchanged")
            return
        loop.create_task(apply_reload(new, changes), name="reload")

    async def apply_reload(new: Config, changes: list[str]) -> None:
        nonlocal config, prepared, reload_requested
        # Load the new models and URDFs while the running config keeps serving: a file that does not
        # load is refused here, so the Zenoh session is not closed and reopened for nothing (peers that
        # stay connected through two quick restarts may take long to reconnect).
        try:
            stages = await loop.run_in_executor(None, prepare_stages, new)
        except Exception as e:
            log.error("reload rejected, keeping the running config: the new config cannot start (%s: %s)",
                      type(e).__name__, e)
            return
        log.info(
            "reload: %d change(s): %s", len(changes), ", ".join(changes[:12]) + (" ..." if len(changes) > 12 else "")
        )
        config, prepared, reload_requested = new, stages, True  # the new daemon runs the stages just loaded
        logging.getLogger().setLevel(new.log_level.upper())
        notifier.reloading()
        daemon.stop_event.set()

    def on_term() -> None:  # a stop before Daemon.run installed its own handlers (e.g. while models load)
        daemon.stop_event.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        loop.add_signal_handler(sig, on_term)
    loop.add_signal_handler(signal.SIGHUP, on_hup)
    keepalive: asyncio.Task | None = None

    started = False  # whether the current Daemon reached on_ready (a reload that fails before falls back)

    def on_ready() -> None:
        nonlocal keepalive, started
        started = True
        c = daemon.config
        notifier.ready(f"ready: {len(c.bindings)} binding(s) "
                       + ", ".join(f"{b.sensor_id}->{b.robot_id}" for b in c.bindings)
                       + f", prefix {c.zenoh.prefix}, mode {c.zenoh.mode}")
        if keepalive is None and notifier.enabled:
            keepalive = loop.create_task(notifier.keepalive(lambda: describe_daemon(daemon)), name="watchdog")

    async def announce_stop(d: Daemon) -> None:
        await d.stop_event.wait()
        if not reload_requested:
            notifier.stopping()  # before the sessions close, so `systemctl status` shows "deactivating"

    previous: Config | None = None  # the config that last served, while a reload is starting
    try:
        while True:
            reload_requested, started = False, False
            announcer = loop.create_task(announce_stop(daemon), name="announce-stop")
            try:
                await daemon.run(on_ready=on_ready)
            except Exception as e:
                if previous is None or started:
                    raise
                log.error("reload failed while starting (%s: %s); going back to the previous config",
                          type(e).__name__, e)
                config, previous = previous, None
                daemon = Daemon(config)
                continue
            finally:
                announcer.cancel()
            if not reload_requested:
                break
            previous = daemon.config
            daemon, prepared = Daemon(config, prepared), None
            # Daemon.run replaces these handlers; until it does, a SIGTERM must still reach the new daemon.
            for sig in (signal.SIGTERM, signal.SIGINT):
                loop.add_signal_handler(sig, on_term)
    finally:
        if keepalive is not None:
            keepalive.cancel()
        loop.remove_signal_handler(signal.SIGHUP)
        notifier.close()
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from . import logs
    from .bus import apply_zenoh_args
    from .config import load

    def configure() -> Config:  # also what SIGHUP re-runs, so command-line overrides survive a reload
        config = load(args.config) if args.config else Config()
        config = dataclasses.replace(config, zenoh=apply_zenoh_args(config.zenoh, args))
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
    from .ik.model import RobotModelError
    from .stages.loading import ModelFileError

    try:
        code = asyncio.run(serve(config, configure if args.config else None))
    except (ModelFileError, RobotModelError) as e:  # a configured model or URDF that cannot be used, before READY
        log.error("cannot start: %s", e)
        code = 2
    exit_process(code)  # ends the process: interpreter teardown after torch takes seconds
    return code


def cmd_check_config(args: argparse.Namespace) -> int:
    from .config import load

    try:
        config = load(args.file)
    except ConfigError as e:
        print(f"{args.file}: {e}", file=sys.stderr)
        return 1
    print(f"{args.file}: ok ({len(config.bindings)} binding(s): "
          + ", ".join(f"{b.sensor_id}->{b.robot_id}" for b in config.bindings) + ")")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register `teleopd run` and `teleopd check-config`."""
    from .bus import add_zenoh_args

    run = sub.add_parser("run", help="run the daemon")
    run.add_argument("--config", "-c", help="TOML config (default: built-in defaults, see deploy/teleopd.toml)")
    run.add_argument("--daemon-id", help="override daemon_id")
    add_zenoh_args(run)
    run.set_defaults(func=cmd_run)

    check = sub.add_parser("check-config", help="validate a TOML config and report the bad key")
    check.add_argument("file")
    check.set_defaults(func=cmd_check_config)
