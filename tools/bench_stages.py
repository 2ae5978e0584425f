"""Benchmark: microseconds per frame of each stage alone, on the same frames (teleopd.sim pick_and_place,
640x480 ray-cast depth + skeleton), and of the whole pipeline beside them in the same run.

Stages: decode (+validate, both payloads, + pairing), plausibility, the hand-off to the recognition process,
crop (paper 1 §3.1), hand CNN (one 50x50 crop), gesture motion update (per frame) and gesture CNN (one window),
mapping (paper 1 eq. 1), IK (warm-started, the shipped arm), motion limiter, publish (encode + put of
JointCommand and GripperCommand on a Zenoh session with a subscriber in another session). Measured in
interleaved rounds so machine noise hits every stage alike; the figure is the median over all frames, with p99.
The CNNs run on the daemon's inference runtime (teleopd.onnxnet), one thread, as in the daemon.

    .venv/bin/python tools/bench_stages.py [--frames 150] [--rounds 5]
"""

from __future__ import annotations

import argparse
import mmap
import os
import pickle
import re
import sys
import time
from pathlib import Path

import numpy as np

import harness
from teleopd import loopback, messages, plausibility
from teleopd.bus import Publisher
from teleopd.config import BindingConfig, GestureConfig, HandConfig, MappingConfig, PlausibilityConfig, from_dict
from teleopd.pairing import Pairer
from teleopd.pipeline import Frame, Pipeline, bodies_from_skeleton
from teleopd.recognition import frame_job, write_depth


