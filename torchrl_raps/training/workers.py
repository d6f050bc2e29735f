"""Batched RAPS envs and multi-process collectors whose failed workers report their traceback.

TorchRL 0.14.1 runs each ``ParallelEnv`` (and ``MultiSyncCollector``/``MultiAsyncCollector``)
worker in its own process. When one dies (an exception in its env's ``step``, ``os._exit``, a
SIGKILL, a crash in MuJoCo) the main process learns only that it is gone: ``"Cannot proceed,
worker 1 dead."`` or ``"At least one process failed: worker 1 (exit code 1)"``, sometimes masked
by ``ValueError: Cannot close a process while it is still running`` (its ``close()`` races the
``terminate()`` it has just sent), and the worker's own traceback is only on the worker's stderr.

Here each worker's env factory is wrapped (:class:`ReportingEnvFn`): an exception raised while the
worker builds, resets, seeds or steps its env is written, traceback and all, to a file the main
process reads. The main-process side (:class:`CheckedParallelEnv`,
:class:`ReportingMultiSyncCollector`, :class:`ReportingMultiAsyncCollector`) catches whatever
TorchRL raises, stops every worker (terminate, then kill, within a few seconds) and raises
:class:`WorkerFailedError`: which worker, its exit code, and its traceback (or, when it left none,
how it died), chained to TorchRL's own error.

:func:`make_batched_env` builds a ``CheckedParallelEnv`` (or ``SerialEnv``) of RAPS envs from an
:class:`~torchrl_raps.envs.EnvFactory`, with a :class:`~torchrl_raps.transforms.HybridActionCheck`
on the outside that checks every env's action before any env steps.
"""

from __future__ import annotations

import functools
import os
import pickle
import re
import shutil
import signal
import tempfile
import time
import traceback
import weakref
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from torchrl.collectors import MultiAsyncCollector, MultiSyncCollector
from torchrl.envs import EnvBase, EnvCreator, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.batched_envs import _is_unpicklable_lambda

from torchrl_raps.contract import positive_int
from torchrl_raps.envs import EnvFactory, make_library
from torchrl_raps.primitives import PrimitiveLibrary
from torchrl_raps.transforms import HybridActionCheck

__all__ = [
    "CheckedParallelEnv",
    "ReportingEnvFn",
    "ReportingMultiAsyncCollector",
    "ReportingMultiSyncCollector",
    "WorkerFailedError",
    "make_batched_env",
]

#: Methods of a worker's env whose exceptions are reported to the main process.
_REPORTED_METHODS = ("reset", "step", "step_and_maybe_reset", "set_seed", "rollout")
#: Seconds a terminated worker gets to exit before it is killed.
_TERMINATE_GRACE_S = 2.0


class WorkerFailedError(RuntimeError):
    """A batched env's or collector's worker process failed; raised in the main process.

    Attributes:
        worker: the worker's index (``None`` when it could not be told).
        pid: its process id.
        exitcode: its exit code (negative: killed by that signal), when known.
        worker_traceback: the traceback it wrote, or ``None`` when it died without one.
        worker_exception: the worker's exception itself when it could be pickled, else ``None``.
    """

    def __init__(
        self,
        message: str,
        *,
        worker: int | None,
        pid: int | None,
        exitcode: int | None,
        worker_traceback: str | None,
        worker_exception: BaseException | None,
    ) -> None:
        super().__init__(message)
        self.worker = worker
        self.pid = pid
        self.exitcode = exitcode
        self.worker_traceback = worker_traceback
        self.worker_exception = worker_exception


@dataclass(frozen=True, eq=False)
class ReportingEnvFn:
    """A picklable env factory that reports the env's exceptions to a folder the main process reads.

    Called in a worker process, it builds ``make()`` and wraps the env's ``reset``, ``step``,
    ``step_and_maybe_reset``, ``set_seed`` and ``rollout``: an exception raised there (or while
    building) is written to ``<report_dir>/<pid>.txt`` (and pickled beside it when it can be),
    then raised as before. Compared by identity: ``[fn] * n`` of one wrapper stays a single task.
    """

    make: Callable[[], EnvBase]
    report_dir: str

    def __call__(self, *args: Any, **kwargs: Any) -> EnvBase:
        try:
            env = self.make(*args, **kwargs)
        except BaseException as err:
            _report(self.report_dir, "building the env", err)
            raise
        for name in _REPORTED_METHODS:
            method = getattr(env, name, None)
            if method is not None:
                # an instance attribute, set past EnvBase.__setattr__, is found first
                # (before the class's method)
                object.__setattr__(env, name, _reporting(method, self.report_dir, name))
        return env


