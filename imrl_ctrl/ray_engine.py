"""``--engine ray``: the one module that imports Ray (see :mod:`imrl_ctrl.engine` for the contract).

Each item is one Ray task asking for ``Resources`` (1 CPU by default), submitted in item order and
consumed with ``ray.wait`` as tasks finish; the result goes to the driver's ``on_result``.
Tasks run with ``max_retries`` (Ray reruns a task whose worker process died) and
``retry_exceptions=False`` (an exception raised by the task itself is final, raised here once as
its own type). Without an address a local Ray runtime of ``engine.workers`` CPUs is started and
shut down at the end; with one, the cluster there is joined (and left running). A runtime this
process already started (``ray.init`` by a test or a notebook) is used as it is and left running.

Testing hook: with ``IMRL_RAY_KILL_ONCE=PATH`` in the driver's environment, the first task to start
while PATH does not exist creates it (writing its worker's pid) and SIGKILLs its own worker process
one second later, mid-task: a real worker death, which Ray must retry.
"""

from __future__ import annotations

import logging
import os
import signal
import socket
import threading
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from typing import Any, TypeVar

import ray
from ray.exceptions import RayError, RayTaskError

from imrl_ctrl.engine import Engine, EngineError, Resources, TaskLostError

T = TypeVar("T")
R = TypeVar("R")
KILL_ONCE_ENV = "IMRL_RAY_KILL_ONCE"
KILL_AFTER_S = 1.0
_INITIALIZED: set[Callable[[], None]] = set()  # the initializers this worker process has run


def _kill_once(marker: str) -> None:
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return
    with os.fdopen(fd, "w") as f:
        f.write(str(os.getpid()))
    timer = threading.Timer(KILL_AFTER_S, os.kill, (os.getpid(), signal.SIGKILL))
    timer.daemon = True
    timer.start()


def _call(fn: Callable[[T], R], initializer: Callable[[], None] | None, item: T, kill_marker: str | None) -> R:
    """One task, in a Ray worker process: the initializer (once per process), then ``fn(item)``."""
    if initializer is not None and initializer not in _INITIALIZED:
        initializer()
        _INITIALIZED.add(initializer)
    if kill_marker is not None:
        _kill_once(kill_marker)
    return fn(item)


_remote_call: Any = ray.remote(_call)


def _probe(address: str) -> None:
    """Fail at once when nothing listens at a HOST:PORT address (ray.init would wait for minutes)."""
    host, sep, port = address.rpartition(":")
    if not sep or not port.isdigit() or "://" in address:
        return  # 'auto' or a ray:// client address: Ray resolves those itself
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as err:
        raise EngineError(
            f"--ray-address {address}: nothing answers there ({err.strerror or err}); start the cluster's head with "
            f"`ray start --head --port {port}` (README: Running on a cluster)"
        ) from None


@contextmanager
def runtime(engine: Engine) -> Iterator[None]:
    """Ray, initialised for ``engine`` for the duration (see the module docstring)."""
    if ray.is_initialized():
        yield
        return
    opts: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING}
    if engine.address is not None:
        _probe(engine.address)
    try:
        if engine.address is not None:
            ray.init(address=engine.address, **opts)
        else:
            ray.init(num_cpus=engine.workers, **opts)
    except (ConnectionError, RuntimeError, ValueError) as err:
        where = f"a Ray cluster at {engine.address}" if engine.address else "a local Ray runtime"
        fix = (
            "start one with `ray start --head` on the head node (README: Running on a cluster)"
            if engine.address
            else "check that Ray can start on this machine (`ray start --head` shows why it cannot)"
        )
        raise EngineError(f"--engine ray: cannot use {where} ({type(err).__name__}: {err}); {fix}") from None
    try:
        yield
    finally:
        ray.shutdown()


def cluster_gpus() -> float:
    """The GPUs of the Ray cluster this process is connected to."""
    return float(ray.cluster_resources().get("GPU", 0.0))


def run_ray_tasks(
    fn: Callable[[T], R],
    items: Sequence[T],
    engine: Engine,
    on_result: Callable[[R], None],
    initializer: Callable[[], None] | None,
    resources: Resources,
    label: Callable[[T], str],
) -> None:
    with runtime(engine):
        gpus = resources.num_gpus if 0 < resources.num_gpus <= cluster_gpus() else 0.0
        remote = _remote_call.options(
            num_cpus=resources.num_cpus, num_gpus=gpus, max_retries=engine.max_retries, retry_exceptions=False
        )
        fn_ref, init_ref = ray.put(fn), ray.put(initializer)
        marker = os.environ.get(KILL_ONCE_ENV) or None
        pending: dict[Any, int] = {remote.remote(fn_ref, init_ref, item, marker): i for i, item in enumerate(items)}
        handed: set[int] = set()
        try:
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    i = pending.pop(ref)
                    result = _get(ref, engine, label(items[i]))
                    if i not in handed:  # each item once, whatever Ray reran
                        handed.add(i)
                        on_result(result)
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise


def _get(ref: Any, engine: Engine, what: str) -> Any:
    """The task's result; its own exception (raised in the task) as itself; a lost task as TaskLostError."""
    try:
        return ray.get(ref)
    except RayTaskError as err:
        cause = err.cause
        if isinstance(cause, BaseException) and not isinstance(cause, RayError):
            raise cause from err
        raise
    except RayError as err:
        raise TaskLostError(
            f"{what}: lost after {engine.max_retries} retries ({type(err).__name__}: {err}); "
            "its workers kept dying (out of memory? a node lost?): see the Ray logs (`ray logs cluster`)"
        ) from None
