"""The default job (examples/default_job.py): both runs, the printout names the recipe,
checkpoints, earlier runs refused, labels."""

from __future__ import annotations

import pytest

from torchrl_raps.training.config import parse_config

from _helpers import load_recipe

default_job = load_recipe("examples/default_job.py")


@pytest.mark.slow  # two recipe processes
def test_a_short_default_job_prints_both_runs_and_keeps_best_and_last(tmp_path, capsys):
    results = default_job.main(
        [
            "--suite",
            "toy",
            "--task",
            "reach",
            "--budget_minutes",
            "0.05",
            "--run_dir",
            str(tmp_path),
            "--eval_episodes",
            "1",
            "--progress",
            "false",
            "--hidden",
            "32",
            "--batch_size",
            "16",
        ]
    )
    assert len(results["raps"]) == 1 and len(results["raw"]) == 1
    out = capsys.readouterr().out
    assert f"--loss {default_job.DEFAULT_LOSS}, --semantics {default_job.DEFAULT_SEMANTICS}" in out
    assert "last-3 mean" in out
    for action_space in ("raps", "raw"):
        run_dir = tmp_path / f"sac-{action_space}-s0"
        assert (run_dir / "checkpoint.pt").exists() and (run_dir / "best_checkpoint.pt").exists()
    raps_last3 = default_job.evaluation_summary(tmp_path / "sac-raps-s0")[2]
    if raps_last3 >= default_job.SOLVED:
        assert "NOT SOLVED: raps" not in out
        return
    # unsolved: said plainly, with the command that continues it; that command works
    assert "NOT SOLVED: raps seed 0 ended its 0.05-minute budget with a last-3 mean of" in out
    assert "to continue those runs for 0.05 more minutes" in out
    command = out.split("(--budget_minutes is a total):\n")[1].splitlines()[0].split()
    assert command[:2] == ["python", "examples/default_job.py"]
    # a total: what the longest of the runs spent (they overshoot by up to a batch), plus 0.05
    total = float(command[command.index("--budget_minutes") + 1])
    spent = max(r["wall_clock"] for r in results["raps"] + results["raw"]) / 60
    assert spent + 0.05 <= total < spent + 0.05 + 0.1
    first = {r["frames"] for r in results["raps"]}
    again = default_job.main(command[2:])
    assert again["raps"][0]["frames"] > max(first)  # resumed, not restarted
    # the two segments together trained about the total, not the total plus the first segment
    assert again["raps"][0]["wall_clock"] < total * 60 + 5


def test_earlier_runs_are_refused_before_any_run_starts(tmp_path):
    (tmp_path / "sac-raw-s0").mkdir()
    (tmp_path / "sac-raw-s0" / "config.json").write_text("{}")
    with pytest.raises(FileExistsError, match=r"sac-raw-s0 holds an earlier run .*--resume true"):
        default_job.main(["--suite", "toy", "--task", "reach", "--run_dir", str(tmp_path)])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sac-raw-s0"]  # the RAPS run not begun


def test_the_default_job_and_sac_agree_on_the_loss_and_label_each_run_by_what_applies():
    sac = load_recipe("examples/sac/sac.py")
    assert default_job.DEFAULT_LOSS == sac.SACConfig().loss
    raw_run = parse_config(sac.SACConfig, ["--preset", "raw", "--action_space", "raw"], sac.PRESETS)
    raps_run = parse_config(sac.SACConfig, ["--preset", "raps", "--loss", "hybrid"], sac.PRESETS)
    assert (sac.run_label(raw_run), sac.run_label(raps_run)) == ("sac-raw", "sac-raps-hybrid")
