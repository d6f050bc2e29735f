"""Kill and resume (issue 12): one consistent snapshot, written atomically and verified on load;
config checks on resume; CSV logs without duplicated or missing rows; recipe determinism.

The kill tests run ``examples/sac/sac.py --preset debug`` in a subprocess that SIGKILLs itself at
a named point (``TORCHRL_RAPS_TEST_KILL``, see :func:`torchrl_raps.training.checkpoint.kill_point`),
resume it, and compare the result with an uninterrupted run of the same seed.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, ReplayBuffer

from torchrl_raps.training import CheckpointError, RunLog, compare_configs, read_snapshot

ROOT = Path(__file__).resolve().parents[1]
SAC = ROOT / "examples" / "sac" / "sac.py"
from _helpers import evaluations, load_recipe  # noqa: E402

sac = load_recipe("examples/sac/sac.py")

#: 60 frames in batches of 10: evaluations (and snapshots) at 10, 20, 40 and 60 frames.
RUN = ["--preset", "debug", "--total_frames", "60"]
EVAL_FRAMES = [10, 20, 40, 60]


def _run(run_dir: Path, *flags: str, kill: str | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("TORCHRL_RAPS_TEST_KILL", None)
    if kill is not None:
        env["TORCHRL_RAPS_TEST_KILL"] = kill
    return subprocess.run(
        [sys.executable, str(SAC), *RUN, "--run_dir", str(run_dir), *flags],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def _scalars(run_dir: Path) -> dict[str, list[list[str]]]:
    """Every scalar the CSV logger wrote, ``{name: [[step, value], ...]}``."""
    (logs,) = (run_dir / "logs").iterdir()
    root = logs / "scalars"
    return {
        p.relative_to(root).as_posix(): [line.split(",") for line in p.read_text().splitlines()]
        for p in sorted(root.rglob("*.csv"))
    }


def _without_wall_clock(run_dir: Path) -> tuple[dict, list[dict]]:
    scalars = {k: v for k, v in _scalars(run_dir).items() if k != "counters/wall_clock.csv"}
    rows = [{k: v for k, v in row.items() if k != "wall_clock"} for row in evaluations(run_dir)]
    return scalars, rows


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted 60-frame run."""
    run_dir = tmp_path_factory.mktemp("reference") / "run"
    result = _run(run_dir)
    assert result.returncode == 0, result.stderr[-3000:]
    return run_dir


# ---------------------------------------------------------------------- kill and resume
@pytest.mark.parametrize(
    "point, resumed_from",
    [
        # the 35th env step (train 1-10, eval 11-15, train 16-25, eval 26-30): mid-batch and
        # mid-episode
        ("env:step@35", 20),
        ("counters@3", 20),  # after the third batch's logs (30 frames), between two snapshots
        ("save:begin@3", 20),  # between the evaluation row at 40 frames and its snapshot
        ("save:state@3", 20),  # mid-checkpoint: state.pt written, replay buffer not
        ("save:buffer@3", 20),  # mid-checkpoint: replay buffer written, manifest not committed
        (
            "save:commit@3",
            40,
        ),  # right after the snapshot at 40 is committed (old one not removed yet)
    ],
)
@pytest.mark.slow  # recipe subprocesses (the reference run)
def test_killed_run_resumes_as_if_uninterrupted(tmp_path, reference, point, resumed_from):
    run_dir = tmp_path / "run"
    killed = _run(run_dir, kill=point)
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-3000:]
    # the kill left a whole snapshot: the last committed one, verified file by file
    snapshot = read_snapshot(run_dir)
    assert snapshot is not None and snapshot.manifest["counters"]["frames"] == resumed_from
    assert snapshot.manifest["replay_buffer_len"] == resumed_from

    resumed = _run(run_dir, "--resume", "true")
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    record = json.loads((run_dir / "resumes.jsonl").read_text().splitlines()[-1])
    assert record["counters"]["frames"] == resumed_from
    assert set(record["overrides"]) == {"resume"}

    # counters continue; the buffer holds one transition per frame
    snapshot = read_snapshot(run_dir)
    assert (
        snapshot.manifest["counters"]["frames"] == 60
        and snapshot.manifest["counters"]["updates"] == 12
    )
    buffer = ReplayBuffer(storage=LazyTensorStorage(100_000))
    buffer.loads(snapshot.buffer_path)
    assert len(buffer) == 60
    assert [p.name for p in (run_dir / "snapshots").iterdir()] == [snapshot.directory.name]

    # the CSV logs: no duplicated or missing rows
    assert [int(r["frames"]) for r in evaluations(run_dir)] == EVAL_FRAMES
    frames = _scalars(run_dir)["counters/frames.csv"]
    assert [int(step) for step, _ in frames] == list(range(2, 13, 2))  # step = updates, 2 per batch
    assert [float(value) for _, value in frames] == list(range(10, 61, 10))

    # and the same losses, primitive usage and evaluations as the uninterrupted run, to the bit
    assert _without_wall_clock(run_dir) == _without_wall_clock(reference)


