"""The Dreamer recipe (examples/dreamer): short runs on the toy robot and Metaworld pixels, resume,
the optimisers' parameter groups, bad config and the command line."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from torchrl_raps.envs import make_env, primitive_transform_of

ROOT = Path(__file__).resolve().parents[1]

from _helpers import evaluations, load_recipe, logs_but_wall_clock  # noqa: E402

dreamer = load_recipe("examples/dreamer/dreamer.py")

torch.set_num_threads(1)


def _scalar(run_dir: Path, name: str) -> list[float]:
    (path,) = (run_dir / "logs").glob(f"*/scalars/{name}.csv")
    return [float(line.split(",")[1]) for line in path.read_text().splitlines() if line.strip()]


def test_debug_run_on_the_toy_robot_with_raps(tmp_path):
    run_dir = tmp_path / "raps"
    summary = dreamer.main(["--preset", "debug", "--run_dir", str(run_dir), "--video", "true"])
    # debug: prefill 10 frames (2 episodes of 5 primitives), 2 pretrain updates, then 2 iterations
    # of one episode + 2 updates each
    assert summary["frames"] == 20 and summary["updates"] == 2 + 2 * 2
    assert summary["low_level_steps"] > 20  # every outer step ran a whole primitive
    rows = evaluations(run_dir)
    assert [int(r["frames"]) for r in rows] == [15, 20]
    losses = [
        v
        for name in ("loss_model_reco", "loss_model_kl", "loss_actor", "loss_value")
        for v in _scalar(run_dir, f"losses/{name}")
    ]
    assert losses and all(math.isfinite(v) for v in losses)
    names = primitive_transform_of(make_env("toy", "reach")).library.names
    usage = [_scalar(run_dir, f"train/primitive_usage/{name}")[-1] for name in names]
    assert sum(usage) == pytest.approx(1.0)
    assert list((run_dir / "videos").glob("*.gif")) and (run_dir / "checkpoint.pt").exists()
    from torchrl_raps.training import plots as plot

    # the plot module reads the run
    assert list(plot.load_run(run_dir)["updates"]) == [int(r["updates"]) for r in rows]


def test_debug_run_on_the_toy_robot_with_raw_actions(tmp_path):
    run_dir = tmp_path / "raw"
    summary = dreamer.main(
        [
            "--preset",
            "debug",
            "--run_dir",
            str(run_dir),
            "--action_space",
            "raw",
            "--horizon",
            "10",
            "--total_frames",
            "20",
        ]
    )
    # one sim step per outer step
    assert summary["frames"] == 20 and summary["low_level_steps"] == 20
    assert summary["updates"] == 2 + 2
    assert all(math.isfinite(v) for v in _scalar(run_dir, "losses/loss_actor"))


@pytest.mark.slow
@pytest.mark.slow  # 100 episodes of each action space, ~20 s
def test_eval_every_none_evaluates_every_fifty_episodes_whatever_the_action_space(tmp_path):
    # raw episodes are 100x longer than RAPS's: spacing by steps would evaluate raw runs ~100x
    # as often per episode
    for space, horizon in (("raps", 1), ("raw", 2)):
        run_dir = tmp_path / space
        dreamer.main(
            ["--preset", "debug", "--run_dir", str(run_dir), "--action_space", space,
             "--horizon", str(horizon), "--total_frames", str(100 * horizon),
             "--eval_every", "None"]
        )  # fmt: skip
        frames = [int(row["frames"]) for row in evaluations(run_dir)]
        # the first: after the random prefill (debug: 10 frames)
        assert frames[1:] == [50 * horizon, 100 * horizon], (space, frames)


def test_one_iteration_on_metaworld_pixels(tmp_path):
    run_dir = tmp_path / "mw"
    summary = dreamer.main(
        [
            "--preset",
            "debug",
            "--suite",
            "metaworld",
            "--task",
            "drawer-close",
            "--total_frames",
            "10",
            "--prefill_frames",
            "5",
            "--eval_every",
            "10",
            "--video",
            "true",
            "--run_dir",
            str(run_dir),
        ]
    )
    assert summary["frames"] == 10 and summary["updates"] == 2 + 2
    assert summary["low_level_steps"] > 10
    assert list(run_dir.rglob("*.gif")), "the evaluation video was not written"
    assert list((run_dir / "logs").glob("*/scalars/eval/primitive_usage/*.csv"))


@pytest.mark.slow
def test_resume_continues_from_the_saved_counters(tmp_path):
    run_dir = tmp_path / "resume"
    first = dreamer.main(["--preset", "debug", "--run_dir", str(run_dir)])
    second = dreamer.main(
        ["--preset", "debug", "--run_dir", str(run_dir), "--resume", "true", "--total_frames", "30"]
    )
    assert second["frames"] == 30  # 20 restored + 2 new episodes, no new prefill
    assert second["updates"] == first["updates"] + 2 * 2  # no new pretraining
    assert (
        second["low_level_steps"] > first["low_level_steps"]
        and second["wall_clock"] > first["wall_clock"]
    )
    rows = evaluations(run_dir)
    assert [int(r["frames"]) for r in rows] == [15, 20, 30]  # every 10 frames, and at the end
    state = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    assert {int(s["step"]) for s in state["optim_model"]["state"].values()} == {second["updates"]}
    # the target-copy clock continues
    assert int(state["value_loss"]["updates"]) == second["updates"]


@pytest.mark.slow
def test_resumed_run_equals_an_uninterrupted_one(tmp_path):
    # The RNG states come back: torch's, and the envs' that the pixel transform's spec resets
    # do not touch.
    dreamer.main(["--preset", "debug", "--run_dir", str(tmp_path / "resumed")])
    dreamer.main(
        [
            "--preset",
            "debug",
            "--run_dir",
            str(tmp_path / "resumed"),
            "--resume",
            "true",
            "--total_frames",
            "30",
        ]
    )
    dreamer.main(
        ["--preset", "debug", "--run_dir", str(tmp_path / "straight"), "--total_frames", "30"]
    )
    assert logs_but_wall_clock(tmp_path / "resumed") == logs_but_wall_clock(tmp_path / "straight")


@pytest.mark.parametrize("action_space", ["raps", "raw"])
def test_each_optimiser_steps_one_network_and_none_shares_a_parameter(action_space):
    cfg = dreamer.DreamerConfig(
        action_space=action_space, stoch=4, deter=8, rssm_hidden=8, hidden=8, conv_channels=2
    )
    num_primitives = 3 if action_space == "raps" else None
    world_model, actor, losses, optimizers = dreamer.make_agent(
        cfg, 7, num_primitives, 0.8, 5, torch.device("cpu")
    )
    model_loss, actor_loss, value_loss = losses
    groups = [
        {id(p) for group in optim.param_groups for p in group["params"]} for optim in optimizers
    ]
    assert sum(len(g) for g in groups) == len(set().union(*groups))  # pairwise disjoint
    networks = (world_model, actor, value_loss.value_network)
    assert groups == [{id(p) for p in network.parameters()} for network in networks]
    # every parameter a loss can train is in exactly one optimiser
    trainable = {id(p) for loss in losses for p in loss.parameters() if p.requires_grad}
    assert trainable == set().union(*groups)
    # the actor loss lists the world model too, but its optimiser is the actor's alone
    assert {id(p) for p in world_model.parameters()} <= {id(p) for p in actor_loss.parameters()}
    assert groups[1].isdisjoint(id(p) for p in world_model.parameters())


@pytest.mark.slow
def test_the_script_runs_from_the_command_line(tmp_path):
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    result = subprocess.run(
        [
            sys.executable,
            "examples/dreamer/dreamer.py",
            "--preset",
            "debug",
            "--total_frames",
            "10",
            "--prefill_frames",
            "5",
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
    assert (tmp_path / "cli" / "evaluations.csv").exists()


def test_a_state_world_model_learns_to_reconstruct_the_state_and_predict_the_reward():
    """The cpu preset's world model (MLP encoder and decoder on a state vector): its
    reconstruction and reward errors fall on a fixed batch of episodes."""
    from tensordict import TensorDict

    from torchrl_raps.modules import DreamerRAPSWorldModel
    from torchrl_raps.objectives import DreamerRAPSModelLoss

    torch.manual_seed(0)
    b, t, obs, act = 8, 5, 18, 7
    wm = DreamerRAPSWorldModel(
        act, stoch=8, deter=32, rssm_hidden=32, hidden=64, observation_dim=obs
    )
    assert wm.encode(torch.zeros(b, obs)).shape == (b, 64)
    with pytest.raises(ValueError, match=r"observations must be \[\.\.\., 18\]"):
        wm.encode(torch.zeros(b, 3, 64, 64))
    loss = DreamerRAPSModelLoss(wm, gamma=0.8)
    loss.set_keys(pixels="observation")
    states = torch.randn(b, t + 1, obs)
    done = torch.zeros(b, t, 1, dtype=torch.bool)
    batch = TensorDict(
        observation=states[:, :-1],
        action=torch.rand(b, t, act) * 2 - 1,
        next=TensorDict(
            observation=states[:, 1:],
            reward=states[:, 1:, :1].clamp(min=0),  # a reward the state says
            terminated=done,
            batch_size=[b, t],
        ),
        batch_size=[b, t],
    )
    optim = torch.optim.Adam(wm.parameters(), lr=3e-3)
    first = None
    for _ in range(150):
        out = loss(batch.clone())
        total = sum(v for k, v in out.items() if k.startswith("loss_"))
        optim.zero_grad()
        total.backward()
        optim.step()
        first = first or (out["reco_mse"].item(), out["reward_mse"].item())
    assert out["reco_mse"].item() < 0.5 * first[0]
    assert out["reward_mse"].item() < 0.5 * first[1]


@pytest.mark.slow
def test_the_cpu_preset_trains_from_state_on_the_toy_robot(tmp_path):
    run_dir = tmp_path / "cpu"
    summary = dreamer.main(
        [
            "--preset",
            "cpu",
            "--suite",
            "toy",
            "--task",
            "reach",
            "--total_frames",
            "60",
            "--prefill_frames",
            "20",
            "--pretrain_updates",
            "2",
            "--eval_every",
            "30",
            "--progress",
            "false",
            "--run_dir",
            str(run_dir),
        ]  # fmt: skip
    )
    assert summary["frames"] == 60 and summary["updates"] > 0
    config = dreamer.parse_config(dreamer.DreamerConfig, ["--preset", "cpu"], dreamer.PRESETS)
    assert not config.from_pixels and config.hidden < dreamer.DreamerConfig.hidden
    snapshot = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    assert not any("deconv" in name for name in snapshot["world_model"])  # no pixel decoder
