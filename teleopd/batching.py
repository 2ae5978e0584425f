"""Batched inference across bindings: stages yield their CNN inputs, one worker runs one forward pass per model.

A stage that can batch has `steps(frame)`, a generator that yields `Infer(batch, item)` where it needs a
model's output, and receives that output back. `drive` runs one such generator alone (batch of one: the
inline path and the tests). `RecognitionWorker` is the daemon's recognition thread: it takes every
binding's waiting frame at once, advances their generators in lockstep and, at each step, calls each
model's `batch` once with the items of every binding that asked for it. A model whose batch fails fails
each of those frames (the error is raised inside each generator, so each binding counts its own loss).
"""

from __future__ import annotations

import threading
from concurrent.futures import Executor, Future
from dataclasses import dataclass
from types import GeneratorType
from typing import Any, Callable, Generator

__all__ = ["Infer", "RecognitionWorker", "drive", "run_lockstep"]


@dataclass(frozen=True)
class Infer:
    """A request for one model output: `batch` maps a list of inputs to the list of their outputs."""

    batch: Callable[[list[Any]], list[Any]]  # the same object for every binding sharing the model
    item: Any


Steps = Generator[Infer, Any, Any]


def drive(steps: Steps) -> Any:
    """Run one generator of Infer requests to its end, each request as a batch of one; its return value."""
    try:
        request = next(steps)
        while True:
            try:
                (output,) = request.batch([request.item])
            except Exception as e:
                request = steps.throw(e)
            else:
                request = steps.send(output)
    except StopIteration as stop:
        return stop.value


def run_lockstep(jobs: list[Steps]) -> list[tuple[Any, BaseException | None]]:
    """Run generators together, batching the requests of each step by model; (return value, error) per job."""
    results: list[tuple[Any, BaseException | None]] = [(None, None)] * len(jobs)
    # (job index, value to send, error to throw): every generator starts with a send of None.
    resume: list[tuple[int, Any, BaseException | None]] = [(i, None, None) for i in range(len(jobs))]
    while resume:
        asked: dict[Callable, list[tuple[int, Any]]] = {}
        for i, value, error in resume:
            try:
                request = jobs[i].throw(error) if error is not None else jobs[i].send(value)
            except StopIteration as stop:
                results[i] = (stop.value, None)
                continue
            except Exception as e:
                results[i] = (None, e)
                continue
            asked.setdefault(request.batch, []).append((i, request.item))
        resume = []
        for batch, items in asked.items():
            try:
                outputs = batch([item for _, item in items])
                if len(outputs) != len(items):
                    raise RuntimeError(f"batch returned {len(outputs)} outputs for {len(items)} inputs")
            except Exception as e:
                resume += [(i, None, e) for i, _ in items]
            else:
                resume += [(i, out, None) for (i, _), out in zip(items, outputs)]
    return results


class RecognitionWorker(Executor):
    """One thread for every binding's recognition: what is waiting when it is free runs as one batch.

    `submit(fn, *args)`: fn runs in the worker; when it returns a generator (a pipeline's `steps`), that
    generator runs in lockstep with the others taken at the same time, and the future gets its return value.
    """

    def __init__(self, name: str = "recognition"):
        self._queue: list[tuple[Future, Callable, tuple]] = []
        self._wake = threading.Condition()
        self._closed = False
        self.batches = 0  # lockstep runs so far
        self.jobs = 0  # frames run so far (jobs / batches: the mean batch size)
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, fn: Callable, /, *args, **kwargs) -> Future:
        future: Future = Future()
        with self._wake:
            if self._closed:
                raise RuntimeError("recognition worker is shut down")
            self._queue.append((future, fn, args))
            self._wake.notify()
        return future

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        with self._wake:
            self._closed = True
            if cancel_futures:
                for future, _, _ in self._queue:
                    future.cancel()
                self._queue = []
            self._wake.notify()
        if wait and self._thread is not threading.current_thread():
            self._thread.join()

    def _run(self) -> None:
        while True:
            with self._wake:
                while not self._queue and not self._closed:
                    self._wake.wait()
                if not self._queue:
                    return
                taken, self._queue = self._queue, []
            self._run_batch(taken)

    def _run_batch(self, taken: list[tuple[Future, Callable, tuple]]) -> None:
        futures, jobs = [], []
        for future, fn, args in taken:
            if not future.set_running_or_notify_cancel():
                continue
            try:
                out = fn(*args)
            except BaseException as e:
                future.set_exception(e)
                continue
            if isinstance(out, GeneratorType):
                futures.append(future)
                jobs.append(out)
            else:
                future.set_result(out)
        self.batches += 1
        self.jobs += len(taken)
        for future, (value, error) in zip(futures, run_lockstep(jobs)):
            if error is None:
                future.set_result(value)
            else:
                future.set_exception(error)
