"""`teleopd demo`: the simulated sensor, the daemon and the dashboard on loopback, with a live terminal summary."""

from __future__ import annotations

import argparse
import math
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

from . import keys, loopback, messages
from .sim.scenarios import SCENARIOS

REFRESH_S = 0.25


class Child(loopback.Child):
    """One named `teleopd ...` child of the demo, in its own process group (Ctrl-C reaches only the demo)."""

    def __init__(self, name: str, args: list[str], logdir: Path):
        self.name = name
        super().__init__(args, logdir / f"{name}.log", own_group=True)

    def stop(self, timeout: float = 5.0) -> float:
        return super().stop(timeout=timeout)


class Monitor:
    """Newest message of each output the summary shows, from Zenoh's threads."""

    def __init__(self, session, prefix: str, sensor_id: str, robot_id: str, daemon_id: str):
        self._lock = threading.Lock()
        self.latest: dict[str, tuple[dict, float]] = {}
        self.counts: dict[str, int] = {}
        self.last_gesture: tuple[dict, float] | None = None
        self._subs = []
        watched = {
            "hand": keys.hand(prefix, sensor_id), "gesture": keys.gesture(prefix, sensor_id),
            "joints": keys.joints(prefix, robot_id), "gripper": keys.gripper(prefix, robot_id),
            "status": keys.status(prefix, daemon_id), "skeleton": keys.skeleton(prefix, sensor_id),
            "state": keys.robot_state(prefix, robot_id),
        }
        for name, key in watched.items():
            self._subs.append(session.declare_subscriber(key, self._handler(name)))

    def _handler(self, name: str):
        def on_sample(sample) -> None:
            if name == "skeleton":  # only counted: the sensor is alive
                with self._lock:
                    self.counts[name] = self.counts.get(name, 0) + 1
                return
            try:
                msg = messages.decode(sample.payload.to_bytes())
            except messages.MessageError:
                return
            now = time.monotonic()
            with self._lock:
                self.latest[name] = (msg, now)
                self.counts[name] = self.counts.get(name, 0) + 1
                if name == "gesture":
                    self.last_gesture = (msg, now)
        return on_sample

    def snapshot(self) -> tuple[dict[str, tuple[dict, float]], dict[str, int]]:
        with self._lock:
            return dict(self.latest), dict(self.counts)

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def _age(t: float | None, now: float) -> str:
    return "-" if t is None else f"{now - t:4.1f}s ago"


def render(latest: dict, counts: dict, *, elapsed: float, seconds: float, endpoint: str, dashboard: str,
           sensor: str, children: list[Child], width: int = 100) -> str:
    """The one-screen summary."""
    now = time.monotonic()
    rule = "─" * min(width, 100)
    left = f"  stops in {max(0.0, seconds - elapsed):.0f}s" if seconds else "  Ctrl-C to stop"
    lines = [f"teleopd demo  {elapsed:6.1f}s{left}", rule,
             f"zenoh    {endpoint} (peer, scouting off)   sensor: {sensor}",
             f"dashboard {dashboard}", rule]
    status = latest.get("status", (None, None))[0]
    if status:
        c = status["counters"]
        b = status["bindings"][0] if status["bindings"] else {}
        lines.append(f"frames   in {c['frames_in']:>6}  processed {c['frames_processed']:>6}  "
                     f"overwritten {c['frames_overwritten']:>5}  decode errors {c['decode_errors_total']}")
        lat = b.get("latency_ms", status.get("latency_ms", {}))
        e2e = lat.get("e2e", {})
        stages = "  ".join(f"{k.removeprefix('stage.')} {v['p50']:.1f}" for k, v in lat.items() if k.startswith("stage."))
        lines.append(f"latency  e2e p50 {e2e.get('p50', 0):6.2f} ms  p99 {e2e.get('p99', 0):6.2f} ms   "
                     f"stages p50 [ms]: {stages or '-'}")
    else:
        lines.append("frames   (waiting for the daemon's Status)")
        lines.append("")
    hand, t_hand = latest.get("hand", (None, None))
    if hand:
        lines.append(f"hand     {hand['hand']:<5} filtered {hand['filtered']:<7} raw {hand['raw']:<7} "
                     f"p_closed {hand['p_closed']:.2f}   ({_age(t_hand, now)})")
    else:
        lines.append("hand     - (no HandState yet)")
    gesture, t_gesture = latest.get("gesture", (None, None))
    if gesture:
        action = f" -> {gesture['action']}" if gesture.get("action") else ""
        lines.append(f"gesture  {gesture['label']:<11} conf {gesture['confidence']:.2f}{action}   "
                     f"({_age(t_gesture, now)}, {counts.get('gesture', 0)} events)")
    else:
        lines.append("gesture  - (none recognized yet)")
    joints, t_joints = latest.get("joints", (None, None))
    gripper = latest.get("gripper", (None, None))[0]
    if joints:
        lines.append(f"arm      state {joints['state']:<8} mode {joints['mode']:<6} reachable {str(joints['reachable']):<5} "
                     f"ik error {joints['ik_error_m'] * 1000:5.1f} mm   gripper {gripper['command'] if gripper else '-'}"
                     f"   ({_age(t_joints, now)})")
        cells = [f"{n} {math.degrees(p):7.1f}°" for n, p in zip(joints["names"], joints["positions"])]
        for i in range(0, len(cells), 4):
            lines.append("  joints " + "  ".join(cells[i:i + 4]))
        x, y, z = joints["target"]
        lines.append(f"  target  [{x:+.3f}, {y:+.3f}, {z:+.3f}] m")
        measured, t_measured = latest.get("state", (None, None))
        if measured:
            where = dict(zip(measured["names"], measured["positions"]))
            cells = [f"{n} {math.degrees(where[n]):7.1f}°" for n in joints["names"] if n in where]
            lines.append(f"  measured ({measured['driver']}, {measured['state']}{', ' + measured['message'] if measured['message'] else ''}, "
                         f"{_age(t_measured, now)})" + (f"   hold: {joints['reason']}" if joints.get("reason") else ""))
            for i in range(0, len(cells), 4):
                lines.append("  joints " + "  ".join(cells[i:i + 4]))
    else:
        lines.append("arm      - (no JointCommand yet)")
    lines.append(rule)
    lines.append("processes " + "  ".join(f"{c.name}:{'up' if c.alive() else f'exited {c.proc.returncode}'}"
                                          for c in children)
                 + f"   skeletons seen {counts.get('skeleton', 0)}")
    return "\n".join(lines)


