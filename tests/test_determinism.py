"""Same seed, same trajectory: two fresh processes give bit-identical RAPS episodes on every suite.

Each child process (``torchrl_raps.training.determinism``) runs a few RAPS episodes under a random
policy drawn from a seeded numpy generator (independent of the env) and hashes observations, robot
state, rewards, low-level step counts, success and done; the parent compares the hashes. Alone the
env is seeded by ``make_env(seed=...)``; in a ``ParallelEnv(2)`` its sub-envs are built unseeded
and seeded through ``set_seed``. ``benchmarks/determinism.py`` runs the same check at 20 episodes.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from torchrl_raps.training.determinism import digest, digest_in_subprocess, max_drift, trajectory  # noqa: E402

EPISODES = 2
SUITES = [
    pytest.param("toy", "lift", id="toy"),
    pytest.param("metaworld", "drawer-close", id="metaworld", marks=pytest.mark.slow),
    pytest.param("robosuite", "Lift", id="robosuite", marks=pytest.mark.slow),
    pytest.param("kitchen", "microwave", id="kitchen", marks=pytest.mark.slow),
]
_MODULES = {"metaworld": "metaworld", "robosuite": "robosuite", "kitchen": "gymnasium_robotics"}
#: suites whose env ignores its seed: the kitchen resets to one fixed state, as in the paper
SEED_FREE_SUITES = {"kitchen"}


def _require(suite: str) -> None:
    if suite in _MODULES:
        pytest.importorskip(_MODULES[suite])


@pytest.mark.slow
@pytest.mark.parametrize("suite, task", SUITES)
def test_same_seed_two_processes_bit_identical_and_other_seeds_differ(suite, task):
    _require(suite)
    run = dict(suite=suite, task=task, episodes=EPISODES)
    first = digest_in_subprocess(
        [dict(run, seed=3), dict(run, seed=4), dict(run, seed=3, policy_seed=1)]
    )
    (second,) = digest_in_subprocess([dict(run, seed=3)])
    assert first[0] == second, {
        k: (first[0][k], second[k]) for k in second if first[0][k] != second[k]
    }
    # another policy seed: other actions, another trajectory
    assert first[2]["low_level_steps"] != first[0]["low_level_steps"]
    assert first[2]["ee_pos"] != first[0]["ee_pos"]
    if suite in SEED_FREE_SUITES:
        assert first[1] == first[0]  # the same start whatever the seed
    else:
        # another env seed: another start (object / goal / task configuration, joint noise)
        assert first[1]["reset_observation"] != first[0]["reset_observation"]
        assert first[1]["ee_pos"] != first[0]["ee_pos"]


@pytest.mark.parametrize(
    "suite, task",
    # worker start-up (a spawned Python importing the simulator, per worker and process) dominates:
    # ~1-3 min per suite on an idle 2-core machine, far more on a busy one
    [
        pytest.param(*p.values, id=p.id, marks=[pytest.mark.slow, pytest.mark.timeout(1800)])
        for p in SUITES
    ],
)
def test_parallel_env_seeded_by_set_seed_is_reproducible(suite, task):
    """Sub-envs built unseeded, the ``ParallelEnv(2)`` seeded by ``set_seed``: same bits twice.

    (Robosuite's workers reload their model on ``set_seed``: Lift's cube size is drawn at load.)
    """
    _require(suite)
    run = dict(suite=suite, task=task, episodes=EPISODES, workers=2, seed=5)
    (first,) = digest_in_subprocess([run])
    (second,) = digest_in_subprocess([run])
    assert first == second, {k: (first[k], second[k]) for k in second if first[k] != second[k]}
    assert first["worker0"] != first["worker1"]  # the policy draws each worker's actions apart


def test_trajectory_arrays_cover_every_step_and_the_digest_sees_one_bit():
    arrays = trajectory("toy", "lift", episodes=2, seed=0)
    assert arrays["observation"].shape[0] == 10  # 2 episodes x 5 primitive calls
    assert arrays["done"].reshape(-1).tolist() == [False] * 4 + [True] + [False] * 4 + [True]
    assert (arrays["low_level_steps"] > 0).all()
    hashes = digest(arrays)
    nudged = {k: v.copy() for k, v in arrays.items()}
    nudged["ee_pos"][3, 0] = np.nextafter(nudged["ee_pos"][3, 0], np.float32(np.inf))
    changed = digest(nudged)
    assert changed["ee_pos"] != hashes["ee_pos"] and changed["all"] != hashes["all"]
    assert changed["observation"] == hashes["observation"]
    drift = max_drift(arrays, nudged)
    assert 0.0 < drift["ee_pos"] < 1e-6 and drift["observation"] == 0.0
