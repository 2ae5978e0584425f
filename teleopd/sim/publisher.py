"""Sensor host: plays a scenario and publishes DepthFrame, SkeletonFrame and GroundTruth at a fixed rate.

Keys (prefix from the Zenoh config): <prefix>/sensor/<sensor_id>/depth, /skeleton and /truth. A
capture's three messages share seq and stamp_ns; seq counts every frame of the scenario, so frames
a 'dropouts' scenario never publishes show up as seq gaps (their truth is still published, with
dropout = true). Rendering runs in a worker thread one frame ahead, paced to wall-clock time; if
rendering falls behind (one frame costs 11–18 ms of CPU, more on a loaded machine), every frame is
still published, as fast as it is made — the scenario plays slower — and the achieved rate is logged.
"""

from __future__ import annotations

import argparse
import asyncio
import concurrent.futures
import logging
import signal
import time

from .. import keys, messages
from ..bus import Publisher, open_session
from ..config import ZenohConfig
from .alloc import tune_allocator
from .profiles import DEFAULT_PROFILE, profile
from .scenarios import play
from .sensor import Sensor

log = logging.getLogger("teleopd.sim")


def frame_messages(sensor_id: str, seq: int, stamp_ns: int, frame, truth: dict, sensor: Sensor) -> tuple[dict, dict, dict]:
    """DepthFrame, SkeletonFrame and GroundTruth dicts of one rendered frame."""
    depth = messages.depth_frame(sensor_id, seq, stamp_ns, frame.depth, sensor.intrinsics)
    skeleton = messages.skeleton_frame(sensor_id, seq, stamp_ns, {b["body_id"]: b["joints"] for b in frame.bodies})
    gt = messages.make("teleop.GroundTruth", sensor_id=sensor_id, seq=seq, stamp_ns=stamp_ns, **truth)
    return depth, skeleton, gt


async def run_publisher(args: argparse.Namespace, zcfg: ZenohConfig | None = None) -> int:
    """Publish args.scenario (seed, fps, seconds (0 = forever), sensor_id) until done or signalled."""
    zcfg = zcfg or ZenohConfig()
    tune_allocator()
    loop = asyncio.get_running_loop()
    stop = asyncio.Event()

    def on_signals() -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                loop.add_signal_handler(sig, stop.set)
            except (NotImplementedError, RuntimeError):  # not the main thread: rely on cancellation
                pass

    on_signals()
    sensor = profile(args.sensor_profile)
    fps = float(args.fps)
    period = 1.0 / fps
    sid = args.sensor_id
    frames = play(args.scenario, int(args.seed), sensor, fps)
    pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="sim-render")
    session = open_session(zcfg)
    on_signals()  # again: opening a Zenoh session may install its own handlers
    pubs = []
    sent = late = 0
    try:
        pub_depth = Publisher(session, keys.depth(zcfg.prefix, sid), "teleop.DepthFrame")
        pub_skel = Publisher(session, keys.skeleton(zcfg.prefix, sid), "teleop.SkeletonFrame")
        pub_truth = Publisher(session, keys.truth(zcfg.prefix, sid), "teleop.GroundTruth")
        pubs = [pub_depth, pub_skel, pub_truth]
        log.info("sim: scenario %s seed %s at %.1f fps, sensor profile %s (%dx%d), on %s/sensor/%s/{depth,skeleton,truth}",
                 args.scenario, args.seed, fps, sensor.name, sensor.width, sensor.height, zcfg.prefix, sid)
        t0 = time.monotonic()
        due = t0
        seq = 0
        last_report, last_sent = t0, 0
        pending = loop.run_in_executor(pool, next, frames, None)
        while not stop.is_set():
            item = await pending
            if item is None:
                break  # a finite scenario ended
            pending = loop.run_in_executor(pool, next, frames, None)  # render the next one meanwhile
            now = time.monotonic()
            if due > now:
                try:
                    await asyncio.wait_for(stop.wait(), due - now)
                    break
                except asyncio.TimeoutError:
                    pass
            elif now - due > period:
                late += 1
                due = now  # do not try to catch up a backlog
            seq += 1
            frame, truth, step = item
            depth, skel, gt = frame_messages(sid, seq, time.time_ns(), frame, truth, sensor)
            if not step.skip:
                pub_depth.put(depth)
                pub_skel.put(skel)
            pub_truth.put(gt)
            sent += 1
            due += period
            if time.monotonic() - last_report >= 10.0:
                rate = (sent - last_sent) / (time.monotonic() - last_report)
                if rate < 0.9 * fps:
                    log.warning("sim: rendering keeps %.1f of %.1f fps (CPU-bound; the scenario plays slower, "
                                "no frame is dropped)", rate, fps)
                last_report, last_sent = time.monotonic(), sent
            if args.seconds and time.monotonic() - t0 >= float(args.seconds):
                break
        pending.cancel()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        for p in pubs:
            p.undeclare()
        session.close()
        log.info("sim: published %d frames (%d late)", sent, late)
    return 0


def cmd_sim(args: argparse.Namespace) -> int:
    from ..bus import apply_zenoh_args

    return asyncio.run(run_publisher(args, apply_zenoh_args(ZenohConfig(), args))) or 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register `teleopd sim`."""
    from ..bus import add_zenoh_args
    from .profiles import PROFILES
    from .scenarios import SCENARIOS

    p = sub.add_parser("sim", help="simulated Kinect sensor host")
    p.add_argument("--scenario", default="mix", choices=SCENARIOS)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--fps", type=float, default=30.0)
    p.add_argument("--seconds", type=float, default=0, help="stop after this long (default: until stopped)")
    p.add_argument("--sensor-id", default="kinect0")
    p.add_argument("--sensor-profile", default=DEFAULT_PROFILE, choices=list(PROFILES),
                   help="simulated camera: resolution, intrinsics, noise and holes (default: %(default)s)")
    add_zenoh_args(p)
    p.set_defaults(func=cmd_sim)