def run_demo(args: argparse.Namespace) -> int:
    prefix, sensor_id, robot_id, daemon_id = "teleop", "kinect0", "arm0", "teleopd0"
    endpoint = loopback.loopback_endpoint()
    logdir = Path(args.logdir) if args.logdir else Path(tempfile.mkdtemp(prefix="teleopd-demo-"))
    logdir.mkdir(parents=True, exist_ok=True)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())

    # Every child starts before this process opens a Zenoh session (never fork after opening one).
    # The daemon listens; everyone else connects to it. No multicast: nothing leaks onto the LAN.
    peer = ["-m", "peer", "-e", endpoint]
    daemon_args = ["run", "-l", endpoint, *(["--config", args.config] if args.config else [])]
    children = [Child("daemon", daemon_args, logdir),
                Child("sim", ["sim", "--scenario", args.scenario, *peer], logdir),
                # The simulated arm executing the commands (MuJoCo, the daemon's own URDF).
                # 100 Hz servo updates (physics still in 2 ms steps): the demo shares its machine with everything else.
                Child("robot", ["robot", "--driver", "mujoco", "--robot-id", robot_id, "--servo-rate", "100", *peer],
                      logdir)]
    dashboard = "off (--no-dashboard)"
    if not args.no_dashboard:
        http = f"127.0.0.1:{args.http_port or loopback.free_port()}"
        children.append(Child("dashboard", ["dashboard", "--http", http, *peer], logdir))
        dashboard = f"http://{http}/"

    import zenoh

    session = None
    monitor = None
    tty = sys.stdout.isatty()
    t0 = time.monotonic()
    code = 0
    try:
        # The daemon may take a few seconds to load its models; keep trying until it listens.
        while session is None and not stop.is_set():
            if not children[0].alive():
                raise RuntimeError("the daemon exited during start-up")
            try:
                session = loopback.open_session(connect=endpoint)
            except zenoh.ZError:
                time.sleep(0.2)
        if session is None:
            return 130
        monitor = Monitor(session, prefix, sensor_id, robot_id, daemon_id)
        sensor = f"teleopd sim --scenario {args.scenario}"
        print(f"teleopd demo: logs in {logdir}; dashboard {dashboard}", flush=True)
        last_plain = 0.0
        while not stop.is_set():
            elapsed = time.monotonic() - t0
            if args.seconds and elapsed >= args.seconds:
                break
            dead = [c for c in children if not c.alive()]
            if dead:
                raise RuntimeError(f"{dead[0].name} exited with {dead[0].proc.returncode}")
            latest, counts = monitor.snapshot()
            screen = render(latest, counts, elapsed=elapsed, seconds=args.seconds, endpoint=endpoint,
                            dashboard=dashboard, sensor=sensor, children=children,
                            width=shutil.get_terminal_size().columns)
            if tty:
                sys.stdout.write("\x1b[H\x1b[J" + screen + "\n")  # redraw in place
                sys.stdout.flush()
            elif time.monotonic() - last_plain >= 5.0:  # a log, not a terminal: a full summary now and then
                print(screen + "\n", flush=True)
                last_plain = time.monotonic()
            stop.wait(REFRESH_S)
        latest, counts = monitor.snapshot()
        print(render(latest, counts, elapsed=time.monotonic() - t0, seconds=args.seconds, endpoint=endpoint,
                     dashboard=dashboard, sensor=sensor, children=children), flush=True)
    except RuntimeError as e:
        code = 1
        print(f"\nteleopd demo: {e}", file=sys.stderr)
        for c in children:
            if c.log.exists():
                print(f"--- {c.name} ({c.log}) ---\n{c.tail()}", file=sys.stderr)
    finally:
        if monitor is not None:
            monitor.close()
        if session is not None:
            session.close()
        # Sensor first (no new input), then the dashboard, then the daemon: its last commands are seen out.
        order = {"sim": 0, "dashboard": 1, "daemon": 2, "robot": 3}
        for c in sorted(children, key=lambda c: order[c.name]):
            took = c.stop()
            if code == 0:
                print(f"stopped {c.name} in {took:.2f}s (exit {c.proc.returncode})", flush=True)
    return code


def add_parser(sub) -> None:
    """Register `teleopd demo`."""
    p = sub.add_parser("demo", help="sensor simulator + daemon + dashboard on loopback, with a live summary")
    p.add_argument("--seconds", type=float, default=0, help="stop after this long (default: until Ctrl-C)")
    p.add_argument("--scenario", default="mix", choices=SCENARIOS, help="simulator scenario (default: mix)")
    p.add_argument("--config", help="daemon TOML config (default: built-in defaults)")
    p.add_argument("--http-port", type=int, default=0, help="dashboard port (default: a free one)")
    p.add_argument("--no-dashboard", action="store_true", help="do not start the dashboard")
    p.add_argument("--logdir", help="where the children's logs go (default: a new temporary directory)")
    p.set_defaults(func=run_demo)
