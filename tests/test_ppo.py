"""The PPO recipe (examples/ppo): short runs on the toy robot and Metaworld, resume, bad config."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_raps.envs import make_env, primitive_transform_of

ROOT = Path(__file__).resolve().parents[1]

from _helpers import evaluations, load_recipe, logs_but_wall_clock  # noqa: E402

ppo = load_recipe("examples/ppo/ppo.py")


def _scalar(run_dir: Path, name: str) -> list[float]:
    """One scalar as the CSV logger wrote it: ``logs/<exp>/scalars/<name>.csv``, rows step,value."""
    (path,) = (run_dir / "logs").glob(f"*/scalars/{name}.csv")
    return [float(line.split(",")[1]) for line in path.read_text().splitlines() if line.strip()]


@pytest.mark.parametrize(
    "flags",
    [
        ["--action_space", "raps"],
        # the other layouts and inputs: the full suite only (a recipe run each)
        pytest.param(["--layout", "composite"], marks=pytest.mark.slow),
        pytest.param(["--action_space", "raw"], marks=pytest.mark.slow),
        pytest.param(["--from_pixels", "true"], marks=pytest.mark.slow),
    ],
    ids=["raps", "composite", "raw", "raps-pixels"],
)
def test_debug_run_on_the_toy_robot_updates_and_evaluates(tmp_path, flags):
    run_dir = tmp_path / "run"
    summary = ppo.main(["--preset", "debug", "--run_dir", str(run_dir), *flags])
    # debug: 40 frames in batches of 20, 2 epochs x 2 minibatches per batch
    assert summary["frames"] == 40 and summary["updates"] == 2 * 2 * 2
    raps = "raw" not in flags
    # RAPS: each outer step runs a whole primitive; raw: one simulator step per outer step
    assert (summary["low_level_steps"] > 40) == raps
    rows = evaluations(run_dir)
    # the summary is the last evaluation's, and the wall-clock covers all of them
    assert summary["success_rate"] == float(rows[-1]["success_rate"])
    assert summary["wall_clock"] >= float(rows[-1]["wall_clock"]) > 0
    assert [int(r["frames"]) for r in rows] == [20, 40] and int(rows[-1]["updates"]) == 8
    assert (run_dir / "checkpoint.pt").exists()
    assert json.loads((run_dir / "config.json").read_text())["epochs"] == 2
    losses = _scalar(run_dir, "losses/loss_objective") + _scalar(run_dir, "losses/loss_critic")
    assert losses and all(math.isfinite(v) for v in losses)
    if raps:  # primitive usage of the collected batches: fractions of the batch's primitive calls
        names = primitive_transform_of(make_env("toy", "reach")).library.names
        usage = [_scalar(run_dir, f"train/primitive_usage/{name}")[-1] for name in names]
        assert sum(usage) == pytest.approx(1.0)
        # the last evaluation's primitives (claim 4 of the paper): its calls and distinct ones
        counts, distinct = summary["primitive_counts"], summary["distinct_primitives"]
        assert set(counts) <= set(names) and 1 <= distinct <= min(len(counts), sum(counts.values()))
        assert _scalar(run_dir, "eval/distinct_primitives")[-1] == distinct
        assert _scalar(run_dir, "eval/success_rate") == [float(r["success_rate"]) for r in rows]
    else:
        assert "primitive_counts" not in summary and "distinct_primitives" not in summary


def test_a_run_without_the_dummy_primitive_never_calls_it(tmp_path):
    # the paper's no-dummy ablation: --drop_primitives go_to_pose takes it out of the action
    run_dir = tmp_path / "no_dummy"
    ppo.main(["--preset", "debug", "--run_dir", str(run_dir), "--drop_primitives", "go_to_pose"])
    whole = primitive_transform_of(make_env("toy", "reach")).library
    smaller = primitive_transform_of(make_env("toy", "reach", drop_primitives=["go_to_pose"]))
    assert smaller.library.names == tuple(n for n in whole.names if n != "go_to_pose")
    usage = [_scalar(run_dir, f"train/primitive_usage/{n}")[-1] for n in smaller.library.names]
    assert sum(usage) == pytest.approx(1.0)
    assert not list((run_dir / "logs").glob("*/scalars/train/primitive_usage/go_to_pose.csv"))
    assert json.loads((run_dir / "config.json").read_text())["drop_primitives"] == ["go_to_pose"]
    with pytest.raises(ValueError, match="needs action_space='raps'"):
        make_env("toy", "reach", action_space="raw", drop_primitives=["go_to_pose"])


@pytest.mark.slow  # Metaworld
def test_one_iteration_on_metaworld_from_state_with_a_video(tmp_path):
    run_dir = tmp_path / "mw"
    summary = ppo.main(
        [
            "--preset",
            "debug",
            "--suite",
            "metaworld",
            "--task",
            "drawer-close",
            "--total_frames",
            "10",
            "--frames_per_batch",
            "10",
            "--eval_every",
            "10",
            "--video",
            "true",
            "--run_dir",
            str(run_dir),
        ]
    )
    assert summary["frames"] == 10 and summary["updates"] == 2 * 2
    assert summary["low_level_steps"] > 10
    assert list(run_dir.rglob("*.gif")), "the evaluation video was not written"
    usage = list((run_dir / "logs").glob("*/scalars/eval/primitive_usage/*.csv"))
    assert usage, "eval primitive usage was not logged"


@pytest.mark.slow  # worker processes
def test_two_workers_use_a_multi_sync_collector(tmp_path):
    run_dir = tmp_path / "workers"
    summary = ppo.main(["--preset", "debug", "--workers", "2", "--run_dir", str(run_dir)])
    # each batch is (2 workers, 10 steps): still 40 frames and 2 epochs x 2 minibatches per batch
    assert summary["frames"] == 40 and summary["updates"] == 8
    assert summary["low_level_steps"] > 40


@pytest.mark.slow  # two or three recipe runs
def test_resume_continues_from_the_saved_counters(tmp_path):
    run_dir = tmp_path / "resume"
    first = ppo.main(["--preset", "debug", "--run_dir", str(run_dir)])
    second = ppo.main(
        ["--preset", "debug", "--run_dir", str(run_dir), "--resume", "true", "--total_frames", "60"]
    )
    assert second["frames"] == 60  # 40 restored + 20 new, not 60 new
    assert second["updates"] == first["updates"] + 4
    assert second["low_level_steps"] > first["low_level_steps"]
    assert second["wall_clock"] > first["wall_clock"]
    rows = evaluations(run_dir)
    assert [int(r["frames"]) for r in rows] == [20, 40, 60]
    assert [int(r["updates"]) for r in rows] == [4, 8, 12]
    # the optimizer state came back too (Adam's step count continues)
    state = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    steps = {int(s["step"]) for s in state["optim"]["state"].values()}
    assert steps == {12}


@pytest.mark.slow  # two or three recipe runs
def test_resumed_run_equals_an_uninterrupted_one(tmp_path):
    # a snapshot restores models, optimizers, counters and the RNG states (torch's and the envs')
    ppo.main(["--preset", "debug", "--run_dir", str(tmp_path / "resumed")])
    ppo.main(
        [
            "--preset",
            "debug",
            "--run_dir",
            str(tmp_path / "resumed"),
            "--resume",
            "true",
            "--total_frames",
            "60",
        ]
    )
    ppo.main(["--preset", "debug", "--run_dir", str(tmp_path / "straight"), "--total_frames", "60"])
    assert logs_but_wall_clock(tmp_path / "resumed") == logs_but_wall_clock(tmp_path / "straight")


@pytest.mark.slow  # a subprocess
def test_the_script_runs_from_the_command_line(tmp_path):
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    result = subprocess.run(
        [
            sys.executable,
            "examples/ppo/ppo.py",
            "--preset",
            "debug",
            "--total_frames",
            "20",
            "--run_dir",
            str(tmp_path / "cli"),
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "'frames': 20" in result.stderr + result.stdout


def _train_on_a_bandit(actor, loss, optim, obs, reward_of, *, iterations: int) -> None:
    """One-step PPO: sample actions, advantage = reward - its mean, 4 epochs of ClipPPOLoss."""
    for _ in range(iterations):
        with torch.no_grad():
            batch = actor(obs.clone())
        reward = reward_of(batch["action"])
        batch["advantage"] = (reward - reward.mean()).unsqueeze(-1)
        batch["value_target"] = reward.unsqueeze(-1)
        for _ in range(4):
            out = loss(batch)
            optim.zero_grad()
            (out["loss_objective"] + out["loss_critic"]).backward()
            optim.step()


def test_clip_ppo_loss_on_the_hybrid_distribution_learns_a_bandit():
    """Stock ClipPPOLoss + HybridActionDistribution: the rewarded primitive and arg get likely."""
    from tensordict import TensorDict
    from torch import nn
    from torchrl.modules import ValueOperator
    from torchrl.objectives import ClipPPOLoss

    from torchrl_raps.modules import HybridHead, make_hybrid_actor

    torch.manual_seed(0)
    k, a = 5, 3
    network = nn.Sequential(nn.Linear(4, 32), nn.ELU(), HybridHead(32, k, a))
    actor = make_hybrid_actor(network, ["observation"], num_primitives=k)
    critic = ValueOperator(nn.Linear(4, 1), in_keys=["observation"])
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.0, normalize_advantage=True)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-3)
    obs = TensorDict(observation=torch.ones(256, 4), batch_size=[256])

    def probe():
        with torch.no_grad():
            dist = actor.get_dist(actor(obs[:1].clone()))
        return dist.probs[0, 2].item(), dist.deterministic_sample[0, k].item()

    p_before, arg_before = probe()
    # reward: primitive 2, with its first arg near 0.5
    _train_on_a_bandit(
        actor,
        loss,
        optim,
        obs,
        lambda action: (action[:, :k].argmax(-1) == 2).float() * (1 - (action[:, k] - 0.5).abs()),
        iterations=40,
    )
    p_after, arg_after = probe()
    assert p_before < 0.35 and p_after > 0.9
    assert abs(arg_after - 0.5) < abs(arg_before - 0.5) and abs(arg_after - 0.5) < 0.2


def test_clip_ppo_loss_with_the_chosen_args_log_prob_learns_a_narrow_band_bandit():
    """Only primitive 2 pays, and only with its own arg in (0.35, 0.65); the other primitives'
    args are noise the env never reads. With the chosen-args log-prob (``arg_mask``) the ratio
    carries only primitive 2's arg, and stock ClipPPOLoss finds the primitive and the band."""
    from tensordict import TensorDict
    from torch import nn
    from torchrl.modules import ValueOperator
    from torchrl.objectives import ClipPPOLoss

    from torchrl_raps.modules import HybridHead, make_hybrid_actor

    torch.manual_seed(0)
    k, a = 4, 6  # primitive j reads arg j (j < 4); args 4 and 5 belong to nobody
    mask = torch.zeros(k, a, dtype=torch.bool)
    mask[torch.arange(k), torch.arange(k)] = True
    network = nn.Sequential(nn.Linear(4, 32), nn.ELU(), HybridHead(32, k, a))
    actor = make_hybrid_actor(network, ["observation"], num_primitives=k, arg_mask=mask)
    critic = ValueOperator(nn.Linear(4, 1), in_keys=["observation"])
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2, entropy_coeff=0.0, normalize_advantage=True)
    optim = torch.optim.Adam(loss.parameters(), lr=3e-3)
    obs = TensorDict(observation=torch.ones(512, 4), batch_size=[512])

    def pays(action: torch.Tensor) -> torch.Tensor:
        chosen, arg = action[:, :k].argmax(-1), action[:, k + 2]
        return ((chosen == 2) & ((arg - 0.5).abs() < 0.15)).float()

    def deterministic_reward() -> float:
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return pays(actor(obs[:1].clone())["action"]).item()

    assert deterministic_reward() == 0.0
    _train_on_a_bandit(actor, loss, optim, obs, pays, iterations=60)
    assert deterministic_reward() == 1.0
    with torch.no_grad():
        assert pays(actor(obs.clone())["action"]).mean() > 0.5  # the sampling policy too
