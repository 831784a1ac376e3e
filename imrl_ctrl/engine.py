"""Where independent tasks run: ``--engine local`` (this process, or a spawn-context process pool)
or ``--engine ray`` (one Ray task per item, on a local Ray runtime or an existing cluster).

``run_tasks(fn, items, engine, on_result)`` runs ``fn(item)`` for every item and hands each result
to ``on_result`` in this (the driver) process as soon as it finishes, in finishing order, each item
at most once: the caller's store (episodes.jsonl, an HDF5 writer) is written by the driver alone.
What a task computes does not depend on the engine; only the order results arrive in does.

Failures: an exception raised by ``fn`` (a bad config, a bug) is deterministic. It is not retried;
the other tasks are stopped and it propagates, as the same exception type, from ``run_tasks``.
On Ray a worker process that dies mid-task (killed, out of memory, a lost node) is a system
failure: Ray reruns the task up to ``max_retries`` times on another worker; its one result is
handed on once. Ray is imported (by :mod:`imrl_ctrl.ray_engine`) only when ``--engine ray`` runs.
"""

from __future__ import annotations

import argparse
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Generic, Literal, TypeVar

from imrl_ctrl.config import ConfigError

EngineKind = Literal["local", "ray"]
ENGINES: tuple[EngineKind, ...] = ("local", "ray")
T = TypeVar("T")
R = TypeVar("R")


class EngineError(ConfigError):
    """The engine cannot run as asked (no Ray, no cluster at the address); exit code 2."""


class TaskLostError(RuntimeError):
    """A task whose worker died more often than Ray's ``max_retries`` allows."""


@dataclass(frozen=True)
class Engine:
    """How tasks run. ``workers``: local processes (1: this process), or the CPUs of the local Ray
    runtime that ``ray`` starts when no ``address`` is given (an existing cluster has its own).
    ``max_retries``: Ray's reruns of a task whose worker died (application errors never rerun)."""

    kind: EngineKind = "local"
    workers: int = 1
    address: str | None = None
    max_retries: int = 3

    def __post_init__(self) -> None:
        if self.kind not in ENGINES:
            raise EngineError(f"--engine {self.kind}: unknown engine; valid: {', '.join(ENGINES)}")
        if self.workers < 1:
            raise EngineError(f"--workers {self.workers}: must be at least 1")
        if self.address is not None and self.kind != "ray":
            raise EngineError(f"--ray-address {self.address}: needs --engine ray")
        if self.max_retries < 0:
            raise EngineError(f"max_retries {self.max_retries}: must be at least 0")

    def describe(self) -> str:
        if self.kind == "local":
            return f"local, {self.workers} worker{'' if self.workers == 1 else 's'}"
        return f"ray, cluster at {self.address}" if self.address else f"ray, a local runtime of {self.workers} CPUs"


@dataclass(frozen=True)
class Resources:
    """What one task asks of a Ray node (the local engine runs one task per worker process)."""

    num_cpus: float = 1.0
    num_gpus: float = 0.0


_IN_WORKER = False


def init_worker() -> None:
    """Every worker process's set-up (local pool and Ray): Ctrl-C is the driver's to handle (it
    stops the workers), and torch, when loaded, runs one thread (the workers share the cores)."""
    global _IN_WORKER
    _IN_WORKER = True
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if "torch" in sys.modules:
        sys.modules["torch"].set_num_threads(1)


def in_worker() -> bool:
    """Whether this process is a worker that ``init_worker`` set up."""
    return _IN_WORKER


def add_engine_args(p: argparse.ArgumentParser, workers_of: str | None = None) -> None:
    """``--engine local|ray`` and ``--ray-address ADDR`` (the same on every command), and with
    ``workers_of`` (what runs at once, e.g. "demos") ``--workers N`` for :func:`engine_from_args`."""
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default="local",
        help="local: this machine's processes; ray: one Ray task per item (a local Ray runtime, or --ray-address)",
    )
    p.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="an existing Ray cluster (e.g. HEAD_IP:6379 or 'auto'); needs --engine ray",
    )
    if workers_of is not None:
        p.add_argument(
            "--workers",
            type=int,
            metavar="N",
            help=f"{workers_of} at once: local processes (default 1: this process), or the CPUs of the local Ray "
            "runtime (default: this machine's cores)",
        )