# ---------------------------------------------------------------------- damaged snapshots
def _small_run(run_dir: Path):
    torch.manual_seed(0)
    model = torch.nn.Linear(3, 2)
    optim = torch.optim.Adam(model.parameters(), lr=1e-3)
    model(torch.randn(4, 3)).sum().backward()
    optim.step()
    buffer = ReplayBuffer(storage=LazyTensorStorage(100))
    buffer.extend(TensorDict({"x": torch.arange(50.0)}, [50]))
    return model, optim, buffer


def _truncate(path: Path) -> None:
    with path.open("r+b") as f:
        f.truncate(path.stat().st_size // 2)


def _flip_byte(path: Path) -> None:
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    path.write_bytes(bytes(data))


@pytest.mark.parametrize(
    "file, damage, message",
    [
        ("replay_buffer/storage/x.memmap", _truncate, "truncated"),
        ("replay_buffer/storage/x.memmap", _flip_byte, "corrupted"),
        ("state.pt", _flip_byte, "corrupted"),
        ("state.pt", _truncate, "truncated"),
        ("replay_buffer/writer/metadata.json", Path.unlink, "missing"),
    ],
)
def test_a_damaged_snapshot_file_is_named_and_nothing_is_loaded(tmp_path, file, damage, message):
    model, optim, buffer = _small_run(tmp_path)
    run = RunLog(tmp_path / "run", logger="none", config={"seed": 0})
    run.save({"model": model, "optim": optim}, buffer)
    (directory,) = (tmp_path / "run" / "snapshots").iterdir()
    damage(directory / file)

    model2 = torch.nn.Linear(3, 2)
    before = model2.weight.detach().clone()
    buffer2 = ReplayBuffer(storage=LazyTensorStorage(100))
    with pytest.raises(CheckpointError, match=f"{directory / file}.*{message}"):
        RunLog(tmp_path / "run", logger="none").resume({"model": model2}, buffer2)
    torch.testing.assert_close(model2.weight.detach(), before)  # never half-loaded
    assert len(buffer2) == 0


def test_an_unreadable_manifest_or_a_legacy_checkpoint_is_an_error(tmp_path):
    model, _, buffer = _small_run(tmp_path)
    RunLog(tmp_path / "run", logger="none").save({"model": model}, buffer)
    (tmp_path / "run" / "checkpoint.json").write_text(
        '{"format": "torchrl_raps.checkpoint/1", "files": '
    )
    with pytest.raises(CheckpointError, match="checkpoint.json: unreadable manifest"):
        RunLog(tmp_path / "run", logger="none").resume({"model": model})
    legacy = tmp_path / "legacy"
    legacy.mkdir()
    torch.save({"model": model.state_dict()}, legacy / "checkpoint.pt")
    with pytest.raises(CheckpointError, match="has no manifest"):
        RunLog(legacy, logger="none").resume({"model": model})


@pytest.mark.slow  # recipe subprocesses (the reference run)
def test_a_truncated_replay_file_stops_the_sac_recipe(tmp_path, reference):
    run_dir = tmp_path / "run"
    shutil.copytree(reference, run_dir)
    (directory,) = (run_dir / "snapshots").iterdir()
    largest = max((directory / "replay_buffer").rglob("*.memmap"), key=lambda p: p.stat().st_size)
    _truncate(largest)
    with pytest.raises(CheckpointError, match=f"{largest}.*truncated"):
        sac.main([*RUN, "--run_dir", str(run_dir), "--resume", "true", "--total_frames", "70"])


def test_resume_restores_rng_and_cuts_the_logs_back(tmp_path):
    model, optim, buffer = _small_run(tmp_path)
    run = RunLog(tmp_path / "run", logger="csv", config={"seed": 0})
    run.log({"loss": 1.0}, step=1)
    run.log_evaluation(0.5, 1.0, {})
    run.save({"model": model, "optim": optim}, buffer)
    expected = torch.rand(3)  # what the run draws next
    run.log({"loss": 2.0}, step=2)  # rows after the snapshot, to be cut
    run.log_evaluation(0.7, 1.0, {})

    run2 = RunLog(tmp_path / "run", logger="csv", config={"seed": 0, "resume": True})
    torch.rand(100)  # building models, envs, ... draws numbers before resume
    assert run2.resume(
        {"model": torch.nn.Linear(3, 2), "optim": optim},
        ReplayBuffer(storage=LazyTensorStorage(100)),
    )
    torch.testing.assert_close(torch.rand(3), expected)
    assert [r["success_rate"] for r in evaluations(tmp_path / "run")] == ["0.5"]
    assert _scalars(tmp_path / "run")["loss.csv"] == [["1", "1.0"]]


# ---------------------------------------------------------------------- config on resume
@pytest.mark.slow  # recipe subprocesses (the reference run)
def test_resume_with_a_run_field_changed_is_refused_with_each_field(tmp_path, reference):
    run_dir = tmp_path / "run"
    shutil.copytree(reference, run_dir)
    config = (run_dir / "config.json").read_text()
    with pytest.raises(ValueError, match=r"lr: saved 0.0002, new 0.01"):
        sac.main([*RUN, "--run_dir", str(run_dir), "--resume", "true", "--lr", "0.01"])
    with pytest.raises(ValueError) as error:
        sac.main(
            [
                *RUN,
                "--run_dir",
                str(run_dir),
                "--resume",
                "true",
                "--task",
                "lift",
                "--hidden",
                "64",
            ]
        )
    message = str(error.value)
    assert "changes 2 field(s)" in message and str(run_dir) in message
    assert "hidden: saved 32, new 64" in message and "task: saved 'reach', new 'lift'" in message
    assert "total_frames" in message  # the fields that may change are named too
    assert (run_dir / "config.json").read_text() == config and not (
        run_dir / "resumes.jsonl"
    ).exists()
    assert json.loads((run_dir / "checkpoint.json").read_text())["sequence"] == 4  # no new snapshot


@pytest.mark.slow  # recipe subprocesses (the reference run)
def test_resume_applies_and_records_the_fields_that_may_change(tmp_path, reference):
    run_dir = tmp_path / "run"
    shutil.copytree(reference, run_dir)
    summary = sac.main(
        [
            *RUN,
            "--run_dir",
            str(run_dir),
            "--resume",
            "true",
            "--total_frames",
            "80",
            "--eval_every",
            "10",
            "--budget_minutes",
            "30",
        ]
    )
    assert summary["frames"] == 80
    assert [int(r["frames"]) for r in evaluations(run_dir)] == [
        *EVAL_FRAMES,
        70,
        80,
    ]  # every 10 frames now
    (record,) = [json.loads(line) for line in (run_dir / "resumes.jsonl").read_text().splitlines()]
    assert record["overrides"]["total_frames"] == {"saved": 60, "new": 80}
    assert record["overrides"]["eval_every"] == {"saved": 20, "new": 10}
    config = json.loads((run_dir / "config.json").read_text())
    assert config["total_frames"] == 60 and config["eval_every"] == 20  # the original ...
    assert config["overrides"] == {  # ... plus the overrides (the copied run's run_dir moved too)
        "total_frames": 80,
        "eval_every": 10,
        "budget_minutes": 30.0,
        "resume": True,
        "run_dir": str(run_dir),
    }


def test_a_run_started_with_overwrite_resumes_without_it(tmp_path, reference):
    run_dir = tmp_path / "run"
    shutil.copytree(reference, run_dir)
    config = json.loads((run_dir / "config.json").read_text())
    (run_dir / "config.json").write_text(json.dumps({**config, "overwrite": True}))
    manifest = json.loads((run_dir / "checkpoint.json").read_text())
    manifest["config"]["overwrite"] = True  # as if the run had started with --overwrite true
    (run_dir / "checkpoint.json").write_text(json.dumps(manifest))
    summary = sac.main(
        [*RUN, "--run_dir", str(run_dir), "--resume", "true", "--total_frames", "80"]
    )
    assert summary["frames"] == 80
    (record,) = [json.loads(line) for line in (run_dir / "resumes.jsonl").read_text().splitlines()]
    assert record["overrides"]["overwrite"] == {"saved": True, "new": False}


def test_compare_configs_lists_absent_fields_and_accepts_may_change_ones():
    assert compare_configs({"seed": 0, "total_frames": 10}, {"seed": 0, "total_frames": 20}) == {
        "total_frames": {"saved": 10, "new": 20}
    }
    with pytest.raises(ValueError, match=r"depth: saved \(absent\), new 3"):
        compare_configs({"seed": 0}, {"seed": 0, "depth": 3})


# ---------------------------------------------------------------------- determinism (item 1)
@pytest.mark.slow  # three recipe runs
def test_the_sac_recipe_is_deterministic_on_cpu(tmp_path):
    runs = {}
    for name, seed in (("a", 0), ("b", 0), ("other_seed", 1)):
        sac.main(["--preset", "debug", "--run_dir", str(tmp_path / name), "--seed", str(seed)])
        runs[name] = _without_wall_clock(tmp_path / name)
    assert runs["a"] == runs["b"]  # losses, primitive usage, counters, evaluations: bit for bit
    assert runs["a"][0]["losses/loss_qvalue.csv"] != runs["other_seed"][0]["losses/loss_qvalue.csv"]