def _reporting(method: Callable, report_dir: str, name: str) -> Callable:
    @functools.wraps(method)
    def wrapped(*args, **kwargs):
        try:
            return method(*args, **kwargs)
        except BaseException as err:
            _report(report_dir, f"env.{name}()", err)
            raise

    return wrapped


def _report(report_dir: str, what: str, err: BaseException) -> None:
    """Write ``err``'s traceback for the main process (the first report of a process wins)."""
    path = os.path.join(report_dir, f"{os.getpid()}.txt")
    if os.path.exists(path) or not os.path.isdir(report_dir):
        return
    text = f"while {what}:\n" + "".join(traceback.format_exception(err))
    try:
        tmp = f"{path}.tmp"
        with open(tmp, "w") as file:
            file.write(text)
        os.replace(tmp, path)  # the main process never reads a half-written report
        try:
            payload = pickle.dumps(err)
        except (pickle.PicklingError, TypeError, AttributeError, RecursionError):
            return  # the text report is enough
        with open(f"{tmp}.pkl", "wb") as file:
            file.write(payload)
        os.replace(f"{tmp}.pkl", f"{path[:-4]}.pkl")
    except OSError:
        pass


def _pid(process) -> int | None:
    try:
        return process.pid
    except ValueError:  # a closed multiprocessing.Process
        return None


def _exitcode(process) -> int | None:
    try:
        return process.exitcode
    except ValueError:  # a closed multiprocessing.Process
        return None


_EXIT_WAIT_S = 5.0  # how long a failed worker gets to exit after writing its report


def _settled_exitcode(process, wait_s: float) -> int | None:
    """The exit code of a worker that failed, once it has exited.

    A worker writes its report, then exits; on a loaded machine the report can be read before the
    process is gone, and its exit code would be unknown (``None``) for a moment.
    """
    try:
        process.join(wait_s)
    except (AttributeError, AssertionError, ValueError):  # not joinable from here, or closed
        pass
    return _exitcode(process)


def _alive(process) -> bool:
    try:
        return process.is_alive()
    except (ValueError, AssertionError):
        return False


def _how(exitcode: int | None) -> str:
    if exitcode is None:
        return "exit code unknown"
    if exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"killed by signal {-exitcode}"
    return f"exit code {exitcode}"


def _worker_failure(
    owner: str,
    report_dir: str,
    pids: Sequence[int | None],
    processes: Sequence,
    during: str,
    cause: BaseException | None = None,
    wait_s: float = 1.0,
) -> WorkerFailedError | None:
    """The error to raise for the first worker that failed (``None``: all alive and quiet)."""
    deadline = time.monotonic() + wait_s
    while True:
        reported = [
            i
            for i, pid in enumerate(pids)
            if pid is not None and os.path.exists(os.path.join(report_dir, f"{pid}.txt"))
        ]
        dead = [i for i, p in enumerate(processes) if not _alive(p)]
        # a dead worker that wrote nothing yet may still be flushing its report: wait a moment
        if reported or not dead or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    if not reported and not dead:
        return None
    # TorchRL terminates the other workers before it raises: the one it names died first
    named = _named_worker(cause)
    if reported:
        i = reported[0]
    elif named is not None and named in dead:
        i = named
    else:
        first = [j for j in dead if _exitcode(processes[j]) not in (None, -signal.SIGTERM)]
        i = (first or dead)[0]
    pid = pids[i]
    exitcode = _settled_exitcode(processes[i], _EXIT_WAIT_S) if i < len(processes) else None
    text = exception = None
    if i in reported:
        with open(os.path.join(report_dir, f"{pid}.txt")) as file:
            text = file.read()
        try:
            with open(os.path.join(report_dir, f"{pid}.pkl"), "rb") as file:
                exception = pickle.load(file)
        except (OSError, EOFError, pickle.UnpicklingError, AttributeError, ImportError, TypeError):
            exception = None  # not picklable in the worker, or not importable here
        message = (
            f"{owner} worker {i} (pid {pid}) failed during {during} ({_how(exitcode)}); its "
            f"traceback:\n{text}"
        )
    else:
        message = (
            f"{owner} worker {i} (pid {pid}) died during {during} ({_how(exitcode)}) and left no "
            "Python traceback: it was killed (SIGKILL, the out-of-memory killer), called "
            "os._exit, or crashed in native code (MuJoCo, a renderer). Its stderr may say more."
        )
    return WorkerFailedError(
        message,
        worker=i,
        pid=pid,
        exitcode=exitcode,
        worker_traceback=text,
        worker_exception=exception,
    )


