"""The SAC recipe (examples/sac): short runs on the toy robot and Metaworld, resume, bad config."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

from _helpers import evaluations, load_recipe, logs_but_wall_clock  # noqa: E402

sac = load_recipe("examples/sac/sac.py")


@pytest.mark.parametrize("action_space", ["raps", "raw"])
def test_debug_run_on_the_toy_robot_updates_and_evaluates(tmp_path, action_space):
    run_dir = tmp_path / action_space
    summary = sac.main(
        ["--preset", "debug", "--action_space", action_space, "--run_dir", str(run_dir)]
    )
    assert summary["frames"] == 40
    assert summary["updates"] > 0
    # RAPS: each outer step runs a whole primitive; raw: one simulator step per outer step
    assert (summary["low_level_steps"] > 40) == (action_space == "raps")
    rows = evaluations(run_dir)
    assert len(rows) >= 2 and float(rows[-1]["frames"]) == 40
    assert (run_dir / "checkpoint.pt").exists()
    assert json.loads((run_dir / "config.json").read_text())["action_space"] == action_space


def test_one_iteration_on_metaworld_with_a_video(tmp_path):
    run_dir = tmp_path / "mw"
    summary = sac.main(
        [
            "--preset",
            "debug",
            "--suite",
            "metaworld",
            "--task",
            "drawer-open",
            "--total_frames",
            "20",
            "--video",
            "true",
            "--run_dir",
            str(run_dir),
        ]
    )
    assert summary["frames"] == 20 and summary["updates"] > 0
    assert list(run_dir.rglob("*.gif")), "the evaluation video was not written"
    usage = list((run_dir / "logs").rglob("primitive_usage*"))
    assert usage, "primitive usage counts were not logged"


def test_resume_continues_from_the_saved_counters(tmp_path):
    run_dir = tmp_path / "resume"
    first = sac.main(["--preset", "debug", "--run_dir", str(run_dir)])
    second = sac.main(
        ["--preset", "debug", "--run_dir", str(run_dir), "--resume", "true", "--total_frames", "60"]
    )
    assert second["frames"] == 60  # 40 restored + 20 new, not 60 new
    assert second["updates"] > first["updates"]
    assert second["low_level_steps"] > first["low_level_steps"]
    frames = [float(r["frames"]) for r in evaluations(run_dir)]
    assert frames == sorted(frames) and frames[-1] == 60


def test_resume_before_the_random_warm_up_ends_equals_an_uninterrupted_run(tmp_path):
    # the snapshot at 20 frames is within the 30 random frames: the resumed run collects the last 10
    # of them at random too, then continues with the same draws as the uninterrupted run
    flags = ["--preset", "debug", "--init_random_frames", "30"]
    sac.main([*flags, "--run_dir", str(tmp_path / "resumed"), "--total_frames", "20"])
    sac.main(
        [*flags, "--run_dir", str(tmp_path / "resumed"), "--total_frames", "60", "--resume", "true"]
    )
    sac.main([*flags, "--run_dir", str(tmp_path / "straight"), "--total_frames", "60"])
    assert logs_but_wall_clock(tmp_path / "resumed") == logs_but_wall_clock(tmp_path / "straight")


@pytest.mark.parametrize(
    "flags, message",
    [
        (["--suite", "atari"], "unknown suite"),
        (["--task", "no-such-task"], "unknown toy task"),
        (["--budget_minutes", "-1"], "budget_minutes must be > 0"),
        (["--batch_size", "0"], "batch_size"),
        (["--action_space", "joint"], "action_space"),
    ],
)
def test_bad_config_fails_at_start(tmp_path, flags, message):
    with pytest.raises(ValueError, match=message):
        sac.main(["--preset", "debug", "--run_dir", str(tmp_path / "bad"), *flags])
    assert not (tmp_path / "bad" / "checkpoint.pt").exists()