def timed(fn, n: int) -> np.ndarray:
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn(i)
        out[i] = (time.perf_counter_ns() - t0) / 1e3
    return out


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=150, help="distinct sim frames (played forth and back)")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--markdown", help="write the docs/BENCHMARKS.md section body here")
    args = parser.parse_args(argv)

    frames = harness.sim_cycle("pick_and_place", args.frames)
    n = len(frames)
    payloads = []
    for i, (data, bodies, intr) in enumerate(frames):
        stamp = 1_000_000_000 + i * 33_333_333
        d = {"schema": "teleop.DepthFrame", "v": 1, "sensor_id": "kinect0", "seq": i, "stamp_ns": stamp,
             "width": 640, "height": 480, "encoding": "mono16", "data": data, "intrinsics": intr}
        payloads.append((messages.encode(d), messages.encode(messages.skeleton_frame("kinect0", i, stamp, bodies))))
    decoded = [(messages.decode(dp), messages.decode(sp)) for dp, sp in payloads]
    controlling = [next(iter(s["bodies"]), None) for _, s in decoded]
    joints = [bodies_from_skeleton(s)[c["body_id"]] if c else None for (_, s), c in zip(decoded, controlling)]
    usable = [i for i in range(n) if joints[i] is not None]

    stages: dict[str, callable] = {}
    notes: list[str] = []
    pairer = Pairer(20_000_000)

    def decode(i):
        dp, sp = payloads[i % n]
        d = messages.decode(dp, expect="teleop.DepthFrame")
        s = messages.decode(sp, expect="teleop.SkeletonFrame")
        pairer.add_depth(d)
        pairer.match(s)

    stages["decode + validate + pair"] = decode
    plaus = PlausibilityConfig()

    def plausible(i):
        d, s = decoded[i % n]
        plausibility.check(d, plaus)
        plausibility.check(s, plaus)

    stages["plausibility (depth + skeleton)"] = plausible
    # The hand-off of a frame to the recognition process: its depth into the binding's shared slot, the rest
    # pickled as the daemon sends it (the socket write and the child's side are not in this figure).
    slot_fd = os.memfd_create("bench-depth")
    os.ftruncate(slot_fd, decoded[0][0]["depth"].nbytes)
    slot = mmap.mmap(slot_fd, decoded[0][0]["depth"].nbytes)
    os.close(slot_fd)

    def hand_off(i):
        d, s = decoded[i % n]
        bodies = bodies_from_skeleton(s)
        f = Frame(sensor_id="kinect0", seq=i, stamp_ns=s["stamp_ns"], recv_ns=0, now_s=0.0, bodies=bodies,
                  depth=d["depth"], intrinsics=d["intrinsics"], body_id=next(iter(bodies), None))
        write_depth(slot, f.depth)
        pickle.dumps(("frame", 0, i, frame_job(f)), protocol=pickle.HIGHEST_PROTOCOL)

    stages["hand-off to the recognition process (depth to its slot + job pickled)"] = hand_off

    hand_cfg = HandConfig()
    from teleopd.hand.crop import crop_hand

    crops = [crop_hand(decoded[i][0]["depth"], decoded[i][0]["intrinsics"], joints[i]["hand_right"], hand_cfg)
             for i in usable]
    ok_crops = [c for c in crops if c.ok]
    notes.append(f"{len(ok_crops)} of {len(usable)} frames give a usable hand crop")

    def crop(i):
        k = usable[i % len(usable)]
        crop_hand(decoded[k][0]["depth"], decoded[k][0]["intrinsics"], joints[k]["hand_right"], hand_cfg)

    stages["hand crop"] = crop
    try:
        from teleopd.hand.classifier import HandClassifier

        classifier = HandClassifier.load(None)
        stages["hand CNN (1 crop)"] = lambda i: classifier.predict(ok_crops[i % len(ok_crops)].image)
    except Exception as e:  # weights not shipped yet
        notes.append(f"hand CNN skipped: {e}")

    from teleopd.gesture import network
    from teleopd.gesture.recognizer import GestureRecognizer

    gmodel = network.load("")
    gnote = f"shipped weights, ONNX graph on {gmodel.net.runtime}"
    notes.append(f"gesture CNN: {gnote}")
    gcfg = GestureConfig()
    recognizer = GestureRecognizer(gmodel, gcfg)
    for k in usable[: gcfg.window_frames + 5]:  # fill a window first
        recognizer.imager.push(decoded[k][0]["depth"], decoded[k][0]["intrinsics"], joints[k])

    def motion(i):
        k = usable[i % len(usable)]
        recognizer.imager.push(decoded[k][0]["depth"], decoded[k][0]["intrinsics"], joints[k])

    stages["gesture motion update (per frame)"] = motion
    stages["gesture CNN (1 window)"] = lambda i: recognizer.classify()

    from teleopd.ik.model import Robot
    from teleopd.ik.solver import Solver
    from teleopd.mapping import hand_goal
    from teleopd.safety import MotionLimiter

    mcfg = MappingConfig()
    stages["mapping (eq. 1)"] = lambda i: hand_goal(joints[usable[i % len(usable)]], mcfg, "right")
    binding = BindingConfig()
    robot = Robot.load(None)
    solver = Solver(robot, binding.ik)
    targets = [hand_goal(joints[k], mcfg, "right") for k in usable]
    state = {"q": solver.solve(targets[0], None).q}

    def ik(i):
        state["q"] = solver.solve(targets[i % len(targets)], state["q"]).q

    stages["IK (warm start)"] = ik
    limiter = MotionLimiter(robot, binding.safety)
    clock = {"t": 0.0}

    def limit(i):
        clock["t"] += 1 / 30
        limiter.step(clock["t"], state["q"], "tracking", hand=joints[usable[i % len(usable)]]["hand_right"])

    stages["motion limiter"] = limit

    endpoint = f"tcp/127.0.0.1:{loopback.free_port()}"
    pub_sess = loopback.open_session(listen=[endpoint])
    sub_sess = loopback.open_session(connect=[endpoint])
    got = {"n": 0}
    sub = sub_sess.declare_subscriber("teleop/robot/arm0/*", lambda s: got.__setitem__("n", got["n"] + 1))
    pubs = {k: Publisher(pub_sess, f"teleop/robot/arm0/{k}", schema, command=True)
            for k, schema in (("joints", "teleop.JointCommand"), ("gripper", "teleop.GripperCommand"))}
    deadline = time.monotonic() + 10
    while not pubs["joints"].has_subscribers() and time.monotonic() < deadline:
        time.sleep(0.05)
    source = {"sensor_id": "kinect0", "seq": 1, "stamp_ns": 1}
    jc = messages.make("teleop.JointCommand", robot_id="arm0", seq=1, stamp_ns=1, source=source,
                       names=robot.joint_names, positions=[0.1] * robot.nq, velocities=[0.0] * robot.nq,
                       target=[0.3, 0.0, 0.3], reachable=True, ik_error_m=0.0, mode="mirror", state="tracking")
    gc = messages.make("teleop.GripperCommand", robot_id="arm0", seq=1, stamp_ns=1, source=source, command="open",
                       p_closed=0.1, state="tracking")

    def publish(i):
        pubs["joints"].put(jc)
        pubs["gripper"].put(gc)

    stages["publish (encode + put, 2 commands)"] = publish

    # The whole pipeline as the daemon runs it (stages built from config; gesture on only with shipped weights).
    full_cfg = from_dict({"bindings": [{"gesture": {"enabled": gnote == "shipped weights"}}]}).bindings[0]
    try:
        from teleopd.stages import build_stages

        pipeline = Pipeline(build_stages(full_cfg))

        def whole(i):
            d, s = decoded[i % n]
            f = Frame(sensor_id="kinect0", seq=i, stamp_ns=s["stamp_ns"], recv_ns=0, now_s=i / 30,
                      bodies=bodies_from_skeleton(s), depth=d["depth"], intrinsics=d["intrinsics"])
            pipeline.run(f, lambda outputs: None)  # messages built, not published

        stages[f"whole pipeline ({', '.join(st.name for st in pipeline.stages)}; no decode/publish)"] = whole
    except Exception as e:
        notes.append(f"whole pipeline skipped: {type(e).__name__}: {e}")

    for fn in stages.values():  # warm up
        timed(fn, 30)
    samples = {name: [] for name in stages}
    per_round = max(args.frames // 2, 20)
    for _ in range(args.rounds):
        for name, fn in stages.items():
            samples[name].append(timed(fn, per_round))
    sub.undeclare()
    for p in pubs.values():
        p.undeclare()
    pub_sess.close()
    sub_sess.close()

    result = {"frames": n, "rounds": args.rounds, "per_round": per_round, "notes": notes, "stages_us": {}}
    for name, rounds in samples.items():
        x = np.concatenate(rounds)
        result["stages_us"][name] = {"p50": float(np.median(x)), "p99": float(np.percentile(x, 99)),
                                     "round_p50": [float(np.median(r)) for r in rounds]}
    print(f"µs per frame, median (p99) over {args.rounds} interleaved rounds x {per_round} frames:")
    for name, v in result["stages_us"].items():
        print(f"  {name:60s} {v['p50']:9.1f}  ({v['p99']:.1f})")
    for note in notes:
        print(f"  note: {note}")
    if args.markdown:
        shown = " ".join(["tools/bench_stages.py", *(argv if argv is not None else sys.argv[1:])])
        Path(args.markdown).write_text(markdown(result, re.sub(r" --markdown \S+", "", shown)))
    return result


def markdown(r: dict, command: str) -> str:
    whole = next((v["p50"] for k, v in r["stages_us"].items() if k.startswith("whole")), None)
    rows = []
    for name, v in r["stages_us"].items():
        share = f"{100 * v['p50'] / whole:.0f}%" if whole and not name.startswith("whole") else ""
        rows.append(f"| {name} | {v['p50']:.1f} | {v['p99']:.1f} | {share} | "
                    f"{', '.join(f'{x:.0f}' for x in v['round_p50'])} |")
    notes = "".join(f"- {n}\n" for n in r["notes"])
    return f"""Command: `.venv/bin/python {command}` — in-process, CNNs on the daemon's runtime,
{r['frames']} teleopd.sim pick_and_place frames, {r['rounds']} interleaved rounds × {r['per_round']} calls per stage.

| stage | µs p50 | µs p99 | of the whole pipeline (p50) | per-round p50 |
|---|---|---|---|---|
{chr(10).join(rows)}

{notes}"""


if __name__ == "__main__":
    main()