def _start_up_failure(owner: str, report_dir: str) -> WorkerFailedError | None:
    """The first report a worker of unknown index left in ``report_dir`` (failures at start-up)."""
    mine = f"{os.getpid()}.txt"
    reports = sorted(n for n in os.listdir(report_dir) if n.endswith(".txt") and n != mine)
    if not reports:
        return None
    pid = int(reports[0][:-4])
    with open(os.path.join(report_dir, reports[0])) as file:
        text = file.read()
    return WorkerFailedError(
        f"{owner} worker (pid {pid}) failed during start-up; its traceback:\n{text}",
        worker=None,
        pid=pid,
        exitcode=None,
        worker_traceback=text,
        worker_exception=None,
    )


def _named_worker(error: BaseException | None) -> int | None:
    """The worker index TorchRL's error (or one it was raised from) names, if any."""
    seen = 0
    while error is not None and seen < 5:
        match = re.search(r"worker (\d+)", str(error))
        if match:
            return int(match.group(1))
        error, seen = error.__cause__ or error.__context__, seen + 1
    return None


def _stop(processes: Sequence) -> None:
    """Terminate, then kill, every live process; bounded by a few seconds."""
    for process in processes:
        if _alive(process):
            try:
                process.terminate()
            except (ValueError, OSError):
                pass
    deadline = time.monotonic() + _TERMINATE_GRACE_S
    for process in processes:
        try:
            process.join(timeout=max(0.0, deadline - time.monotonic()))
        except (ValueError, AssertionError):
            pass
    for process in processes:
        if _alive(process):
            try:
                process.kill()
                process.join(timeout=1.0)
            except (ValueError, OSError, AssertionError):
                pass


def _new_report_dir(owner: object) -> str:
    path = tempfile.mkdtemp(prefix="torchrl_raps-workers-")
    weakref.finalize(owner, shutil.rmtree, path, True)
    return path


def _wrap_fns(create_env_fn, report_dir: str):
    def wrap(fn):
        if _is_unpicklable_lambda(fn):
            fn = EnvCreator(fn)  # what ParallelEnv itself does with a lambda
        return ReportingEnvFn(fn, report_dir)

    if callable(create_env_fn):
        return wrap(create_env_fn)
    # the same callable twice stays one object (a single task)
    wrapped: dict[int, ReportingEnvFn] = {}
    return [wrapped.setdefault(id(fn), wrap(fn)) for fn in create_env_fn]


def _surfacing(during: str):
    """Decorate a ``CheckedParallelEnv`` method so that a worker failure raises
    :class:`WorkerFailedError`."""

    def decorator(method):
        @functools.wraps(method)
        def wrapped(self, *args, **kwargs):
            failure = self.__dict__.get("_raps_failure")
            if failure is not None:
                raise RuntimeError(
                    f"this {type(self).__name__} stopped after a worker failure: {failure}"
                )
            try:
                return method(self, *args, **kwargs)
            except WorkerFailedError:
                raise  # already surfaced by an inner call (start-up inside reset)
            except Exception as err:
                error = self._raps_failure_of(during, err)
                if error is None:
                    raise
                raise error from err

        return wrapped

    return decorator


