"""The default job (examples/default_job.py): both runs, the printout names the recipe,
checkpoints."""

from __future__ import annotations

from _helpers import load_recipe

default_job = load_recipe("examples/default_job.py")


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
