"""The task runner of the evaluation, the sweep and the distillation: :func:`run_tasks` maps a picklable
function over items in a local process pool or as Ray tasks (a local instance or a cluster,
:func:`ray_session`), with failures reported per item (:class:`TaskFailure`) instead of raised."""

from __future__ import annotations

import os
import re
import socket
import traceback
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from contextlib import ExitStack, contextmanager
from dataclasses import dataclass
from typing import Any

from training.cli import CLIError

# Backends: this process, a local process pool, or Ray tasks (training.sweep uses them too)
# --------------------------------------------------------------------------------------------------
BACKENDS = ("local", "ray")
#: Ray re-runs a task this many times when its worker process or node dies. A task that raises is not
#: re-run: with its fixed seeds it would raise again.
RAY_MAX_RETRIES = 3
RAY_INSTALL = 'pip install -e ".[ray]"'


@dataclass(frozen=True)
class TaskFailure:
    """A task that returned nothing: its index in the task list, the reason in one line, the full text."""

    index: int
    error: str
    detail: str = ""


def import_ray() -> Any:
    """``ray``, imported only when the Ray backend is asked for; else a :class:`CLIError` saying how to get
    it."""
    try:
        import ray
    except ImportError:
        raise CLIError(f"--backend ray needs Ray, which is not installed here: {RAY_INSTALL}") from None
    return ray


def _host_port(address: str) -> tuple[str, int] | None:
    """(host, port) of a Ray address (``ray://`` client addresses too), or None when it names no port."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not port.isdigit():
        return None
    return host.strip("[]") or "127.0.0.1", int(port)


def check_ray_address(address: str, timeout: float = 5.0) -> None:
    """A :class:`CLIError` unless something listens at ``address`` (``ray.init`` retries a dead address for
    minutes before it gives up)."""
    host_port = _host_port(address)
    if host_port is None:
        return
    try:
        with socket.create_connection(host_port, timeout=timeout):
            pass
    except OSError as exc:
        raise CLIError(
            f"--address {address}: no Ray cluster reachable there ({exc.strerror or exc}); start one with "
            "`ray start --head` and pass its address (or --address auto on one of its nodes), or leave "
            "--address out to start a local Ray instance"
        ) from None


#: On Linux Ray swaps a 127.0.0.1 node address for the machine's network address, and its servers listen
#: on every interface; in its single-machine mode (its default on macOS and Windows) they listen on 127.0.0.1.
RAY_SINGLE_MACHINE_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


@contextmanager
def _loopback_only() -> Iterator[None]:
    """Ray's single-machine mode while a local instance starts and runs (its processes inherit it), so no
    other machine can reach it; restored afterwards. A Ray without that switch runs in its default mode."""
    try:
        from ray._private import ray_constants
    except ImportError:  # pragma: no cover - a Ray that moved its constants
        yield
        return
    old_env, old_flag = os.environ.get(RAY_SINGLE_MACHINE_ENV), ray_constants.ENABLE_RAY_CLUSTER
    os.environ[RAY_SINGLE_MACHINE_ENV] = "0"
    ray_constants.ENABLE_RAY_CLUSTER = False
    try:
        yield
    finally:
        ray_constants.ENABLE_RAY_CLUSTER = old_flag
        if old_env is None:
            os.environ.pop(RAY_SINGLE_MACHINE_ENV, None)
        else:
            os.environ[RAY_SINGLE_MACHINE_ENV] = old_env


@contextmanager
def ray_session(address: str | None = None, num_cpus: int | None = None) -> Iterator[Any]:
    """Ray, connected for the ``with`` block: to the cluster at ``address`` (``auto``: the cluster this node
    joined with ``ray start``, or ``RAY_ADDRESS``) or, with no address, to a new local instance of
    ``num_cpus`` CPUs (default: all) on 127.0.0.1 only, without the dashboard, shut down afterwards. A
    process already connected (a test fixture, a notebook) keeps its connection, open."""
    ray = import_ray()
    if ray.is_initialized():
        yield ray
        return
    with ExitStack() as stack:
        if address in (None, "local"):
            stack.enter_context(_loopback_only())
            kwargs: dict[str, Any] = dict(
                address="local", num_cpus=num_cpus, include_dashboard=False, _node_ip_address="127.0.0.1"
            )
        else:
            check_ray_address(address)
            kwargs = dict(address=address)
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError) as exc:
            where = f"--address {address}: cannot connect to Ray" if address else "cannot start Ray locally"
            raise CLIError(f"{where} ({exc})") from None
        try:
            yield ray
        finally:
            ray.shutdown()


def _describe(exc: BaseException) -> tuple[str, str]:
    """(one line, full text) of a task's exception; Ray's RayTaskError carries the worker's as ``cause``."""
    cause = getattr(exc, "cause", None)
    head = cause if isinstance(cause, BaseException) else exc
    first = (str(head).strip().splitlines() or [""])[0]
    if type(exc).__module__.startswith("ray."):  # Ray's text holds the worker's traceback (in colour)
        detail = re.sub(r"\x1b\[[0-9;]*m", "", str(exc))
    else:
        detail = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
    return f"{type(head).__name__}: {first}", detail


