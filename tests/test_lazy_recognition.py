"""lazy_recognition: READY with the command path while the recognition models load; bad weights still fail the start."""

from __future__ import annotations

import asyncio
import sys
import threading
import time

import pytest

from harness import process_tree
from teleopd import daemon as daemon_module
from teleopd import messages
from teleopd.config import BindingConfig, GestureConfig, HandConfig, from_dict
from teleopd.sim.stick import depth, skeleton
from teleopd.stages import build_stages
from teleopd.stages.loading import ModelFileError

from .conftest import client_session, free_port, run_sim


async def _ready_before_models(monkeypatch) -> None:
    release = threading.Event()
    real = daemon_module.build_recognition

    def held_back(binding, arm):  # the real models, once the test lets them load
        release.wait(60)
        return real(binding, arm)

    monkeypatch.setattr(daemon_module, "build_recognition", held_back)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    # The models load in the daemon's own thread here (the recognition process has its own test file).
    cfg = from_dict({"recognition_process": False, "zenoh": {"listen": [endpoint]}})
    d = daemon_module.Daemon(cfg)
    at_ready: list[dict] = []
    task = asyncio.create_task(d.run(on_ready=lambda: at_ready.append(d.status())))
    s = client_session(endpoint)
    hands: list[dict] = []
    joints: list[dict] = []
    subs = [s.declare_subscriber("teleop/sensor/kinect0/hand",
                                 lambda x: hands.append(messages.decode(x.payload.to_bytes()))),
            s.declare_subscriber("teleop/robot/arm0/joints",
                                 lambda x: joints.append(messages.decode(x.payload.to_bytes())))]
    seq = 0

    async def send_until(predicate, what: str) -> None:
        nonlocal seq
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            assert not task.done(), task.result()
            seq += 1
            s.put("teleop/sensor/kinect0/depth", messages.encode(depth(seq)))
            s.put("teleop/sensor/kinect0/skeleton", messages.encode(skeleton(seq)))
            await asyncio.sleep(1 / 30)
            if predicate():
                return
        raise AssertionError(f"timed out waiting for {what}")

    try:
        while not at_ready:
            assert not task.done(), task.result()
            await asyncio.sleep(0.02)
        assert at_ready[0]["bindings"][0]["recognition_models"] == "loading"
        await send_until(lambda: hands and any(j["source"]["seq"] > 0 for j in joints), "a HandState and a command")
        assert all(h["reason"] == "loading" and h["raw"] == "unknown" for h in hands), hands[:3]
        release.set()
        await send_until(lambda: d.status()["bindings"][0]["recognition_models"] == "loaded", "the models")
        loaded_from = seq
        await send_until(lambda: any(h["seq"] > loaded_from for h in hands), "a HandState from the model")
        assert [h for h in hands if h["seq"] > loaded_from][0].get("reason") != "loading"
        assert d.status()["bindings"][0]["hand_model"].endswith(".safetensors")
    finally:
        release.set()
        for sub in subs:
            sub.undeclare()
        s.close()
        d.stop_event.set()
        await task


@pytest.mark.slow
def test_ready_comes_before_the_models_and_handstate_says_loading(monkeypatch):
    """The daemon announces READY (and commands the arm) before the recognition models are loaded; HandState says
    reason "loading" until they are, then the real hand stage takes over and Status says recognition_models loaded."""
    asyncio.run(_ready_before_models(monkeypatch))


async def _load_failure(monkeypatch) -> None:
    def broken(binding, arm):
        raise ValueError("tensors do not fit")

    monkeypatch.setattr(daemon_module, "build_recognition", broken)
    cfg = from_dict({"recognition_process": False, "zenoh": {"listen": [f"tcp/127.0.0.1:{free_port()}"]}})
    with pytest.raises(RuntimeError, match="recognition models failed to load: ValueError: tensors do not fit"):
        await asyncio.wait_for(daemon_module.Daemon(cfg).run(), 60)


@pytest.mark.slow
def test_a_model_that_fails_to_load_after_ready_ends_the_daemon(monkeypatch):
    """A model that passes the header check but does not load ends the daemon with an error naming why."""
    asyncio.run(_load_failure(monkeypatch))


