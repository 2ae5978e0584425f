"""teleopd.batching: lockstep generators, one batch call per model and step, errors kept to their own frames."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from teleopd.batching import Infer, RecognitionWorker, drive, run_lockstep


class Doubler:
    """A 'model' that records the batch sizes it was called with."""

    def __init__(self, fail_on=None):
        self.calls: list[list] = []
        self.fail_on = fail_on

    def __call__(self, items: list) -> list:
        self.calls.append(list(items))
        if self.fail_on is not None and self.fail_on in items:
            raise ValueError("bad batch")
        return [2 * x for x in items]


def job(model, start: int, steps: int = 2):
    total = start
    for _ in range(steps):
        total = yield Infer(model, total)
    return total


def test_drive_runs_each_request_as_a_batch_of_one():
    """drive() answers every request with the model's output for it alone."""
    model = Doubler()
    assert drive(job(model, 3)) == 12
    assert model.calls == [[3], [6]]


def test_lockstep_batches_every_job_of_a_step_in_one_call_with_the_same_results():
    """Jobs run together ask the model once per step with all their inputs, and get what drive() gives each alone."""
    model = Doubler()
    results = run_lockstep([job(model, k) for k in (1, 2, 3)])
    assert results == [(drive(job(Doubler(), k)), None) for k in (1, 2, 3)]
    assert model.calls == [[1, 2, 3], [2, 4, 6]]


def test_models_are_batched_separately():
    """Requests to two models go to each model's batch, not mixed."""
    a, b = Doubler(), Doubler()
    results = run_lockstep([job(a, 1, 1), job(b, 10, 1), job(a, 2, 1)])
    assert [r for r, _ in results] == [2, 20, 4]
    assert a.calls == [[1, 2]] and b.calls == [[10]]


def test_a_failing_job_loses_only_its_own_result():
    """A job that raises gets its error; the others finish."""
    model = Doubler()

    def broken():
        yield Infer(model, 5)
        raise KeyError("stage bug")

    results = run_lockstep([job(model, 1), broken(), job(model, 2)])
    assert results[0] == (4, None) and results[2] == (8, None)
    assert isinstance(results[1][1], KeyError)


def test_a_failing_batch_is_raised_in_each_of_its_jobs():
    """An exception of the model call reaches every job of that batch inside its generator (which may handle it)."""
    model = Doubler(fail_on=2)

    def tolerant():
        try:
            yield Infer(model, 1)
        except ValueError:
            return "handled"

    results = run_lockstep([tolerant(), job(model, 2, 1)])
    assert results[0] == ("handled", None)
    assert isinstance(results[1][1], ValueError)


def test_worker_runs_what_waits_while_it_is_busy_as_one_batch():
    """Frames submitted while the worker is busy run together: one model call for all of them."""
    worker = RecognitionWorker()
    started, gate = threading.Event(), threading.Event()
    model = Doubler()

    def busy() -> bool:
        started.set()
        return gate.wait(30)

    try:
        blocker = worker.submit(busy)
        assert started.wait(30)
        futures = [worker.submit(job, model, k, 1) for k in (1, 2, 3)]
        gate.set()
        assert blocker.result(30) is True
        assert [f.result(30) for f in futures] == [2, 4, 6]
        assert model.calls == [[1, 2, 3]]
        assert worker.jobs == 4 and worker.batches == 2
    finally:
        worker.shutdown()


def test_worker_shutdown_refuses_new_work():
    """After shutdown a submit raises instead of queueing a frame nobody runs."""
    worker = RecognitionWorker()
    worker.shutdown()
    with pytest.raises(RuntimeError):
        worker.submit(print)


def test_batched_hand_inference_equals_per_binding_inference():
    """The hand CNN on several crops in one pass gives each crop's p_closed as classified alone (one crop: exactly)."""
    from teleopd.stages.hand import load_classifier

    classifier = load_classifier("")
    rng = np.random.default_rng(0)
    crops = [(rng.random((50, 50)) > t).astype(np.float32) for t in (0.3, 0.5, 0.7, 0.9)]
    alone = [classifier.predict(c) for c in crops]
    assert classifier.predict_many(crops[:1]) == alone[:1]
    assert np.allclose(classifier.predict_many(crops), alone, rtol=0, atol=1e-5)


def test_batched_gesture_inference_equals_per_binding_inference():
    """The MCCNN on several recognizers' windows in one pass gives each window's class probabilities as alone."""
    from teleopd.gesture.recognizer import GestureRecognizer, batch_classifier
    from teleopd.stages.gesture import load_model

    model = load_model("")
    rng = np.random.default_rng(1)
    windows = [rng.integers(0, 256, (model.size, model.size), dtype=np.uint8) for _ in range(3)]
    alone = []
    for w in windows:
        r = GestureRecognizer(model)
        r.imager.image = lambda w=w: w  # the window this recognizer would classify
        alone.append(r.classify())
    batched = batch_classifier(model)(windows)
    assert np.array_equal(batch_classifier(model)(windows[:1])[0], alone[0])
    assert np.allclose(np.stack(batched), np.stack(alone), rtol=0, atol=1e-5)


def test_hand_stages_of_several_bindings_in_lockstep_publish_what_each_publishes_alone():
    """Two bindings' hand stages run in lockstep (one batched CNN pass per step) publish the HandStates each
    publishes when run on its own."""
    import dataclasses

    from teleopd.config import BindingConfig
    from teleopd.pipeline import Frame
    from teleopd.sim.stick import INTRINSICS, STANDING
    from teleopd.stages.hand import HandStage

    def frame(seq: int, wall_mm: int) -> Frame:
        depth = np.full((480, 640), wall_mm, dtype=np.uint16)
        depth[175:195, 228:240] = wall_mm - 150  # a blob at the right hand's pixel
        joints = {k: np.asarray(v, dtype=float) for k, v in STANDING.items()}
        return Frame("kinect0", seq, 0, 0, 0.0, {1: joints}, depth, INTRINSICS, body_id=1)

    frames = [frame(1, 3000), frame(1, 2500)]
    alone = []
    for f in frames:
        stage = HandStage(BindingConfig())
        g = dataclasses.replace(f, outputs=[], results={})
        stage.run(g)
        alone.append(g.outputs)
    stages = [HandStage(BindingConfig()) for _ in frames]
    copies = [dataclasses.replace(f, outputs=[], results={}) for f in frames]
    results = run_lockstep([s.steps(f) for s, f in zip(stages, copies)])
    assert all(error is None for _, error in results)
    # each crop went through the CNN (a calibrated probability only comes with a classified crop)
    assert all("p_closed_calibrated" in m for f in copies for n, m in f.outputs if n == "hand")
    for got, want in zip(copies, alone):
        (g,), (w,) = [m for n, m in got.outputs if n == "hand"], [m for n, m in want if n == "hand"]
        same = {k: v for k, v in g.items() if "p_closed" not in k}
        assert same == {k: v for k, v in w.items() if "p_closed" not in k}
        assert abs(g["p_closed"] - w["p_closed"]) < 1e-5
