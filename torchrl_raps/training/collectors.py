"""TorchRL collectors for RAPS envs: one factory, the same arguments for every kind.

:func:`make_collector` builds a stock TorchRL collector from a picklable
:class:`~torchrl_raps.envs.EnvFactory` (what ``make_env`` should build) and a policy:

============  =====================================================  ==============================
``kind``      collector                                              where the envs live
============  =====================================================  ==============================
``"single"``  :class:`~torchrl.collectors.Collector`                 this process (one env)
``"sync"``    :class:`~torchrl.collectors.MultiSyncCollector`        one worker process per env
``"async"``   :class:`~torchrl.collectors.MultiAsyncCollector`       one worker process per env
``"ray"``     :class:`~torchrl.collectors.distributed.RayCollector`  one Ray actor per env, any node
============  =====================================================  ==============================

Nothing here re-implements collection: the factory only picks the class and translates the shared
arguments (``num_workers``, ``frames_per_batch``, ...) to each class's own names. Every worker
builds its env from the ``EnvFactory`` (which also sets ``torch.set_num_threads(1)`` there: a RAPS
step is a few hundred tiny numpy/MuJoCo calls, and intra-op threads only fight over cores).

On a multi-machine Ray cluster the same call runs unchanged: start the cluster with ``ray start``
(every node with this package installed and ``MUJOCO_GL`` exported), then either set
``RAY_ADDRESS`` or pass ``ray_init_config={"address": "auto"}``; each of the ``num_workers`` actors
(one CPU each) may land on any node, builds its env from the pickled ``EnvFactory`` and gets
the policy weights through TorchRL's Ray weight-sync scheme.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from typing import Any, Literal

import torch
from tensordict import TensorDictBase
from torchrl.collectors import BaseCollector, Collector
from torchrl.envs import EnvBase

from torchrl_raps.contract import positive_int
from torchrl_raps.envs import EnvFactory
from torchrl_raps.training.workers import ReportingMultiAsyncCollector, ReportingMultiSyncCollector

__all__ = ["make_collector", "local_ray_init_config", "COLLECTOR_KINDS"]

COLLECTOR_KINDS = ("single", "sync", "async", "ray")
CollectorKind = Literal["single", "sync", "async", "ray"]
# "no frame budget" for the collectors that have no -1 convention
_NEVER = 2**62


def local_ray_init_config(num_cpus: int | None = None) -> dict[str, Any]:
    """``ray.init`` arguments for this machine alone: a local cluster, no dashboard.

    Ray turns ``127.0.0.1`` into the machine's outward address and listens on every interface
    unless ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0`` is in the environment before Ray is first
    imported (TorchRL imports it at start-up): then it binds loopback only (the tests do this).

    When ``RAY_ADDRESS`` is set (a cluster started with ``ray start``), the returned config is
    ``{"address": RAY_ADDRESS}`` instead: Ray refuses ``num_cpus`` when joining a cluster.
    """
    if os.environ.get("RAY_ADDRESS"):
        return {"address": os.environ["RAY_ADDRESS"]}
    return {
        "num_cpus": num_cpus,
        "include_dashboard": False,
        "_node_ip_address": "127.0.0.1",
        "log_to_driver": False,
    }


def make_collector(
    env: EnvFactory | Callable[[], EnvBase],
    policy: Callable[[TensorDictBase], TensorDictBase] | None = None,
    *,
    kind: CollectorKind = "single",
    num_workers: int = 1,
    frames_per_batch: int,
    total_frames: int = -1,
    init_random_frames: int = 0,
    device: str | torch.device | None = None,
    ray_init_config: Mapping[str, Any] | None = None,
    ray_remote_config: Mapping[str, Any] | None = None,
    **collector_kwargs: Any,
) -> BaseCollector:
    """A TorchRL collector of ``kind`` over ``num_workers`` copies of ``env``.

    All kinds yield TensorDicts with the same keys and specs; batches of ``frames_per_batch``
    outer steps (primitive calls for RAPS) in total over all workers (``"single"``:
    ``[frames_per_batch]``; ``"sync"`` and ``"ray"``: ``[num_workers, frames_per_batch //
    num_workers]``; ``"async"``: one worker's ``[frames_per_batch]`` at a time). For ``"sync"`` and
    ``"async"``, a worker whose env raises (or whose process dies) ends iteration with
    :class:`~torchrl_raps.training.workers.WorkerFailedError` carrying the worker's traceback.

    Args:
        env: an :class:`~torchrl_raps.envs.EnvFactory` or any picklable callable returning an env
            (each worker calls it).
        policy: a TensorDict policy (e.g. :func:`~torchrl_raps.modules.make_actor`); ``None``
            draws uniform random actions from the action spec.
        kind: ``"single"``, ``"sync"``, ``"async"`` or ``"ray"`` (see the module docstring).
        num_workers: envs, one per worker (``"single"``: must be 1).
        frames_per_batch: outer steps per yielded batch, over all workers.
        total_frames: stop after this many outer steps (``-1``: never).
        init_random_frames: the first frames use random actions (off-policy warm-up).
        device: device of the policy and the collected data (``None``: CPU).
        ray_init_config: ``ray.init`` arguments used when Ray is not yet initialised
            (default :func:`local_ray_init_config`); ignored when Ray runs already.
        ray_remote_config: resources of each Ray actor (default ``{"num_cpus": 1}``).
        **collector_kwargs: passed as they are to the collector class (e.g. ``max_frames_per_traj``,
            ``split_trajs``, ``sync=False`` for an asynchronous ``RayCollector``).

    Raises:
        ValueError: on an unknown ``kind``, ``num_workers < 1``, more than one ``"single"`` worker,
            or a ``frames_per_batch`` the synchronous kinds cannot split evenly.
        ImportError: ``kind="ray"`` without Ray (``pip install -e ".[distributed]"``).

    Examples:
        >>> from torchrl_raps.envs import EnvFactory
        >>> factory = EnvFactory("toy", "reach", make_env_kwargs={"seed": 0})
        >>> collector = make_collector(factory, kind="single", frames_per_batch=4, total_frames=4)
        >>> for batch in collector:
        ...     print(batch.batch_size, "low_level_steps" in batch["next"].keys())
        torch.Size([4]) True
        >>> collector.shutdown()
    """
    if kind not in COLLECTOR_KINDS:
        raise ValueError(f"kind must be one of {COLLECTOR_KINDS}, got {kind!r}")
    positive_int(num_workers, "num_workers")
    positive_int(frames_per_batch, "frames_per_batch", expected="positive")
    if kind == "single" and num_workers != 1:
        raise ValueError(
            f"kind='single' runs one env in this process; got num_workers={num_workers} "
            "(use kind='sync', 'async' or 'ray' for several)"
        )
    if kind in ("sync", "ray") and frames_per_batch % num_workers:
        raise ValueError(
            f"frames_per_batch={frames_per_batch} must be a multiple of num_workers={num_workers} "
            f"for kind={kind!r} (each worker collects the same share)"
        )
    common = dict(
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        init_random_frames=init_random_frames,
        device=device,
        **collector_kwargs,
    )
    if kind == "single":
        return Collector(env(), policy, **common)
    if kind in ("sync", "async"):
        # stock MultiSync/MultiAsyncCollector subclasses: a failed worker raises WorkerFailedError
        # with its traceback in this process (torchrl_raps.training.workers)
        cls = ReportingMultiSyncCollector if kind == "sync" else ReportingMultiAsyncCollector
        # one env per worker; worker processes run torch with one thread (num_sub_threads)
        return cls([env] * num_workers, policy, num_sub_threads=1, **common)
    try:
        # Ray is an optional dependency; RayCollector itself imports it late and fails late
        import ray  # noqa: F401
        from torchrl.collectors.distributed import RayCollector
    except ImportError as err:
        raise ImportError('kind="ray" needs Ray: pip install -e ".[distributed]"') from err
    common.setdefault("sync", True)
    # RayCollector stops when collected >= total_frames, so -1 would yield nothing
    if total_frames < 0:
        common["total_frames"] = _NEVER
    if ray_init_config is None:
        ray_init_config = local_ray_init_config(num_workers)
    if ray_remote_config is None:
        ray_remote_config = {"num_cpus": 1}
    return RayCollector(
        [env] * num_workers,
        policy,
        collector_class=Collector,
        ray_init_config=dict(ray_init_config),
        remote_configs=dict(ray_remote_config),
        **common,
    )
