"""Pipeline stages of one binding: user → arm → hand → gesture → gripper.

The arm runs first so its JointCommand goes out before the CNNs run (each stage's messages are
published as soon as it is done): the command path (user, arm) costs mapping + IK + limits only. The
recognition stages after it run in the daemon's recognition worker thread (`recognition_thread`),
so a frame's CNNs never delay the next frame's command. What the arm takes from recognition comes
from earlier frames: a gesture's action shows in the JointCommands made after its GestureEvent, and
the GripperCommand follows its own frame's hand state, with that frame's JointCommand seq and source.
The GripperCommand goes out last: once it is out, the whole frame is done (a lockstep replay waits for
it, so the next frame's JointCommand deterministically shows the previous frame's gesture action).
"""

from __future__ import annotations

from ..config import BindingConfig
from ..pipeline import Stage

__all__ = ["build_stages"]


def build_stages(binding: BindingConfig, lazy: bool = False) -> list[Stage]:
    """The stages of one binding; models and the URDF load here, so a bad one fails at start.

    lazy: the hand and gesture stages are stand-ins (stages.loading) whose weights' headers are checked
    now; `build_recognition` builds the real ones later.
    """
    from .arm import ArmStage, GripperStage
    from .user import UserStage

    arm = ArmStage(binding)
    if lazy:
        from .loading import LoadingGesture, LoadingHand, check_headers

        check_headers(binding)
        recognition: dict[str, Stage] = {"hand": LoadingHand(binding), "gesture": LoadingGesture()}
    else:
        recognition = build_recognition(binding, arm)
    stages: list[Stage] = [UserStage(binding.hand.side, binding.mapping.min_joint_confidence), arm]
    if binding.hand.enabled:
        stages.append(recognition["hand"])
    if binding.gesture.enabled:
        stages.append(recognition["gesture"])
    stages.append(GripperStage(arm))
    return stages


def build_recognition(binding: BindingConfig, arm: Stage) -> dict[str, Stage]:
    """The binding's enabled hand and gesture stages, by name (this loads their ONNX graphs, teleopd.onnxnet)."""
    from .gesture import GestureStage
    from .hand import HandStage

    stages: dict[str, Stage] = {}
    if binding.hand.enabled:
        stages["hand"] = HandStage(binding)
    if binding.gesture.enabled:
        stages["gesture"] = GestureStage(binding, arm)
    return stages
