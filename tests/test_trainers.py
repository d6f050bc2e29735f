"""Stock TorchRL trainers (SACTrainer, PPOTrainer) on RAPS envs, through our collectors.

The recipes of ``examples/trainers`` run unmodified trainers; these tests run them for a few
batches and check that training moves the losses on a trivial task (reward 1 at every primitive
call, discount 0.5: the critics have a target they can fit within a few updates), on the toy robot
and on Metaworld; and that they run with worker-process and Ray collectors and from the command
line.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torchrl.envs import Transform

from torchrl_raps.envs import EnvFactory

ROOT = Path(__file__).resolve().parents[1]
TRAINERS = ROOT / "examples" / "trainers"

from _helpers import load_recipe  # noqa: E402

ppo_trainer = load_recipe("examples/trainers/ppo_trainer.py")
sac_trainer = load_recipe("examples/trainers/sac_trainer.py")

try:
    import ray  # noqa: F401  (optional: pip install -e ".[distributed]")

    HAS_RAY = True
except ImportError:
    HAS_RAY = False


class _ConstantReward(Transform):
    """The trivial task: reward 1 after every primitive call, whatever the robot did."""

    def _step(self, tensordict, next_tensordict):
        return next_tensordict.set("reward", torch.ones_like(next_tensordict.get("reward")))


class TrivialTask:
    """A picklable env factory: an :class:`EnvFactory` env with the trivial reward."""

    def __init__(self, spec: EnvFactory) -> None:
        self.spec = spec

    def __call__(self):
        env = self.spec()
        env.append_transform(_ConstantReward())
        return env


def _first_last(losses: list[dict[str, float]], key: str, n: int = 3) -> tuple[float, float]:
    values = [batch[key] for batch in losses]
    return sum(values[:n]) / n, sum(values[-n:]) / n


SUITES = [("toy", "reach"), ("metaworld", "drawer-close")]


@pytest.mark.timeout(120)
@pytest.mark.parametrize("suite,task", SUITES)
@pytest.mark.slow  # trainer runs
def test_sac_trainer_qvalue_loss_goes_down(suite, task):
    argv = [
        "--preset",
        "debug",
        "--suite",
        suite,
        "--task",
        task,
        "--total_frames",
        "75",
        "--frames_per_batch",
        "5",
        "--init_random_frames",
        "5",
        "--updates_per_batch",
        "10",
        "--batch_size",
        "32",
        "--lr",
        "1e-3",
        "--gamma",
        "0.5",
    ]
    out = sac_trainer.main(
        argv, env=TrivialTask(EnvFactory(suite, task, make_env_kwargs={"seed": 0}))
    )
    assert out["frames"] == 75
    assert len(out["losses"]) == 15  # one entry per collected batch of 5 primitive calls
    first, last = _first_last(out["losses"], "loss_qvalue")
    assert last < 0.25 * first, f"loss_qvalue {first:.3f} -> {last:.3f}"


@pytest.mark.timeout(120)
@pytest.mark.parametrize("suite,task", SUITES)
@pytest.mark.slow  # trainer runs
def test_ppo_trainer_critic_loss_goes_down(suite, task):
    argv = [
        "--preset",
        "debug",
        "--suite",
        suite,
        "--task",
        task,
        "--total_frames",
        "100",
        "--frames_per_batch",
        "10",
        "--minibatch_size",
        "5",
        "--epochs",
        "8",
        "--lr",
        "1e-3",
        "--gamma",
        "0.5",
    ]
    out = ppo_trainer.main(
        argv, env=TrivialTask(EnvFactory(suite, task, make_env_kwargs={"seed": 0}))
    )
    assert out["frames"] == 100
    assert len(out["losses"]) == 10
    first, last = _first_last(out["losses"], "loss_critic")
    assert last < 0.25 * first, f"loss_critic {first:.3f} -> {last:.3f}"


@pytest.mark.timeout(150)
@pytest.mark.slow  # worker processes
def test_sac_trainer_with_worker_processes():
    # two worker processes (MultiSyncCollector), the task's own sparse reward
    out = sac_trainer.main(
        ["--preset", "debug", "--collector", "sync", "--workers", "2", "--total_frames", "40"]
    )
    assert out["frames"] == 40
    assert len(out["losses"]) == 4
    assert all(torch.isfinite(torch.tensor(list(batch.values()))).all() for batch in out["losses"])


@pytest.mark.timeout(150)
@pytest.mark.skipif(not HAS_RAY, reason='ray is not installed (pip install -e ".[distributed]")')
@pytest.mark.slow  # worker processes
def test_ppo_trainer_composite_layout_on_ray():
    # two Ray actors on a local cluster; the composite layout needs log_actions off (see the
    # ppo_trainer.py docstring)
    out = ppo_trainer.main(
        [
            "--preset",
            "debug",
            "--collector",
            "ray",
            "--workers",
            "2",
            "--layout",
            "composite",
            "--total_frames",
            "40",
        ]
    )
    assert out["frames"] == 40
    assert len(out["losses"]) == 2
    assert all(torch.isfinite(torch.tensor(list(batch.values()))).all() for batch in out["losses"])


@pytest.mark.timeout(120)
@pytest.mark.slow  # a subprocess
def test_sac_trainer_command_line():
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    proc = subprocess.run(
        [
            sys.executable,
            str(TRAINERS / "sac_trainer.py"),
            "--preset",
            "debug",
            "--total_frames",
            "20",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=110,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "sac_trainer singlex1: 20 frames, 2 batches" in proc.stderr + proc.stdout


def test_bad_config_names_the_valid_values(capsys):
    with pytest.raises(SystemExit) as exited:  # a choice not offered: tyro lists the choices
        sac_trainer.main(["--preset", "debug", "--collector", "threads"])
    assert exited.value.code == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "--collector" in err and all(k in err for k in ("single", "sync", "async", "ray"))
    with pytest.raises(ValueError, match="must be a multiple of workers=2"):
        ppo_trainer.main(
            [
                "--preset",
                "debug",
                "--collector",
                "sync",
                "--workers",
                "2",
                "--frames_per_batch",
                "21",
            ]
        )
