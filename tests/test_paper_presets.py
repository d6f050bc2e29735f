"""``--preset paper`` of each recipe gives the paper's hyperparameters, and runs (frame
stacking)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from _helpers import load_recipe

sac = sac_config = load_recipe("examples/sac/sac.py")
ppo = ppo_config = load_recipe("examples/ppo/ppo.py")
dreamer_config = load_recipe("examples/dreamer/dreamer.py")

torch.set_num_threads(1)


def test_sac_paper_preset_is_the_papers_sac_table():
    # SAC table: pixels, frame stack 4, warm-up 2500, alpha lr 1e-4, target update every 2;
    # the authors' RAD code: initial temperature 0.1, 1024 hidden units
    paper = sac_config.PRESETS["paper"]
    assert paper["from_pixels"] and paper["frame_stack"] == 4
    assert paper["init_random_frames"] == 2500 and paper["alpha_lr"] == 1e-4
    assert (
        paper["target_update_period"] == 2
        and paper["alpha_init"] == 0.1
        and paper["hidden"] == 1024
    )
    assert paper["batch_size"] == 512
    defaults = sac_config.SACConfig()
    assert (defaults.lr, defaults.tau) == (2e-4, 0.01)  # as the paper
    assert defaults.batch_size == 256  # the paper's 512 costs twice the CPU time per update


def test_ppo_paper_preset_is_the_papers_ppo_table():
    paper = ppo_config.PRESETS["paper"]
    assert paper["from_pixels"] and paper["image_size"] == 84 and paper["frame_stack"] == 4
    assert paper["workers"] == 12 and paper["frames_per_batch"] % paper["workers"] == 0
    # the paper's lr; the default's 1e-3 is this package's (drawer-open, 2 workers)
    assert paper["lr"] == 3e-4 and ppo_config.PPOConfig().lr == 1e-3


def test_dreamer_paper_preset_replays_a_third_of_an_update_per_primitive_call():
    paper = dreamer_config.PRESETS["paper"]
    calls = paper["collect_episodes"] * 5  # 5 primitive calls an episode
    assert paper["updates_per_iteration"] / calls == pytest.approx(1 / 3)
    default = dreamer_config.DreamerConfig()
    assert default.updates_per_iteration / (default.collect_episodes * 5) == 1.0  # the deviation


def test_early_exits_are_opt_in_in_every_recipe():
    for config in (sac_config.SACConfig(), ppo_config.PPOConfig()):
        assert config.tolerance is None and config.stall_window is None


def _config(run_dir: Path) -> dict:
    return json.loads((run_dir / "config.json").read_text())


@pytest.mark.slow  # a recipe run from pixels
def test_sac_paper_preset_runs_on_stacked_pixels(tmp_path):
    run_dir = tmp_path / "sac"
    summary = sac.main(
        [
            "--preset",
            "debug",
            "--preset",
            "paper",
            "--init_random_frames",
            "10",
            "--hidden",
            "32",
            "--buffer_size",
            "200",
            "--batch_size",
            "8",
            "--total_frames",
            "20",
            "--run_dir",
            str(run_dir),
        ]
    )
    config = _config(run_dir)
    assert (
        config["from_pixels"] and config["frame_stack"] == 4 and config["target_update_period"] == 2
    )
    assert summary["frames"] == 20 and summary["updates"] > 0
    assert config["encoder"] == "rad" and config["actor_update_period"] == 2
    checkpoint = torch.load(run_dir / "checkpoint.pt", weights_only=False)
    # RAD: the one encoder (and its target) is outside the loss, in its own entry
    assert not any(v.dim() == 4 for v in checkpoint["loss"].values())
    first_conv = next(
        v for k, v in checkpoint["rad"].items() if k.endswith("weight") and v.dim() == 4
    )
    assert first_conv.shape[1] == 12  # 4 RGB frames stacked as channels


@pytest.mark.slow  # a recipe run from pixels
def test_ppo_paper_preset_runs_on_stacked_84_pixel_frames(tmp_path):
    run_dir = tmp_path / "ppo"
    summary = ppo.main(
        [
            "--preset",
            "debug",
            "--preset",
            "paper",
            "--workers",
            "1",
            "--frames_per_batch",
            "20",
            "--minibatches",
            "2",
            "--epochs",
            "1",
            "--hidden",
            "32",
            "--total_frames",
            "20",
            "--run_dir",
            str(run_dir),
        ]
    )
    config = _config(run_dir)
    assert config["image_size"] == 84 and config["frame_stack"] == 4
    assert summary["frames"] == 20
