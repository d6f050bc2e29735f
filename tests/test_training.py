"""Shared recipe pieces: evaluation, annotated frames, run log, checkpoint/resume, plot."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import StepCounter
from torchrl.envs.utils import RandomPolicy

from torchrl_raps.envs import make_env, make_library
from torchrl_raps.training import RunLog, annotate_frame, describe_action, evaluate

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).parent))
from _helpers import toy_raps  # noqa: E402


class _Scripted:
    """Always calls the same primitive: a deterministic 'policy' with known behaviour."""

    def __init__(self, action):
        self.action = action

    def __call__(self, td):
        return td.set("action", self.action.clone())


def test_evaluate_counts_success_and_primitive_usage():
    library = make_library("toy", "reach")
    env = make_env("toy", "reach", seed=0, horizon=3, library=library)
    policy = _Scripted(library.encode("lift", 0.05))
    result = evaluate(env, policy, episodes=2, max_steps=3, library=library)
    assert result.primitive_counts == {"lift": 6}
    assert result.success_rate == 0.0 and result.episodes == 2
    assert result.metrics()["eval/primitive_usage/lift"] == 1.0
    # without library=, the env's own (its PrimitiveTransform's) names the primitives
    assert evaluate(env, policy, episodes=1, max_steps=3).primitive_counts == {"lift": 3}
    raw = make_env("toy", "reach", seed=0, horizon=3, action_space="raw")
    raw_result = evaluate(raw, _Scripted(torch.zeros(7)), episodes=1, max_steps=3)
    assert raw_result.primitive_counts == {} and "eval/return" in raw_result.metrics()


class _Counting:
    """Counts the policy's calls; ``noise``: a stochastic policy (a random action each call)."""

    def __init__(self, action, noise: bool = False):
        self.action, self.noise, self.calls = action, noise, 0

    def __call__(self, td):
        self.calls += 1
        action = torch.rand_like(self.action) if self.noise else self.action.clone()
        return td.set("action", action)


@pytest.mark.parametrize(
    "fixed_reset, noise, episodes_run",
    [(True, False, 1), (False, False, 4), (True, True, 4)],
    ids=["deterministic", "random-reset", "stochastic-policy"],
)
def test_evaluate_runs_one_episode_when_every_episode_would_be_the_same(
    fixed_reset, noise, episodes_run
):
    env = toy_raps("reach", randomize=not fixed_reset)
    env.append_transform(StepCounter(max_steps=3))
    resets = []
    reset = env.base_env._reset
    env.base_env._reset = lambda td=None, **kw: resets.append(1) or reset(td, **kw)
    policy = _Counting(env.action_spec.zero(), noise=noise)
    result = evaluate(env, policy, episodes=4, max_steps=3)
    assert result.episodes == episodes_run
    # repeats_itself: two resets (and two policy calls on a fixed one); then 3 steps an episode
    assert len(resets) == 2 + episodes_run - 1
    assert policy.calls == 3 * episodes_run + (2 if fixed_reset else 0)
    # skip_repeats=False: every episode, whatever the env
    assert evaluate(env, policy, episodes=4, max_steps=3, skip_repeats=False).episodes == 4


def test_evaluate_records_annotated_frames():
    env = make_env("toy", "lift", seed=0, horizon=2, from_pixels=True)
    result = evaluate(
        env, RandomPolicy(env.action_spec), episodes=1, max_steps=2, record_frames=True
    )
    assert len(result.frames) == 3  # two primitives + the final frame
    assert result.frames[0].shape == (256, 256, 3) and result.frames[0].dtype == np.uint8


def test_annotation_writes_text_on_the_frame():
    frame = np.full((64, 64, 3), 128, dtype=np.uint8)
    a, b = annotate_frame(frame, "lift(z=+0.100)"), annotate_frame(frame, "")
    assert (a != b).any()  # the text changed pixels
    library = make_library("toy", "lift")
    assert describe_action(library, library.encode("lift", 0.1)) == "lift(z=+0.100)"


def test_checkpoint_resume_restores_models_optimizers_buffer_and_counters(tmp_path):
    model = torch.nn.Linear(3, 2)
    optim = torch.optim.Adam(model.parameters(), lr=1e-3)
    model(torch.randn(4, 3)).sum().backward()
    optim.step()
    rb = ReplayBuffer(storage=LazyTensorStorage(10))
    rb.extend(TensorDict({"x": torch.arange(5.0)}, [5]))
    run = RunLog(tmp_path / "run", logger="csv", config={"seed": 0})
    run.counters.updates, run.counters.frames, run.counters.low_level_steps = 7, 40, 900
    run.timer.seconds.update(simulation=3.0, updates=2.0)
    run.save({"model": model, "optim": optim}, rb)

    model2 = torch.nn.Linear(3, 2)
    optim2 = torch.optim.Adam(model2.parameters(), lr=1e-3)
    rb2 = ReplayBuffer(storage=LazyTensorStorage(10))
    run2 = RunLog(tmp_path / "run", logger="csv")
    assert run2.resume({"model": model2, "optim": optim2}, rb2)
    assert (run2.counters.updates, run2.counters.frames, run2.counters.low_level_steps) == (
        7,
        40,
        900,
    )
    torch.testing.assert_close(model2.weight, model.weight)
    assert optim2.state_dict()["state"][0]["step"] == optim.state_dict()["state"][0]["step"]
    assert len(rb2) == 5 and sorted(rb2[:5]["x"].tolist()) == [0, 1, 2, 3, 4]
    assert run2.wall_clock >= run.counters.wall_clock
    # the time breakdown's totals go on from the snapshot's
    assert run2.timer.seconds == {
        "simulation": 3.0,
        "updates": 2.0,
        "evaluation": 0,
        "snapshots": 0,
    }