def engine_from_args(args: argparse.Namespace, workers: int | None) -> Engine:
    """The engine the command line asks for; ``workers`` None: this machine's cores (for Ray)."""
    kind: EngineKind = args.engine
    n = workers if workers is not None else (1 if kind == "local" else os.cpu_count() or 1)
    return Engine(kind, n, args.ray_address)


@contextmanager
def session(engine: Engine) -> Iterator[None]:
    """One runtime for several ``run_tasks`` calls (Ray: started once, not once per call)."""
    if engine.kind != "ray":
        yield
        return
    from imrl_ctrl.ray_engine import runtime

    with runtime(engine):
        yield


def run_tasks(
    fn: Callable[[T], R],
    items: Sequence[T],
    engine: Engine,
    on_result: Callable[[R], None],
    *,
    initializer: Callable[[], None] | None = None,
    resources: Resources | None = None,
    label: Callable[[T], str] = str,
) -> None:
    """Run ``fn`` on every item and hand each result to ``on_result`` as it finishes (see the
    module docstring). ``fn`` and ``initializer`` (run once in each worker process) must be
    module-level functions (or partials of them) so that workers can import them; ``label`` names
    an item in errors. On any exception (Ctrl-C and SIGTERM included) the workers are stopped and
    the exception propagates; results already handed on stay handed on."""
    if not items:  # nothing to run: no pool, no Ray runtime
        return
    if engine.kind == "ray":
        from imrl_ctrl.ray_engine import run_ray_tasks

        run_ray_tasks(fn, items, engine, on_result, initializer, resources or Resources(), label)
        return
    if engine.workers <= 1 or len(items) <= 1:
        for item in items:
            on_result(fn(item))
        return
    _run_pool(fn, items, engine.workers, on_result, initializer)


def _run_pool(
    fn: Callable[[T], R],
    items: Sequence[T],
    workers: int,
    on_result: Callable[[R], None],
    initializer: Callable[[], None] | None,
) -> None:
    ctx = multiprocessing.get_context("spawn")  # torch and EGL do not survive fork well
    pool = ProcessPoolExecutor(max_workers=min(workers, len(items)), mp_context=ctx, initializer=initializer)
    # SIGTERM (kill, timeout, a scheduler) ends the driver as an exception does, so that the workers
    # are stopped too: by default it ended the driver alone and left them running (1 GB each)
    restore = _sigterm_raises()
    try:
        pending: set[Future[R]] = {pool.submit(fn, item) for item in items}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for fut in done:
                on_result(fut.result())
    except BaseException:
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            p.terminate()
        for p in procs:
            p.join(timeout=10)
        raise
    finally:
        restore()
    pool.shutdown()


def _sigterm_raises() -> Callable[[], None]:
    """Make SIGTERM raise SystemExit(143) in this process (the main thread only: signals are
    handled there); returns what puts the previous handler back."""
    if threading.current_thread() is not threading.main_thread():
        return lambda: None

    def stop(signum: int, _frame: object) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, stop)

    def restore() -> None:
        signal.signal(signal.SIGTERM, previous)

    return restore


class OrderedSink(Generic[R]):
    """Hands results on in item order (0, 1, 2, ...) however they finish: a result that finishes
    early waits until those before it are written, so a file written through it is the same
    whatever the engine. ``index`` gives a result's item index."""

    def __init__(self, write: Callable[[R], None], index: Callable[[R], int]) -> None:
        self._write = write
        self._index = index
        self._waiting: dict[int, R] = {}
        self.next = 0

    def __call__(self, result: R) -> None:
        self._waiting[self._index(result)] = result
        while self.next in self._waiting:
            self._write(self._waiting.pop(self.next))
            self.next += 1

    @property
    def waiting(self) -> int:
        """Results finished but not yet written (an earlier one still runs)."""
        return len(self._waiting)
