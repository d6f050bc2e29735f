"""Plan2Explore (issue 21): the one-step ensemble, its disagreement reward, the reward-free world
model loss, the exploration actor, and the recipe's reward-free phase."""

from __future__ import annotations

import json
import math

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs import Transform

from torchrl_raps.modules import (
    DreamerRAPSWorldModel,
    OneStepEnsemble,
    make_latent_actor,
    make_latent_value,
)
from torchrl_raps.objectives import (
    DreamerRAPSActorLoss,
    DreamerRAPSModelLoss,
    DreamerRAPSValueLoss,
    Plan2ExploreLoss,
)

from _helpers import load_recipe  # noqa: E402

STOCH, DETER, ACTION = 4, 8, 3


def _transitions(n: int, shift: float = 0.0, seed: int = 0) -> TensorDict:
    """Latent transitions whose next state is a fixed smooth function of the inputs."""
    g = torch.Generator().manual_seed(seed)
    state = torch.randn(n, STOCH, generator=g) + shift
    belief = torch.randn(n, DETER, generator=g) + shift
    action = torch.randn(n, ACTION, generator=g) + shift
    inputs = torch.cat([state, belief, action], -1)
    mixing = torch.linspace(-1, 1, inputs.shape[-1] * STOCH).reshape(-1, STOCH)
    return TensorDict(
        {"state": state, "belief": belief, "action": action, ("next", "state"): inputs @ mixing},
        [n],
    )


@pytest.mark.parametrize("inputs", ["deter", "feat"])
def test_disagreement_falls_where_the_ensemble_was_trained_and_stays_high_elsewhere(inputs):
    torch.manual_seed(0)
    read = DETER if inputs == "deter" else STOCH + DETER
    loss = Plan2ExploreLoss(
        OneStepEnsemble(read + ACTION, STOCH, members=5, hidden=64, num_layers=2), inputs=inputs
    )
    optimizer = torch.optim.Adam(loss.parameters(), lr=3e-3)
    seen, unseen = _transitions(256, seed=1), _transitions(256, shift=4.0, seed=2)

    def disagreement(td):
        return float(loss.intrinsic_reward(td["state"], td["belief"], td["action"]).mean())

    before = disagreement(seen)
    for step in range(400):
        optimizer.zero_grad()
        loss(_transitions(128, seed=100 + step))["loss_ensemble"].backward()
        optimizer.step()
    after_seen, after_unseen = disagreement(seen), disagreement(unseen)
    assert after_seen < 0.5 * before, (before, after_seen)  # trained on it: the members agree
    assert after_unseen > 3 * after_seen, (after_seen, after_unseen)  # never trained there


def test_the_ensemble_loss_trains_the_ensemble_only():
    ensemble = OneStepEnsemble(STOCH + DETER + ACTION, STOCH, members=3, hidden=8)
    td = _transitions(10)
    source = torch.zeros(STOCH, requires_grad=True)  # as if the latents came from a model
    td["state"] = td["state"] + source
    td["next", "state"] = td["next", "state"] + source
    Plan2ExploreLoss(ensemble, inputs="feat")(td)["loss_ensemble"].backward()
    assert source.grad is None
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in ensemble.parameters())


def test_deter_inputs_read_the_belief_and_the_action_and_never_the_stochastic_state():
    torch.manual_seed(0)
    td, other = _transitions(6, seed=0), _transitions(6, seed=1)
    deter = Plan2ExploreLoss(OneStepEnsemble(DETER + ACTION, STOCH, members=3, hidden=8))
    feat = Plan2ExploreLoss(
        OneStepEnsemble(STOCH + DETER + ACTION, STOCH, members=3, hidden=8), inputs="feat"
    )
    for loss, reads_state in ((deter, False), (feat, True)):
        reward = loss.intrinsic_reward(td["state"], td["belief"], td["action"])
        for key in ("state", "belief", "action"):  # one input swapped for another batch's
            inputs = {k: td[k] for k in ("state", "belief", "action")} | {key: other[key]}
            moved = not torch.equal(reward, loss.intrinsic_reward(**inputs))
            assert moved == (reads_state if key == "state" else True), (loss.inputs, key)
    assert float(deter(td)["loss_ensemble"]) > 0
    with pytest.raises(ValueError, match="inputs must be 'deter' or 'feat', got 'embed'"):
        Plan2ExploreLoss(deter.ensemble, inputs="embed")


def test_members_are_independent_networks():
    ensemble = OneStepEnsemble(STOCH + DETER + ACTION, STOCH, members=3, hidden=8)
    x = torch.randn(5, STOCH + DETER + ACTION)
    out = ensemble(x)
    with torch.no_grad():  # change member 1's weights only: only its prediction moves
        for layer in ensemble.layers:
            layer.weight[1] += 0.5
    moved = ensemble(x)
    assert torch.equal(out[0], moved[0]) and torch.equal(out[2], moved[2])
    assert not torch.allclose(out[1], moved[1])
    with pytest.raises(ValueError, match=r"expected inputs of 15 features .*got shape \(5, 4\)"):
        ensemble(torch.zeros(5, 4))
    with pytest.raises(ValueError, match="members must be an int >= 2"):
        OneStepEnsemble(4, 2, members=1)


