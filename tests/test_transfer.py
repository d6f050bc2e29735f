"""Cross-robot transfer (issue 21, ``examples/transfer.py``): a SAC checkpoint trained on one
Robosuite arm evaluated unchanged on others, and its refusals."""

from __future__ import annotations

import json

import pytest
import torch

from _helpers import load_recipe

sac = load_recipe("examples/sac/sac.py")
transfer = load_recipe("examples/transfer.py")

LIFT = ["--preset", "debug", "--suite", "robosuite", "--task", "Lift", "--total_frames", "20"]


@pytest.fixture(scope="module")
def panda_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("transfer") / "panda"
    sac.main([*LIFT, "--run_dir", str(run_dir)])
    return run_dir


@pytest.mark.slow  # Robosuite: a short training run and three arms
def test_a_panda_checkpoint_acts_unchanged_on_other_arms(panda_run):
    rows = transfer.main(["--run_dir", str(panda_run), "--eval_robots", "UR5e", "Jaco",
                          "--episodes", "2"])  # fmt: skip
    assert [robot for robot, _ in rows] == ["Panda", "UR5e", "Jaco"]  # the trained arm first
    assert all(0.0 <= rate <= 1.0 for _, rate in rows)
    table = (panda_run / "transfer.md").read_text()
    assert "| Panda (trained) |" in table and "| Jaco |" in table
    # the policy that acted is the checkpoint's: its actor's weights are the saved ones
    cfg = transfer.load_config(panda_run)
    env = transfer.build_env(cfg, "Panda", seed=0)
    _, loss, *_ = sac.make_agent(cfg, env)
    env.close()
    saved = torch.load(panda_run / "checkpoint.pt", weights_only=False)["loss"]
    fresh = loss.state_dict()
    assert any(not torch.equal(saved[k], fresh[k]) for k in fresh if "actor" in k)


@pytest.mark.slow  # Robosuite
def test_an_unknown_arm_or_a_checkpoint_that_does_not_fit_is_refused_before_any_step(
    panda_run, tmp_path
):
    with pytest.raises(ValueError, match=r"unknown robots \['R2D2'\]; Robosuite's arms: \['Panda'"):
        transfer.main(["--run_dir", str(panda_run), "--eval_robots", "R2D2"])
    # the same checkpoint, claimed by a run whose library has no go_to_pose: its args do not fit
    other = tmp_path / "claimed"
    other.mkdir()
    config = json.loads((panda_run / "config.json").read_text())
    (other / "config.json").write_text(json.dumps({**config, "drop_primitives": ["go_to_pose"]}))
    (other / "checkpoint.pt").write_bytes((panda_run / "checkpoint.pt").read_bytes())
    with pytest.raises(ValueError, match=r"checkpoint.pt does not fit the env .*'library'"):
        transfer.main(["--run_dir", str(other), "--eval_robots", "UR5e"])
    assert not (other / "transfer.md").exists()
    metaworld = tmp_path / "mw"
    metaworld.mkdir()
    elsewhere = {**config, "suite": "metaworld", "task": "drawer-open", "robot": None}
    (metaworld / "config.json").write_text(json.dumps(elsewhere))
    with pytest.raises(ValueError, match="transfer is across Robosuite arms"):
        transfer.main(["--run_dir", str(metaworld)])