@pytest.mark.slow
def test_evaluation_table_and_plot(tmp_path):
    for label, slope in (("raps", 0.2), ("raw", 0.05)):
        for seed in range(2):
            run = RunLog(tmp_path / f"{label}{seed}", logger="none")
            for i in range(5):
                run.counters.updates = 10 * i
                run.log_evaluation(min(1.0, slope * i + 0.01 * seed), 0.0, {})
    with (tmp_path / "raps0" / "evaluations.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["updates"]) for r in rows] == [0, 10, 20, 30, 40]
    out = tmp_path / "plot.png"
    result = subprocess.run(
        [
            sys.executable,
            str(ROOT / "examples" / "plot.py"),
            "--group",
            "raps",
            str(tmp_path / "raps0"),
            str(tmp_path / "raps1"),
            "--group",
            "raw",
            str(tmp_path / "raw0"),
            str(tmp_path / "raw1"),
            "--out",
            str(out),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    assert out.stat().st_size > 10_000


def test_confidence_intervals_are_students_t_over_seeds():
    from torchrl_raps.training import ci_half_width, mean_ci

    values = np.array([0.0, 0.5, 1.0])  # std 0.5: t(0.975, 2) = 4.303
    assert ci_half_width(values.std(ddof=1), 3) == pytest.approx(4.303 * 0.5 / np.sqrt(3))
    assert ci_half_width(0.5, 1) == 0.0
    assert ci_half_width(1.0, 100) == pytest.approx(1.96 / 10)  # many seeds: the normal's
    runs = [{"updates": np.array([0.0, 10.0]), "success_rate": np.array([v, v])} for v in values]
    grid, mean, half = mean_ci(runs, "updates", points=3)
    np.testing.assert_allclose(mean, 0.5)
    np.testing.assert_allclose(half, 4.303 * 0.5 / np.sqrt(3))


def test_the_summary_plot_draws_one_bar_per_group_and_series(tmp_path):
    from torchrl_raps.training import plot_summary

    bars = {
        "drawer-open": {"raps": [1.0, 1.0, 1.0], "raw": [0.0, 0.0, 0.0]},
        "hinge-cabinet": {"raps": [0.2, 0.4, 0.9], "raps-no-dummy": [0.0, 0.1, 0.0]},
    }
    out = plot_summary(bars, tmp_path / "summary.png", title="cpu grid")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


def test_plot_names_a_missing_run(tmp_path):
    from torchrl_raps.training import load_run

    with pytest.raises(FileNotFoundError, match="evaluations.csv not found"):
        load_run(tmp_path)


def test_the_budget_is_a_total_over_resumed_segments():
    import time

    from torchrl_raps.training import Schedule

    before = time.perf_counter()
    resumed = Schedule(100, 10, budget_minutes=1.0, frames=50, elapsed=45.0)
    assert 14.0 < resumed.deadline - before < 15.5  # 60 s in all, 45 of them spent
    assert resumed.check(60) == (True, False)
    with pytest.raises(
        ValueError, match=r"already trained 1.0 minutes, its whole --budget_minutes 1 "
    ):
        Schedule(100, 10, budget_minutes=1.0, frames=50, elapsed=60.0)
    from torchrl_raps.training import Progress

    bar = Progress(100, budget_minutes=1.0, frames=50, elapsed=45.0, disable=True)
    assert (bar.bar.total, bar.bar.n) == (60, 45)  # the bar shows the run, not the segment
    bar.close()


def test_progress_runs_over_the_budget_that_ends_the_run():
    from torchrl_raps.training import Counters, Progress

    timed = Progress(1_000_000, budget_minutes=2.0, frames=0)  # drawn on the captured stderr
    assert timed.bar.total == 120 and timed.bar.unit == "s"  # not the 1M frames it will never reach
    counters = Counters(frames=50, updates=7)
    timed.update(counters, success=0.4)
    postfix = timed.bar.postfix
    assert "success=0.40" in postfix and "updates=7" in postfix and "calls/s=" in postfix
    timed.update(Counters(frames=60, updates=8))
    assert "success=0.40" in timed.bar.postfix  # kept until the next evaluation
    timed.close()
    framed = Progress(300, budget_minutes=None, frames=100)
    assert framed.bar.total == 300 and framed.bar.n == 100
    framed.update(Counters(frames=150))
    assert framed.bar.n == 150
    framed.close()