def _world_model() -> DreamerRAPSWorldModel:
    return DreamerRAPSWorldModel(
        action_dim=5, stoch=STOCH, deter=DETER, rssm_hidden=8, hidden=8, observation_dim=6
    )


def test_the_exploration_actor_is_paid_the_disagreement_and_never_the_reward_head():
    torch.manual_seed(0)
    wm = _world_model()
    with torch.no_grad():  # any reward the head predicted would be NaN
        for p in wm.reward_head.parameters():
            p.fill_(math.nan)
    ensemble_loss = Plan2ExploreLoss(OneStepEnsemble(DETER + 5, STOCH, members=3, hidden=8))
    actor = make_latent_actor(wm, num_primitives=2, hidden=8, num_layers=1)
    value_loss = DreamerRAPSValueLoss(make_latent_value(wm, hidden=8, num_layers=1))
    loss = DreamerRAPSActorLoss(
        actor, wm, value_loss.target_value_network, horizon=5, gamma=0.8,
        reward_fn=ensemble_loss.intrinsic_reward,
    )  # fmt: skip
    start = TensorDict(state=torch.randn(4, STOCH), belief=torch.randn(4, DETER), batch_size=[4])
    losses, imagined = loss(start)
    assert math.isfinite(float(losses["loss_actor"]))
    losses["loss_actor"].backward()
    assert all(torch.isfinite(p.grad).all() for p in actor.parameters() if p.grad is not None)
    # the imagined rewards are the ensemble's disagreement on the imagined transitions
    expected = ensemble_loss.intrinsic_reward(
        imagined["state"], imagined["belief"], imagined["action"]
    )
    torch.testing.assert_close(imagined["reward"], expected)
    assert all(p.grad is None for p in ensemble_loss.parameters())  # the actor does not train it


def test_a_reward_free_world_model_loss_reads_no_reward_and_trains_no_reward_head():
    wm = _world_model()
    batch = TensorDict(
        {
            "observation": torch.randn(2, 5, 6),
            "action": torch.randn(2, 5, 5),
            ("next", "observation"): torch.randn(2, 5, 6),
            ("next", "terminated"): torch.zeros(2, 5, 1, dtype=torch.bool),
        },
        [2, 5],
    )  # no ("next", "reward") at all
    loss = DreamerRAPSModelLoss(wm, gamma=0.8, reward_scale=0.0)
    loss.set_keys(pixels="observation")
    out = loss(batch)
    assert float(out["loss_model_reward"]) == 0.0
    sum(v for k, v in out.items() if k.startswith("loss_")).backward()
    assert all(p.grad is None for p in wm.reward_head.parameters())
    assert all(p.grad is not None for p in wm.decoder.parameters())
    scaled = DreamerRAPSModelLoss(wm, gamma=0.8)
    scaled.set_keys(pixels="observation")
    with pytest.raises(KeyError, match="reward_scale=0 trains the model without reward"):
        scaled(batch)


# ---------------------------------------------------------------------- the recipe
dreamer = load_recipe("examples/dreamer/dreamer.py")


class _NaNReward(Transform):
    """Every reward the env returns is NaN: a loss that read one would turn NaN."""

    def _step(self, tensordict, next_tensordict):
        return next_tensordict.set("reward", torch.full_like(next_tensordict["reward"], math.nan))


def _nan_reward_env(monkeypatch):
    make_env = dreamer.make_env

    def nan_env(*args, **kwargs):
        env = make_env(*args, **kwargs)
        env.append_transform(_NaNReward())
        return env

    monkeypatch.setattr(dreamer, "make_env", nan_env)


FROM_STATE = ["--preset", "debug", "--from_pixels", "false", "--total_frames", "30"]


def _weights(run_dir, *names) -> list[torch.Tensor]:
    snapshot = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    return [w for name in names for w in snapshot[name].values() if w.is_floating_point()]


def test_the_exploration_phase_learns_from_no_task_reward(tmp_path, monkeypatch):
    _nan_reward_env(monkeypatch)
    run_dir = tmp_path / "explore"
    summary = dreamer.main(
        [*FROM_STATE, "--explore", "plan2explore", "--explore_frames", "1000",
         "--run_dir", str(run_dir)]
    )  # fmt: skip
    assert summary["updates"] > 0
    for weight in _weights(run_dir, "world_model", "explore_actor", "ensemble"):
        assert torch.isfinite(weight).all()  # not one NaN reward reached a loss
    # the control: the task phase reads the reward, and the NaN reaches the actor's logits
    with pytest.raises(RuntimeError, match="probability tensor contains either `inf`, `nan`"):
        dreamer.main([*FROM_STATE, "--run_dir", str(tmp_path / "task")])


