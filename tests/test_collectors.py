"""``make_collector``: every collector kind on Metaworld RAPS envs.

Each kind runs once (worker start-up is the slow part: a fresh Python per worker) and the run is
shared by the tests: its batches have the keys and specs of the single-process collector, new
policy weights reach the workers, and a worker whose env raises makes the collector raise in this
process (bounded by the test timeout, never a hang).
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from contextlib import contextmanager
from dataclasses import dataclass, field

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import Transform

from torchrl_raps.envs import EnvFactory
from torchrl_raps.modules import TanhNormalHead, make_actor
from torchrl_raps.training import local_ray_init_config, make_collector

try:
    import ray  # noqa: F401  (optional: pip install -e ".[distributed]")

    HAS_RAY = True
except ImportError:
    HAS_RAY = False
NO_RAY = 'ray is not installed (pip install -e ".[distributed]")'

WORKERS = 2
FRAMES = 4  # per batch, all workers together
EXPLODE_AFTER = 14  # outer steps of each worker's env before it raises
FACTORY = EnvFactory("metaworld", "drawer-close", make_env_kwargs={"seed": 0})
KINDS = [
    "single",
    "sync",
    "async",
    pytest.param("ray", marks=pytest.mark.skipif(not HAS_RAY, reason=NO_RAY)),
]


class _RaiseAfter(Transform):
    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps, self.count = steps, 0

    def _step(self, tensordict, next_tensordict):
        self.count += 1
        if self.count > self.steps:
            raise RuntimeError(f"worker env exploded at step {self.count}")
        return next_tensordict


class ExplodingEnv:
    """A picklable env factory whose env raises after ``steps`` outer steps."""

    def __init__(self, factory: EnvFactory, steps: int) -> None:
        self.factory, self.steps = factory, steps

    def __call__(self):
        env = self.factory()
        env.append_transform(_RaiseAfter(self.steps))
        return env


@contextmanager
def _stderr_to(path: str):
    """Redirect file descriptor 2 (inherited by worker processes) to ``path``."""
    sys.stderr.flush()
    saved = os.dup(2)
    with open(path, "w") as sink:
        os.dup2(sink.fileno(), 2)
    try:
        yield
    finally:
        sys.stderr.flush()
        os.dup2(saved, 2)
        os.close(saved)


CONSTANT_LOC = (
    0.5  # the head's output once its weights are replaced: tanh-squashed, the same everywhere
)


@dataclass
class Run:
    batches_before: list[TensorDictBase] = field(default_factory=list)  # with the initial weights
    batches_after: list[TensorDictBase] = field(
        default_factory=list
    )  # after update_policy_weights_
    error: BaseException | None = None
    shutdown_error: BaseException | None = None
    stderr: str = ""
    seconds: float = 0.0


def _collect(kind: str) -> Run:
    torch.manual_seed(0)
    proof_env = FACTORY()
    actor = make_actor(proof_env, hidden=16, relaxed=True)
    proof_env.close()
    run = Run()
    num_workers = 1 if kind == "single" else WORKERS
    start = time.perf_counter()
    with tempfile.NamedTemporaryFile("r", suffix=".log") as log, _stderr_to(log.name):
        collector = make_collector(
            ExplodingEnv(FACTORY, EXPLODE_AFTER),
            actor,
            kind=kind,
            num_workers=num_workers,
            frames_per_batch=FRAMES,
        )
        try:
            for i, batch in enumerate(collector):
                (run.batches_before if i < 2 else run.batches_after).append(batch.clone())
                if i == 1:  # new weights: the head now outputs the same loc for every observation
                    head = next(m for m in actor.modules() if isinstance(m, TanhNormalHead))
                    with torch.no_grad():
                        head.linear.weight.zero_()
                        head.linear.bias.fill_(CONSTANT_LOC)
                    collector.update_policy_weights_(TensorDict.from_module(actor))
        except Exception as err:  # the point of the run: the workers' error must reach us
            run.error = err
        run.seconds = time.perf_counter() - start
        try:
            collector.shutdown()
        except (
            Exception
        ) as err:  # MultiAsyncCollector cannot close a worker that is still collecting
            run.shutdown_error = err
        run.stderr = log.read()
    return run


@pytest.fixture(scope="module")
def ray_cluster():
    if not HAS_RAY:
        pytest.skip(NO_RAY)
    import ray
    import ray.cloudpickle

    # Ray actors unpickle the env factory; this test module is not importable on their path
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    ray.init(**local_ray_init_config(num_cpus=WORKERS))
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def runs(request):
    cache: dict[str, Run] = {}

    def get(kind: str) -> Run:
        if kind not in cache:
            if kind == "ray":
                request.getfixturevalue("ray_cluster")
            cache[kind] = _collect(kind)
        return cache[kind]

    return get


def _signature(batch: TensorDictBase) -> dict:
    """Per-step view of a batch: key -> (dtype, shape without the batch dims)."""
    return {
        key: (value.dtype, tuple(value.shape[batch.batch_dims :]))
        for key, value in batch.items(include_nested=True, leaves_only=True)
    }


@pytest.mark.slow
@pytest.mark.timeout(150)
@pytest.mark.parametrize("kind", KINDS)
def test_batches_have_the_same_keys_and_specs(runs, kind):
    reference = runs("single").batches_before[0]
    run = runs(kind)
    assert run.batches_before, f"{kind}: no batch before the error: {run.error!r}"
    batch = run.batches_before[0]
    assert batch.numel() == FRAMES
    assert _signature(batch) == _signature(reference)
    # the workers really ran primitives on Metaworld
    assert (batch["next", "low_level_steps"] > 0).all()
    assert batch["next", "observation"].shape[-1] == 39


@pytest.mark.slow
@pytest.mark.timeout(150)
@pytest.mark.parametrize("kind", KINDS)
def test_new_policy_weights_reach_the_workers(runs, kind):
    run = runs(kind)
    before = torch.cat([b["loc"].reshape(-1, b["loc"].shape[-1]) for b in run.batches_before])
    assert before.std(0).max() > 1e-3, "the initial policy should depend on the observation"
    # batches already in flight may hold old weights; the last one collected must not
    last = run.batches_after[-1]["loc"]
    expected = 5.0 * torch.tanh(torch.tensor(CONSTANT_LOC / 5.0))  # TanhNormalHead's mean_scale = 5
    torch.testing.assert_close(last, torch.full_like(last, expected.item()))


@pytest.mark.slow
@pytest.mark.timeout(150)
@pytest.mark.parametrize("kind", KINDS)
def test_a_worker_error_surfaces_in_the_main_process(runs, kind):
    run = runs(kind)
    assert run.error is not None, f"{kind}: collection ended without the workers' error"
    # the env's own message reaches this process: in the exception (Ray, single) or on our stderr
    # (worker processes print their traceback; the collector raises naming the failed worker)
    assert "worker env exploded" in f"{run.error}\n{run.stderr}"
    if kind in ("sync", "async") and isinstance(run.error, RuntimeError):
        assert "worker" in str(run.error) and "failed" in str(run.error)
    elif kind in ("sync", "async"):
        # torchrl 0.14.1 race: on finding the dead worker it terminates the others and closes them
        # after 0.1 s; a worker still exiting then makes close() raise this instead
        assert isinstance(run.error, ValueError) and "still running" in str(run.error)


def test_env_factory_pickles_and_builds_a_raps_env():
    import pickle

    factory = pickle.loads(
        pickle.dumps(EnvFactory("toy", "lift", make_env_kwargs={"seed": 1, "horizon": 3}))
    )
    env = factory()
    td = env.rollout(5)
    assert td.shape == (3,)  # horizon=3 reached make_env
    assert td["next", "episode_reward"].shape == (3, 1)  # RewardSum appended
    assert torch.get_num_threads() == 1


def test_bad_arguments_name_the_valid_values():
    factory = EnvFactory("toy", "reach")
    with pytest.raises(ValueError, match="kind must be one of"):
        make_collector(factory, kind="threads", frames_per_batch=4)
    with pytest.raises(ValueError, match="num_workers must be a positive int"):
        make_collector(factory, kind="sync", num_workers=0, frames_per_batch=4)
    with pytest.raises(ValueError, match="kind='single' runs one env"):
        make_collector(factory, kind="single", num_workers=2, frames_per_batch=4)
    with pytest.raises(ValueError, match="must be a multiple of num_workers=2"):
        make_collector(factory, kind="ray", num_workers=2, frames_per_batch=5)


def test_ray_kind_without_ray_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(
        sys.modules, "ray", None
    )  # what `import ray` sees where Ray is not installed
    with pytest.raises(ImportError, match=r'pip install -e "\.\[distributed\]"'):
        make_collector(EnvFactory("toy", "reach"), kind="ray", num_workers=2, frames_per_batch=4)


@pytest.mark.slow
@pytest.mark.skipif(not HAS_RAY, reason=NO_RAY)
def test_local_ray_cluster_listens_on_loopback_only(ray_cluster):
    # conftest sets RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 before Ray is imported (see
    # local_ray_init_config)
    assert ray_cluster.get_runtime_context().gcs_address.startswith("127.0.0.1:")
    assert {node["NodeManagerAddress"] for node in ray_cluster.nodes()} == {"127.0.0.1"}
    assert ray_cluster.cluster_resources()["CPU"] == WORKERS
