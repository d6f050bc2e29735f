"""The SAC recipe (examples/sac): short runs on the toy robot and Metaworld, resume, the run
directory, loggers and labels."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from torchrl_raps.training.config import parse_config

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
    # the wall-clock's breakdown, in summary.json as in the returned summary
    time = json.loads((run_dir / "summary.json").read_text())["time"]
    assert list(time) == ["simulation", "updates", "evaluation", "snapshots", "other"]
    assert all(part["seconds"] >= 0 for part in time.values())
    total = sum(part["seconds"] for part in time.values())
    assert total == pytest.approx(summary["wall_clock"], rel=0.01)
    assert sum(part["share"] for part in time.values()) == pytest.approx(1.0, rel=0.01)
    assert time["simulation"]["seconds"] > 0 and time["updates"]["seconds"] > 0


@pytest.mark.slow  # Metaworld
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


@pytest.mark.slow  # Robosuite
def test_a_robosuite_run_on_another_arm(tmp_path, monkeypatch):
    built = []
    make_env = sac.make_env
    monkeypatch.setattr(
        sac, "make_env", lambda *a, **k: built.append(make_env(*a, **k)) or built[-1]
    )
    run_dir = tmp_path / "ur5e"
    flags = ["--suite", "robosuite", "--task", "Lift", "--robot", "UR5e", "--total_frames", "20"]
    summary = sac.main(["--preset", "debug", *flags, "--run_dir", str(run_dir)])
    assert summary["frames"] == 20 and summary["low_level_steps"] > 20
    assert {env.base_env.robot for env in built} == {"UR5e"}  # the train and the eval env
    assert json.loads((run_dir / "config.json").read_text())["robot"] == "UR5e"


@pytest.mark.slow  # two or three recipe runs
def test_resume_continues_from_the_saved_counters(tmp_path):
    run_dir = tmp_path / "resume"
    first = sac.main(["--preset", "debug", "--run_dir", str(run_dir)])
    second = sac.main(
        ["--preset", "debug", "--run_dir", str(run_dir), "--resume", "true", "--total_frames", "60"]
    )
    assert second["frames"] == 60  # 40 restored + 20 new, not 60 new
    assert second["updates"] > first["updates"]
    assert second["low_level_steps"] > first["low_level_steps"]
    # the time breakdown adds the new segment to the restored totals
    assert second["time"]["updates"]["seconds"] > first["time"]["updates"]["seconds"]
    frames = [float(r["frames"]) for r in evaluations(run_dir)]
    assert frames == sorted(frames) and frames[-1] == 60


@pytest.mark.slow  # two or three recipe runs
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


def test_a_fresh_run_refuses_a_directory_that_holds_an_earlier_run(tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    earlier = "updates,low_level_steps,frames,wall_clock,success_rate,return\n0,0,0,1.0,0.5,0.0\n"
    (run_dir / "evaluations.csv").write_text(earlier)
    (run_dir / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError) as refused:
        sac.main(["--preset", "debug", "--run_dir", str(run_dir)])
    message = str(refused.value)
    assert str(run_dir) in message and "evaluations.csv" in message
    assert "--resume true" in message and "--overwrite true" in message
    assert (run_dir / "evaluations.csv").read_text() == earlier  # nothing written
    assert sorted(p.name for p in run_dir.iterdir()) == ["evaluations.csv", "notes.txt"]

    summary = sac.main(["--preset", "debug", "--run_dir", str(run_dir), "--overwrite", "true"])
    rows = evaluations(run_dir)
    assert float(rows[-1]["frames"]) == summary["frames"] == 40
    assert float(rows[0]["frames"]) == 10  # the earlier run's row is gone, not appended to
    assert (run_dir / "notes.txt").read_text() == "mine"  # only the run's own files are deleted


def test_a_start_that_fails_leaves_no_run_directory(tmp_path, monkeypatch):
    def broken_env(*args, **kwargs):
        raise RuntimeError("the simulator did not start")

    monkeypatch.setattr(sac, "make_env", broken_env)
    run_dir = tmp_path / "run"
    with pytest.raises(RuntimeError, match="the simulator did not start"):
        sac.main(["--preset", "debug", "--run_dir", str(run_dir)])
    assert not run_dir.exists()


@pytest.mark.parametrize("logger, extra", [("tensorboard", "tensorboard"), ("wandb", "wandb")])
def test_a_logger_whose_package_is_missing_fails_at_config_time(
    tmp_path, monkeypatch, logger, extra
):
    monkeypatch.setitem(sys.modules, extra, None)  # hidden: importing it raises ImportError
    run_dir = tmp_path / "run"
    with pytest.raises(ImportError) as missing:
        sac.main(["--preset", "debug", "--logger", logger, "--run_dir", str(run_dir)])
    assert f'pip install -e ".[{extra}]"' in str(missing.value)
    assert not run_dir.exists()


def test_each_run_is_labelled_by_what_applies():
    def label(*flags):
        return sac.run_label(
            parse_config(sac.SACConfig, ["--preset", "debug", *flags], sac.PRESETS)
        )

    assert label() == "sac-raps-hybrid"
    assert label("--loss", "relaxed") == "sac-raps-relaxed"
    assert label("--action_space", "raw") == "sac-raw"  # no primitives: no loss to choose