@pytest.mark.parametrize("section", ["hand", "gesture"])
def test_a_weights_file_that_is_not_safetensors_fails_the_lazy_start(tmp_path, section):
    """A configured hand or gesture model that is not a safetensors file is refused while the stages are built
    (before READY), with the file named, although its model would only load later."""
    bad = tmp_path / "model.safetensors"
    bad.write_bytes(b"\x10\x00\x00\x00\x00\x00\x00\x00not json at all!")
    binding = BindingConfig(**{section: (HandConfig if section == "hand" else GestureConfig)(model=str(bad))})
    with pytest.raises(ModelFileError, match=str(bad)):
        build_stages(binding, lazy=True)


def test_a_weights_file_of_another_architecture_fails_the_lazy_start(tmp_path):
    """The shipped hand weights given as the gesture model: refused by their header's architecture."""
    from teleopd.hand.shipped import DEFAULT_WEIGHTS

    binding = BindingConfig(gesture=GestureConfig(model=str(DEFAULT_WEIGHTS)))
    with pytest.raises(ModelFileError, match="architecture"):
        build_stages(binding, lazy=True)


@pytest.mark.parametrize("setting", [{"threshold_mm": 123.0}, {"orient": "forearm"}, {"crop_half_m": 0.2},
                                     {"representation": "binarized"}])
def test_crop_settings_other_than_the_models_fail_the_lazy_start(setting):
    """A hand section that would crop differently from the model's training is refused from the weights' header,
    before READY, naming the setting: the recognition process would otherwise refuse the model after READY."""
    binding = BindingConfig(hand=HandConfig(**setting))
    with pytest.raises(ModelFileError, match=next(iter(setting)).replace("crop_half_m", "crop_k")):
        build_stages(binding, lazy=True)


@pytest.mark.slow
def test_a_daemon_whose_hand_settings_do_not_match_its_model_exits_before_ready(tmp_path):
    """`teleopd run` with such a config: exit status 2 and one error line naming the setting, no traceback."""
    import subprocess

    config = tmp_path / "teleopd.toml"
    config.write_text("[[bindings]]\n[bindings.hand]\nthreshold_mm = 123.0\n")
    run = subprocess.run([sys.executable, "-m", "teleopd", "run", "--config", str(config),
                          "-l", f"tcp/127.0.0.1:{free_port()}"], capture_output=True, text=True, timeout=120)
    out = run.stdout + run.stderr
    assert run.returncode == 2, out
    assert "cannot start" in out and "hand.threshold_mm is 123" in out and "Traceback" not in out, out
    assert "ready:" not in out, out


@pytest.mark.slow
def test_lazy_stages_leave_torch_unimported():
    """Building a binding's stages lazily imports neither torch nor OpenCV (their start-up comes after READY)."""
    import subprocess

    code = ("import sys; from teleopd.config import BindingConfig; from teleopd.stages import build_stages; "
            "build_stages(BindingConfig(), lazy=True); print(sorted(m for m in ('torch', 'cv2', 'scipy.linalg') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


@pytest.mark.slow
def test_the_running_daemon_classifies_without_torch(daemon):
    """A `teleopd run` daemon whose hand model has classified frames has none of torch's libraries mapped, while
    the ONNX runtime it classifies with and Pinocchio are (so the check reads the right process's live maps)."""
    from teleopd.onnxnet import default_runtime

    d = daemon("")
    s = client_session(d.endpoint)
    hands: list[dict] = []
    sub = s.declare_subscriber("teleop/sensor/kinect0/hand",
                               lambda x: hands.append(messages.decode(x.payload.to_bytes())))
    try:
        d.wait_ready(s)
        run_sim("pick_and_place", 0, d.endpoint, timeout=120)  # a rendered person: real hand crops
        classified = [h for h in hands if h["raw"] in ("open", "closed") or h.get("reason") == "uncertain"]
        assert classified, hands[-3:]
        # The daemon and its recognition process (which runs the models by default) together.
        libs = {line.split()[-1] for pid in process_tree(d.proc.pid)
                for line in open(f"/proc/{pid}/maps").read().splitlines() if len(line.split()) >= 6}
    finally:
        sub.undeclare()
        s.close()
        d.stop()
    runtime_lib = "onnxruntime_pybind11_state" if default_runtime() == "onnxruntime" else "cv2"
    assert any(runtime_lib in p for p in libs) and any("libpinocchio" in p for p in libs), sorted(libs)[:20]
    assert not [p for p in libs if "/torch/" in p or "libtorch" in p], sorted(p for p in libs if "torch" in p)