def _call(initializer: Callable[[], None] | None, fn: Callable[[Any], Any], item: Any) -> Any:
    if initializer is not None:
        initializer()
    return fn(item)


def run_tasks(
    fn: Callable[[Any], Any],
    items: Sequence[Any],
    workers: int | None = 1,
    backend: str = "local",
    order: Sequence[int] | None = None,
    progress: bool = True,
    desc: str = "tasks",
    unit: str = "task",
    initializer: Callable[[], None] | None = None,
    max_retries: int = RAY_MAX_RETRIES,
    num_cpus: float = 1,
) -> tuple[list[Any], list[TaskFailure]]:
    """``fn(item)`` for every item, started in ``order`` (default: as given); returns the results in item
    order (None where it failed) and the failures, each with its reason: a failure never stops the others.

    ``local``: in this process when ``workers == 1`` or there is one item, else in a pool of ``workers``
    spawned processes (each runs ``initializer`` first). ``ray``: one Ray task of ``num_cpus`` CPUs per item
    (``initializer`` first), re-run up to ``max_retries`` times when its worker dies, at most ``workers`` in
    flight (None: as many as the cluster's CPUs take); needs a connection (:func:`ray_session`).
    ``fn`` and the items must be importable / picklable; a tqdm bar counts the finished ones.
    """
    from tqdm import tqdm

    if backend not in BACKENDS:
        raise ValueError(f"unknown backend {backend!r}; valid: {', '.join(BACKENDS)}")
    order = list(range(len(items))) if order is None else list(order)
    results: list[Any] = [None] * len(items)
    failures: list[TaskFailure] = []
    bar = tqdm(total=len(items), desc=desc, unit=unit, disable=not progress)

    def finish(i: int, get: Callable[[], Any]) -> None:
        try:
            results[i] = get()
        except Exception as exc:  # noqa: BLE001 - reported with the task, the others go on
            failures.append(TaskFailure(i, *_describe(exc)))
        bar.update()

    try:
        if backend == "ray":
            ray = import_ray()
            remote = ray.remote(num_cpus=num_cpus, max_retries=max_retries)(_call)
            remote = remote.options(name=getattr(fn, "__name__", "task"))
            queue, pending = list(order), {}
            while queue or pending:
                while queue and (workers is None or len(pending) < workers):
                    i = queue.pop(0)
                    pending[remote.remote(initializer, fn, items[i])] = i
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    finish(pending.pop(ref), lambda ref=ref: ray.get(ref))
        elif workers == 1 or len(items) <= 1:
            if initializer is not None:
                initializer()
            for i in order:
                finish(i, lambda i=i: fn(items[i]))
        else:
            import multiprocessing as mp

            ctx = mp.get_context("spawn")  # a fresh interpreter: no forked torch/OpenMP state
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=initializer) as pool:
                futures = {pool.submit(fn, items[i]): i for i in order}
                for fut in as_completed(futures):
                    finish(futures[fut], fut.result)
    finally:
        bar.close()
    return results, sorted(failures, key=lambda f: f.index)


# --------------------------------------------------------------------------------------------------