class CheckedParallelEnv(ParallelEnv):
    """A ``ParallelEnv`` whose worker failures raise :class:`WorkerFailedError` with the traceback.

    Arguments and behaviour are ``torchrl.envs.ParallelEnv``'s. In addition, each worker's env
    factory is wrapped in :class:`ReportingEnvFn`, and when a worker fails (an exception while it
    builds, seeds, resets or steps its env, or its process dies) every call that meets the
    failure (``reset``, ``step``, ``step_and_maybe_reset``, ``set_seed``, ``rollout``) stops all
    workers and raises ``WorkerFailedError``: ``"CheckedParallelEnv worker 1 (pid N) failed during
    step (exit code 1); its traceback: ..."`` or ``"... died during step (killed by SIGKILL) and
    left no Python traceback ..."``, chained (``__cause__``) to TorchRL's own error. Later calls
    raise ``RuntimeError`` (the env is stopped); ``close()`` is then a no-op.

    Examples:
        >>> from torchrl_raps.envs import EnvFactory
        >>> env = CheckedParallelEnv(2, EnvFactory("toy", "reach"))
        >>> env.reset().batch_size
        torch.Size([2])
        >>> env.close()
    """

    def __init__(self, num_workers: int, create_env_fn, *args, **kwargs) -> None:
        report_dir = tempfile.mkdtemp(prefix="torchrl_raps-workers-")
        try:
            super().__init__(num_workers, _wrap_fns(create_env_fn, report_dir), *args, **kwargs)
        except BaseException:
            shutil.rmtree(report_dir, ignore_errors=True)
            raise
        self.__dict__["_raps_report_dir"] = report_dir
        self.__dict__["_raps_failure"] = None
        self.__dict__["_raps_procs"] = []
        weakref.finalize(self, shutil.rmtree, report_dir, True)

    @_surfacing("start-up")
    def _start_workers(self) -> None:
        super()._start_workers()
        self._raps_remember_workers()

    def _cleanup_failed_worker_startup(self) -> None:
        self._raps_remember_workers()  # TorchRL forgets its workers here
        super()._cleanup_failed_worker_startup()

    def _raps_remember_workers(self) -> None:
        processes = list(getattr(self, "_workers", []))
        self.__dict__["_raps_procs"] = processes
        self.__dict__["_raps_pids"] = [_pid(p) for p in processes]

    def _raps_failure_of(
        self, during: str, cause: BaseException | None = None
    ) -> WorkerFailedError | None:
        processes = self.__dict__.get("_raps_procs") or []
        pids = self.__dict__.get("_raps_pids") or []
        error = _worker_failure(
            type(self).__name__, self._raps_report_dir, pids, processes, during, cause
        )
        if error is None:
            return None
        _stop(processes)
        for channel in getattr(self, "parent_channels", None) or []:
            try:
                channel.close()
            except OSError:
                pass
        self.__dict__["_raps_failure"] = str(error).splitlines()[0]
        self.is_closed = True
        return error

    @_surfacing("reset")
    def _reset(self, *args, **kwargs):
        return super()._reset(*args, **kwargs)

    @_surfacing("step")
    def _step(self, *args, **kwargs):
        return super()._step(*args, **kwargs)

    @_surfacing("step")
    def step_and_maybe_reset(self, *args, **kwargs):
        return super().step_and_maybe_reset(*args, **kwargs)

    @_surfacing("seeding")
    def set_seed(self, *args, **kwargs):
        return super().set_seed(*args, **kwargs)

    def close(self, *, raise_if_closed: bool = True) -> None:
        if self.__dict__.get("_raps_failure") is not None:
            return  # its workers were stopped when the failure was raised
        try:
            super().close(raise_if_closed=raise_if_closed)
        except Exception as err:
            error = self._raps_failure_of("close", err)
            if error is None:
                raise
            raise error from err


class _ReportingCollectorMixin:
    """Main-process side of a multi-process collector with :class:`ReportingEnvFn` workers."""

    def __init__(self, create_env_fn, *args, **kwargs) -> None:
        report_dir = _new_report_dir(self)
        self._raps_report_dir = report_dir
        self._raps_failed = False
        try:
            super().__init__(_wrap_fns(create_env_fn, report_dir), *args, **kwargs)
        except Exception as err:
            # a worker could not build its env (TorchRL has shut them all down)
            error = _start_up_failure(type(self).__name__, report_dir)
            if error is None:
                raise
            self._raps_failed = True
            raise error from err
        # the workers __init__ started
        self._raps_pids = [_pid(p) for p in getattr(self, "procs", [])]

    def _raps_failure_of(
        self, during: str, cause: BaseException | None = None
    ) -> WorkerFailedError | None:
        processes = list(getattr(self, "procs", []))
        pids = getattr(self, "_raps_pids", [])
        error = _worker_failure(
            type(self).__name__, self._raps_report_dir, pids, processes, during, cause
        )
        if error is not None:
            self._raps_failed = True
            _stop(processes)
        return error

    def iterator(self) -> Iterator:
        try:
            yield from super().iterator()
        except WorkerFailedError:
            raise
        except Exception as err:
            error = self._raps_failure_of("collection", err)
            if error is None:
                raise
            raise error from err

    def shutdown(self, *args, **kwargs) -> None:
        try:
            super().shutdown(*args, **kwargs)
        except Exception:
            if not self._raps_failed:
                raise  # after a reported failure the workers are stopped already


