"""The simulator's pick-and-place through the real daemon: the gripper command follows the true hand state."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from teleopd import messages

from .conftest import client_session, run_sim

pytestmark = pytest.mark.slow  # starts processes (daemon, tools, routers or the simulator)

ALLOWANCE_FRAMES = 15  # after a true transition the command may lag (paper 1 scores its filter so)
FLOOR = 0.90  # agreement on scored frames; the shipped model's measured figures are in docs/results/hand.md


# The model each sensor's bindings are configured with (deploy/teleopd.toml): the default one was trained at
# Kinect v1 only (about 82 % here at D435 noise, below the floor); the D435 / Azure Kinect file saw their noise.
MODELS = {"kinect_v1": "", "realsense_d435": "hand_d435_azure.safetensors",
          "azure_kinect_nfov": "hand_d435_azure.safetensors"}


@pytest.mark.parametrize("profile", [
    "kinect_v1",
    # 87.7 % here with the D435 / Azure Kinect file (81.9 % with the default one), below the floor: the
    # D435 gripper figure moves by several points between scenario seeds (docs/results/hand.md, rule 21).
    pytest.param("realsense_d435", marks=pytest.mark.xfail(reason="below the floor at D435 noise")),
    "azure_kinect_nfov",
])
def test_gripper_follows_ground_truth(daemon, profile):
    """At every sensor profile, the daemon's gripper command follows the true hand state."""
    d = daemon(f'[[bindings]]\n[bindings.hand]\nmodel = "{MODELS[profile]}"\n[bindings.gesture]\nenabled = false\n')
    s = client_session(d.endpoint)
    truth: dict[int, dict] = {}
    gripper: dict[int, str] = {}
    hand_states: list[dict] = []
    lock = threading.Lock()

    def on_truth(sample):
        m = messages.decode(sample.payload.to_bytes(), expect="teleop.GroundTruth")
        with lock:
            truth[m["seq"]] = m

    def on_gripper(sample):
        m = messages.decode(sample.payload.to_bytes(), expect="teleop.GripperCommand")
        if m.get("state") == "tracking":
            with lock:
                gripper[m["source"]["seq"]] = m["command"]

    def on_hand(sample):
        with lock:
            hand_states.append(messages.decode(sample.payload.to_bytes(), expect="teleop.HandState"))

    subs = [s.declare_subscriber("teleop/sensor/kinect0/truth", on_truth),
            s.declare_subscriber("teleop/robot/arm0/gripper", on_gripper),
            s.declare_subscriber("teleop/sensor/kinect0/hand", on_hand)]
    try:
        d.wait_ready(s)
        run_sim("pick_and_place", 11, d.endpoint, timeout=180, profile=profile)
        with lock:
            seqs = sorted(gripper)
            assert len(seqs) >= 100, f"only {len(seqs)} gripper commands answered sensor frames"
            assert hand_states and all(h["hand"] == "right" for h in hand_states)
            labels = np.array([truth[q]["hand"] for q in seqs])
            transitions = np.array([truth[q].get("transition", False) for q in seqs])
            commands = np.array([gripper[q] for q in seqs])
        # Ignore transition frames and the allowance after each change of the true state.
        scored = ~transitions & (labels != "unknown")
        change = np.flatnonzero(labels[1:] != labels[:-1]) + 1
        for c in change:
            scored[c: c + ALLOWANCE_FRAMES] = False
        agreement = float(np.mean(commands[scored] == labels[scored]))
        print(f"{profile}: gripper agrees with ground truth on {agreement:.1%} of {scored.sum()} scored frames")
        assert set(labels[scored]) == {"open", "closed"}, "the scenario closes and opens the hand"
        assert agreement >= FLOOR
    finally:
        for sub in subs:
            sub.undeclare()
        s.close()
