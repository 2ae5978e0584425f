"""Benchmark: the ROS 2 side of one frame (JointState + JointTrajectory + Float64, CDR + attachment + put).

Baseline in the same run: the teleop publish of the same frame (JointCommand + GripperCommand, msgpack +
validation + put), which always goes first; the ratio is what [ros2] enabled adds to a frame's publish path.

    .venv/bin/python tools/bench_ros2.py [--repeats 3000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from teleopd import messages
from teleopd.bus import Publisher
from teleopd.config import BindingConfig, Config, Ros2Config
from teleopd.loopback import open_session
from teleopd.ros2 import Ros2Node


def measure(fn, repeats: int) -> np.ndarray:
    out = np.empty(repeats)
    for i in range(repeats):
        t0 = time.perf_counter_ns()
        fn()
        out[i] = (time.perf_counter_ns() - t0) / 1e3
    return out


def main() -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3000)
    args = parser.parse_args()
    session = open_session()
    source = {"sensor_id": "kinect0", "seq": 1, "stamp_ns": time.time_ns()}
    names = [f"joint_{i}" for i in range(1, 7)]
    joints = messages.make("teleop.JointCommand", robot_id="arm0", seq=1, stamp_ns=time.time_ns(), source=source,
                           names=names, positions=[0.1] * 6, velocities=[0.2] * 6, target=[0.3, 0.0, 0.4],
                           reachable=True, ik_error_m=0.0, mode="mirror", state="tracking")
    gripper = messages.make("teleop.GripperCommand", robot_id="arm0", seq=1, stamp_ns=time.time_ns(), source=source,
                            command="closed", p_closed=0.9, state="tracking")
    outputs = [("joints", joints), ("gripper", gripper)]
    try:
        teleop = {"joints": Publisher(session, "teleop/robot/arm0/joints", "teleop.JointCommand", command=True),
                  "gripper": Publisher(session, "teleop/robot/arm0/gripper", "teleop.GripperCommand", command=True)}
        ros = Ros2Node(session, Config(ros2=Ros2Config(enabled=True))).topics_for(BindingConfig())

        def teleop_publish():
            for name, msg in outputs:
                teleop[name].put(msg)

        def ros_publish():
            ros.publish(outputs)

        measure(teleop_publish, 300), measure(ros_publish, 300)  # warm up
        teleop_t, ros_t = [], []
        for _ in range(5):  # interleaved rounds: machine noise hits both alike
            teleop_t.append(measure(teleop_publish, args.repeats // 5))
            ros_t.append(measure(ros_publish, args.repeats // 5))
        teleop_t, ros_t = np.concatenate(teleop_t), np.concatenate(ros_t)
        assert ros.status()["failed_total"] == 0
    finally:
        session.close()
    result = {
        "ros2_frame_p50_us": float(np.median(ros_t)), "ros2_frame_p99_us": float(np.percentile(ros_t, 99)),
        "teleop_frame_p50_us": float(np.median(teleop_t)), "ratio_p50": float(np.median(ros_t) / np.median(teleop_t)),
    }
    print(f"ROS 2 publish of one frame (JointState + JointTrajectory + Float64, 6 joints): p50 "
          f"{result['ros2_frame_p50_us']:.1f} us, p99 {result['ros2_frame_p99_us']:.1f} us; teleop publish of the "
          f"same frame p50 {result['teleop_frame_p50_us']:.1f} us; ratio {result['ratio_p50']:.2f}x")
    return result


if __name__ == "__main__":
    main()