class ReportingMultiSyncCollector(_ReportingCollectorMixin, MultiSyncCollector):
    """``torchrl.collectors.MultiSyncCollector``, raising :class:`WorkerFailedError` on a failure.

    Same arguments. An exception in a worker's env (or a worker that dies) ends iteration with
    ``WorkerFailedError`` carrying the worker's traceback; ``shutdown()`` afterwards does not raise.
    """


class ReportingMultiAsyncCollector(_ReportingCollectorMixin, MultiAsyncCollector):
    """``torchrl.collectors.MultiAsyncCollector``, raising :class:`WorkerFailedError` on a failure.

    Same arguments and behaviour as :class:`ReportingMultiSyncCollector`.
    """


def make_batched_env(
    env: Callable[[], EnvBase],
    num_envs: int,
    *,
    parallel: bool = True,
    check_actions: bool = True,
    library: PrimitiveLibrary | None = None,
    layout: str | None = None,
    **batched_kwargs: Any,
) -> EnvBase:
    """``num_envs`` copies of a RAPS env, batched, with every env's action checked before any steps.

    Builds ``TransformedEnv(CheckedParallelEnv(num_envs, env), HybridActionCheck(library, layout))``
    (``parallel=False``: a ``SerialEnv``). The check runs the sub-envs' own action validation on
    the whole batch in this process: a NaN, a wrong shape, dtype or device, or a ``primitive``
    that is not one-hot in *any* env raises ``ValueError`` before *any* env steps, so the other
    envs' simulators are untouched (without it, env 0 runs its whole primitive before env 1
    raises, and its output is lost).

    Args:
        env: an :class:`~torchrl_raps.envs.EnvFactory` (its library and layout are read from it)
            or any picklable callable returning a RAPS env (then pass ``library`` and ``layout``,
            or ``check_actions=False``).
        num_envs: envs in the batch.
        parallel: one worker process per env (:class:`CheckedParallelEnv`) or all in this process
            (``SerialEnv``).
        check_actions: add the :class:`~torchrl_raps.transforms.HybridActionCheck`.
        library, layout: the sub-envs' primitive library and action layout (default: the
            factory's).
        **batched_kwargs: passed to ``ParallelEnv``/``SerialEnv``.

    Examples:
        >>> from torchrl_raps.envs import EnvFactory
        >>> factory = EnvFactory("toy", "lift", make_env_kwargs={"seed": 0})
        >>> env = make_batched_env(factory, 2, parallel=False)
        >>> env.reset().batch_size
        torch.Size([2])
    """
    positive_int(num_envs, "num_envs")
    check = None
    # built first: a wrong library or layout starts no worker
    if check_actions:
        if library is None or layout is None:
            factory_library, factory_layout = _factory_library(env)
            library = factory_library if library is None else library
            layout = factory_layout if layout is None else layout
        check = HybridActionCheck(library, layout=layout)
    batched = (CheckedParallelEnv if parallel else SerialEnv)(num_envs, env, **batched_kwargs)
    return batched if check is None else TransformedEnv(batched, check)


def _factory_library(env) -> tuple[PrimitiveLibrary, str]:
    """The library and layout an :class:`~torchrl_raps.envs.EnvFactory` builds, without a
    simulator."""
    if not isinstance(env, EnvFactory):
        raise TypeError(
            "make_batched_env reads the library and layout from an EnvFactory; got "
            f"{type(env).__name__}: pass library= and layout=, or check_actions=False"
        )
    if env.action_space != "raps":
        raise ValueError(
            f"check_actions needs a RAPS env (action_space='raps'), got {env.action_space!r}"
        )
    kwargs = dict(env.make_env_kwargs)
    library = kwargs.get("library")
    if library is None:
        # the check reads the action layout only (K primitives, their args), never a horizon:
        # the suite robot's default control period does for a "tuned" library
        library = make_library(env.suite, env.task, kwargs.get("semantics"))
    return library, kwargs.get("layout", "flat")