def test_the_summary_says_where_the_task_phase_began_also_after_a_resume(tmp_path):
    argv = [*FROM_STATE, "--explore", "plan2explore", "--explore_frames", "20"]
    whole = dreamer.main([*argv, "--total_frames", "40", "--run_dir", str(tmp_path / "whole")])
    # the debug preset: 10 random calls and 2 updates, then episodes of 5 calls and 2 updates;
    # the episode that reaches 20 calls ends the phase: its updates are the task's, with the 2
    # that follow the phase change
    phase = whole["reward_free_phase"]
    assert (phase["frames"], phase["updates"]) == (20, 4)
    assert whole["updates"] - phase["updates"] == 2 + 2 * 5  # 5 episodes of the task
    assert 0 < phase["wall_clock"] < whole["wall_clock"]
    # stopped during the task phase, then resumed: the phase end comes from the snapshot
    part = dreamer.main([*argv, "--total_frames", "30", "--run_dir", str(tmp_path / "part")])
    resumed = dreamer.main(
        [*argv, "--total_frames", "40", "--run_dir", str(tmp_path / "part"), "--resume", "true"]
    )
    assert resumed["reward_free_phase"] == part["reward_free_phase"]
    assert {k: v for k, v in resumed["reward_free_phase"].items() if k != "wall_clock"} == {
        k: v for k, v in phase.items() if k != "wall_clock"
    }
    assert "reward_free_phase" not in dreamer.main(
        [*FROM_STATE, "--total_frames", "20", "--run_dir", str(tmp_path / "task")]
    )


def test_an_ensemble_of_one_is_refused_when_the_config_is_built(tmp_path):
    with pytest.raises(ValueError, match="ensemble_members must be >= 2"):
        dreamer.main([*FROM_STATE, "--ensemble_members", "1", "--run_dir", str(tmp_path / "one")])
    assert not (tmp_path / "one").exists()


def test_a_reward_free_phase_no_longer_than_the_prefill_is_refused(tmp_path):
    argv = [*FROM_STATE, "--explore", "plan2explore", "--prefill_frames", "20"]
    with pytest.raises(
        ValueError, match=r"explore_frames \(20\) must exceed prefill_frames \(20\)"
    ):
        dreamer.main([*argv, "--explore_frames", "20", "--run_dir", str(tmp_path / "none")])
    assert not (tmp_path / "none").exists()


def test_the_exploration_actor_takes_its_own_entropy_bonus_and_learning_rate():
    cfg = dreamer.DreamerConfig(suite="toy", task="lift", stoch=STOCH, deter=DETER, rssm_hidden=8,
                                hidden=8, entropy_coeff=1e-4, lr_actor=8e-5)  # fmt: skip
    world_model = DreamerRAPSWorldModel(ACTION, stoch=STOCH, deter=DETER, rssm_hidden=8, hidden=8,
                                        observation_dim=5)  # fmt: skip
    build = dict(world_model=world_model, num_primitives=None, gamma=0.99, imagination=3,
                 device=torch.device("cpu"))  # fmt: skip
    _, task_loss, _, task_optim, _ = dreamer.make_behaviour(cfg, **build)
    _, explore_loss, _, explore_optim, _ = dreamer.make_behaviour(
        cfg, **build, entropy_coeff=3e-3, lr_actor=1e-3
    )
    assert (task_loss.entropy_coeff, task_optim.param_groups[0]["lr"]) == (1e-4, 8e-5)
    assert (explore_loss.entropy_coeff, explore_optim.param_groups[0]["lr"]) == (3e-3, 1e-3)


def test_the_finetune_figure_counts_task_updates_from_the_end_of_the_reward_free_phase(tmp_path):
    import shutil
    from pathlib import Path

    benchmark = load_recipe("benchmarks/plan2explore.py")
    records = tmp_path / "drawer-close"  # the committed runs (summary, config, evaluations)
    shutil.copytree(Path(__file__).parents[1] / "results/plan2explore/drawer-close", records)
    results = benchmark.main(["finetune", "--analyse", str(records)])["results"]
    # recorded before summary.json said where the phase ended: the row at 1,000 calls has 1,100
    # updates, 100 + 5 of which are the task's (pretrain_updates, that episode's updates)
    assert [results[f"p2e-s{s}"]["reward_free_updates"] for s in range(3)] == [995] * 3
    assert [results[f"p2e-s{s}"]["first_full_success_task_updates"] for s in range(3)] == [
        205,
        305,
        305,
    ]
    assert [results[f"scratch-s{s}"]["first_full_success_task_updates"] for s in range(3)] == [
        500,
        400,
        300,
    ]
    # seed 0's untrained task actor scored during the reward-free phase: not a task-phase success
    assert results["p2e-s0"]["first_success_calls"] == 1000
    # a run that records its phase end is read from it
    summary = json.loads((records / "p2e-s1" / "summary.json").read_text())
    summary["reward_free_phase"] = {"frames": 1000, "updates": 1050, "wall_clock": 120.0}
    (records / "p2e-s1" / "summary.json").write_text(json.dumps(summary))
    again = benchmark.main(["finetune", "--analyse", str(records)])["results"]["p2e-s1"]
    assert again["reward_free_updates"] == 1050
    assert again["first_full_success_task_updates"] == 1300 - 1050
