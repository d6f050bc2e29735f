"""The reproduction grid runner (issue 20, ``examples/reproduce.py``): its outputs, its resuming,
its failure records, its refusals and the command line of every cell.

The slow tests run the ``smoke`` grid (``sac.py --preset debug`` on the toy robot, 4 cells) in
subprocesses; the kill test makes a cell SIGKILL itself (``TORCHRL_RAPS_TEST_KILL``, as
tests/test_resume.py does) and compares the resumed cell with the smoke grid's uninterrupted one.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from _helpers import evaluations, load_recipe

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / "examples" / "reproduce.py"
reproduce = load_recipe("examples/reproduce.py")

SMOKE_ROWS = {("sac-hybrid", "raps", "toy/reach"), ("sac-hybrid", "raw", "toy/reach")}
SMOKE_CELLS = [
    f"sac-hybrid-{space}-toy-reach-s{seed}" for space in ("raps", "raw") for seed in (0, 1)
]


def _grid(results: Path, *flags: str, kill: str | None = None) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    env.pop("TORCHRL_RAPS_TEST_KILL", None)
    if kill is not None:  # inherited by the cells: each SIGKILLs itself at that point
        env["TORCHRL_RAPS_TEST_KILL"] = kill
    return subprocess.run(
        [sys.executable, str(SCRIPT), "--grid", "smoke", "--results_dir", str(results), *flags],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )


def _table_rows(table: Path) -> dict[tuple[str, str, str], list[str]]:
    """``table.md``'s data rows, keyed by (learner, action space, task)."""
    return _table_rows_of(table.read_text())


def _table_rows_of(text: str) -> dict[tuple[str, str, str], list[str]]:
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("|") and cells[0] in reproduce.LEARNERS:
            rows[tuple(cells[:3])] = cells[3:]
    return rows


def _mean(text: str) -> float:
    """``"0.5 ± 0.1"`` -> 0.5, ``"5,425 ± 12"`` -> 5425.0, ``"213 (1/2)"`` -> 213.0 (raises on
    "-", "never" or anything else that is not a number)."""
    return float(text.split("±")[0].split("(")[0].replace(",", ""))


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """The smoke grid, run once to the end."""
    results = tmp_path_factory.mktemp("results")
    run = _grid(results)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    return results / "smoke", run


# ---------------------------------------------------------------------- outputs
@pytest.mark.slow  # 4 recipe subprocesses, ~40 s on one core
def test_smoke_grid_writes_the_table_the_plots_and_the_manifest(smoke):
    out, run = smoke
    for name in SMOKE_CELLS:  # a progress line at each cell's start and end
        assert f"start {name} (fresh)" in run.stdout
        assert f"end {name}: last-3 " in run.stdout
    assert "ETA <= " in run.stdout

    rows = _table_rows(out / "table.md")
    assert set(rows) == SMOKE_ROWS  # one row per (learner, action space, task)
    for (_, space, _), row in rows.items():
        seeds, last3, first, updates, frames, low_level, distinct, calls = row
        assert seeds == "2/2"
        if space == "raps":  # the last evaluations' primitives: 1 to 5 a 5-call episode
            assert 1 <= _mean(distinct) <= 5 and calls.endswith("%")
            shares = [float(part.rsplit(" ", 1)[1].rstrip("%")) for part in calls.split(", ")]
            assert sum(shares) == pytest.approx(100, abs=len(shares))  # rounded to whole %
        else:
            assert (distinct, calls) == ("-", "-")
        assert 0.0 <= _mean(last3) <= 1.0
        assert first == "never" or _mean(first) > 0
        # sac.py --preset debug: 40 outer steps, 2 updates per batch of 10 after 10 random steps
        assert (_mean(updates), _mean(frames)) == (8, 40)
        assert _mean(low_level) > 40 if space == "raps" else _mean(low_level) == 40

    plots = sorted(p.name for p in (out / "plots").iterdir())
    assert plots == ["sac-hybrid-toy-reach.png", "summary.png"]  # per task, and the summary
    for plot in plots:
        assert (out / "plots" / plot).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    manifest = json.loads((out / "manifest.json").read_text())
    assert len(manifest["commit"]) == 40
    assert manifest["sessions"][0]["commit"] == manifest["commit"]
    for record in manifest["cells"].values():  # which code each cell's segments ran
        assert record["commits"] == [manifest["commit"]]
    assert manifest["machine"]["cores"] == os.cpu_count() and manifest["machine"]["cpu"]
    assert set(manifest["versions"]) == {"torch", "torchrl", "tensordict", "mujoco", "numpy"}
    assert all(manifest["versions"].values())
    (session,) = manifest["sessions"]
    assert session["start"] <= session["end"]
    assert sorted(manifest["cells"]) == sorted(SMOKE_CELLS)
    for record in manifest["cells"].values():
        assert record["status"] == "done" and record["exit_status"] == 0
        assert 50 < record["peak_rss_mb"] < 3000  # the 3 GB a cell


@pytest.mark.slow  # uses the smoke grid
def test_a_second_run_finds_every_cell_done_and_runs_nothing(smoke):
    out, _ = smoke
    before = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*") if p.is_file()}
    again = _grid(out.parent)
    assert again.returncode == 0, again.stderr[-3000:]
    for name in SMOKE_CELLS:
        assert f"done {name}: last-3 " in again.stdout
    assert "start " not in again.stdout and "4 cells, 0 to run" in again.stdout
    # no recipe ran: not one file of a cell was written or added
    after = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*") if p.is_file()}
    assert after == before
    assert len(json.loads((out / "manifest.json").read_text())["sessions"]) == 2


@pytest.mark.slow  # uses the smoke grid
def test_report_writes_the_table_of_the_done_cells_beside_a_live_runner_and_runs_nothing(
    smoke, tmp_path
):
    import fcntl
    import shutil

    out = tmp_path / "smoke"
    shutil.copytree(smoke[0], out)
    table = (out / "table.md").read_text()
    (out / "table.md").unlink()
    shutil.rmtree(out / "plots")
    # one cell not done: its row counts the seeds done and its means are the done seed's
    shutil.rmtree(out / "cells" / "sac-hybrid-raw-toy-reach-s1")
    manifest = (out / "manifest.json").read_bytes()
    before = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*") if p.is_file()}
    with (out / "runner.lock").open("a+") as held:  # as a live runner holds it
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        run = _grid(tmp_path, "--report", "true")
    assert run.returncode == 0, run.stderr[-3000:]
    assert "3 of 4 cells done" in run.stdout and "start " not in run.stdout
    rows, full = _table_rows(out / "table.md"), _table_rows_of(table)
    assert rows[("sac-hybrid", "raps", "toy/reach")] == full[("sac-hybrid", "raps", "toy/reach")]
    assert rows[("sac-hybrid", "raw", "toy/reach")][0] == "1/2"
    assert sorted(p.name for p in (out / "plots").iterdir()) == [
        "sac-hybrid-toy-reach.png",
        "summary.png",
    ]
    assert (out / "manifest.json").read_bytes() == manifest  # the runner's record untouched
    after = {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("*") if p.is_file()}
    assert after == before


# ---------------------------------------------------------------------- kill, failure, resume
@pytest.mark.slow  # 3 runner and 2 recipe subprocesses
def test_a_killed_cell_is_recorded_then_resumes_as_if_uninterrupted(tmp_path, smoke):
    one_cell = ["--action_spaces", "raps", "--seeds", "0"]
    cell_dir = tmp_path / "smoke" / "cells" / "sac-hybrid-raps-toy-reach-s0"
    # the cell SIGKILLs itself after its third batch (30 frames; its last snapshot is at 20)
    killed = _grid(tmp_path, *one_cell, kill="counters@3")
    assert killed.returncode == 1, killed.stderr[-3000:]
    failure = json.loads((cell_dir / "failed.json").read_text())
    assert failure["exit_status"] == -signal.SIGKILL and failure["stderr_tail"]
    assert "FAILED sac-hybrid-raps-toy-reach-s0, exit status -9" in killed.stdout
    assert not (cell_dir / "run" / "summary.json").exists()
    assert _table_rows(tmp_path / "smoke" / "table.md")[("sac-hybrid", "raps", "toy/reach")][0] == (
        "0/1, 1 failed"
    )

    # without --rerun_failed it is reported again, not rerun
    again = _grid(tmp_path, *one_cell)
    assert again.returncode == 1 and "start " not in again.stdout
    assert "FAILED sac-hybrid-raps-toy-reach-s0 (exit status -9)" in again.stdout

    rerun = _grid(tmp_path, *one_cell, "--rerun_failed", "true")
    assert rerun.returncode == 0, (
        rerun.stdout[-3000:] + (cell_dir / "stderr.log").read_text()[-3000:]
    )
    assert "start sac-hybrid-raps-toy-reach-s0 (resumed at " in rerun.stdout
    assert not (cell_dir / "failed.json").exists()
    record = json.loads((cell_dir / "run" / "resumes.jsonl").read_text().splitlines()[-1])
    assert record["counters"]["frames"] == 20  # from the last snapshot, not from scratch

    def but_wall_clock(run_dir: Path) -> list[dict]:
        return [{k: v for k, v in r.items() if k != "wall_clock"} for r in evaluations(run_dir)]

    reference = smoke[0] / "cells" / "sac-hybrid-raps-toy-reach-s0" / "run"
    assert but_wall_clock(cell_dir / "run") == but_wall_clock(reference)
    summary = json.loads((cell_dir / "run" / "summary.json").read_text())
    expected = json.loads((reference / "summary.json").read_text())
    for key in ("frames", "updates", "low_level_steps", "success_rate"):
        assert summary[key] == expected[key]


@pytest.mark.slow  # a runner and its cells as subprocesses
def test_a_terminated_runner_stops_its_cells_and_keeps_the_finished_ones_records(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    runner = subprocess.Popen(
        [sys.executable, str(SCRIPT), "--grid", "smoke", "--results_dir", str(tmp_path),
         "--workers", "1"],
        env=env, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    for line in runner.stdout:  # the first cell's end line: one cell done, the next one started
        if "] end " in line:
            break
    time.sleep(3)  # the second cell mid-run (a smoke cell takes ~10 s)
    runner.send_signal(signal.SIGTERM)
    assert runner.wait(timeout=120) != 0
    out = tmp_path / "smoke"
    manifest = json.loads((out / "manifest.json").read_text())
    (session,) = manifest["sessions"]
    assert session["interrupted"] and session["cell_seconds"] > 0
    # one worker, never idle: the killed cell's time counts as a cell's, not as the runner's
    assert 0.9 < session["cell_share_of_slots"] <= 1.0
    done = [name for name, record in manifest["cells"].items() if record["status"] == "done"]
    assert done == [SMOKE_CELLS[0]] and manifest["cells"][done[0]]["peak_rss_mb"] > 50
    # the cell that was running was killed with the runner: nothing writes to its run any more
    second = out / "cells" / SMOKE_CELLS[1] / "run"
    before = {p: p.stat().st_mtime_ns for p in second.rglob("*") if p.is_file()}
    time.sleep(3)
    assert {p: p.stat().st_mtime_ns for p in second.rglob("*") if p.is_file()} == before
    # a fresh clone of a commit that holds these results: what .gitignore keeps out is not there
    dropped = _drop_what_git_ignores(tmp_path)
    assert any("snapshots" in p.parts for p in dropped), dropped
    done_summary = out / "cells" / SMOKE_CELLS[0] / "run" / "summary.json"
    summary_written = done_summary.stat().st_mtime_ns
    again = _grid(tmp_path, "--workers", "1")  # and the next runner finishes the grid
    assert again.returncode == 0, again.stdout[-2000:]
    assert f"done {SMOKE_CELLS[0]}" in again.stdout
    # the cell that was mid-way has no snapshot in the clone (nor did it have one if it was
    # killed before its first): it starts over
    started = next(line for line in again.stdout.splitlines() if SMOKE_CELLS[1] in line)
    assert started in (f"start {SMOKE_CELLS[1]} (no snapshot: from the start)",
                       f"start {SMOKE_CELLS[1]} (fresh)"), started  # fmt: skip
    assert done_summary.stat().st_mtime_ns == summary_written  # done in the clone: not rerun


def _drop_what_git_ignores(root: Path) -> list[Path]:
    """Delete the files under ``root`` (a results dir) that the repo's .gitignore keeps out of
    git, as if ``root`` were the clone's ``results/``; return them."""
    files = [p for p in root.rglob("*") if p.is_file()]
    names = "\n".join(f"results/{p.relative_to(root)}" for p in files)
    check = subprocess.run(
        ["git", "-C", str(ROOT), "check-ignore", "--no-index", "--stdin"],
        input=names, capture_output=True, text=True,
    )  # fmt: skip
    ignored = {root / line.removeprefix("results/") for line in check.stdout.splitlines()}
    for path in ignored:
        path.unlink()
    return sorted(ignored)


# ---------------------------------------------------------------------- bad input, refusals
@pytest.mark.parametrize(
    "argv, choices",
    [
        (["--grid", "nope"], "'smoke', 'cpu', 'algorithms', 'paper'"),
        (["--grid", "smoke", "--learners", "nope"], "'sac-hybrid', 'sac-relaxed', 'ppo'"),
        (["--grid", "smoke", "--action_spaces", "nope"], "'raps', 'raw', 'raps-no-dummy'"),
    ],
)
def test_an_unknown_grid_learner_or_action_space_fails_with_the_choices(capsys, argv, choices):
    with pytest.raises(SystemExit) as exit_:
        reproduce.main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'nope'" in err and choices in err


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["--tasks", "drawer-close"],
            "--grid smoke has no tasks ['drawer-close']; valid: ['reach']",
        ),
        (["--learners", "ppo"], "--grid smoke has no learners ['ppo']; valid: ['sac-hybrid']"),
        (["--action_spaces", "raps-no-dummy"], "no action_spaces ['raps-no-dummy']; valid: "),
    ],
)
def test_a_name_outside_the_grid_fails_at_start_with_the_grids_choices(tmp_path, argv, message):
    with pytest.raises(ValueError) as error:
        reproduce.main(["--grid", "smoke", "--results_dir", str(tmp_path), *argv])
    assert message in str(error.value)
    assert not list(tmp_path.iterdir())  # refused before anything was written


def test_a_second_runner_on_the_same_grid_is_refused_before_it_starts_a_cell(tmp_path, capsys):
    import fcntl

    (tmp_path / "smoke").mkdir()
    with (tmp_path / "smoke" / "runner.lock").open("a+") as held:  # as a live runner holds it
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(SystemExit, match="another runner holds .*runner.lock"):
            reproduce.main(["--grid", "smoke", "--results_dir", str(tmp_path)])
    assert "start " not in capsys.readouterr().out
    assert sorted(p.name for p in (tmp_path / "smoke").iterdir()) == ["runner.lock"]


def _paper_cost(update_s: float, step_s: float) -> dict:
    """A benchmarks/paper_cost.json of round numbers: every learner, space, suite and size."""
    learners, spaces = ("dreamer", "sac-relaxed", "ppo"), ("raps", "raw")
    return {
        "commit": "0123456789", "device": "cpu",
        "updates": {f"{learner}-{a}": {"seconds_per_update": update_s}
                    for learner in learners for a in spaces},
        "steps": {f"{s}-{a}-{px}": {"seconds_per_step": step_s}
                  for s in ("kitchen", "metaworld") for a in spaces for px in (64, 84)},
    }  # fmt: skip


def test_the_paper_grid_refuses_without_cuda_and_estimates_its_time_from_measurements(
    tmp_path, monkeypatch
):
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has CUDA: the paper grid would run")
    cost_file = tmp_path / "paper_cost.json"
    monkeypatch.setattr(reproduce, "PAPER_COST_FILE", cost_file)
    monkeypatch.setattr(reproduce, "ROOT", tmp_path)
    results = tmp_path / "results"

    def refusal() -> str:
        with pytest.raises(SystemExit) as exit_:
            reproduce.main(["--grid", "paper", "--results_dir", str(results)])
        return str(exit_.value.code)

    message = refusal()  # nothing measured: no number is made up
    assert "needs a CUDA GPU" in message and "not estimated: paper_cost.json is missing" in message
    assert "benchmarks/paper_cost.py" in message
    cost_file.write_text(json.dumps(_paper_cost(update_s=2.0, step_s=0.1)))
    message = refusal()
    combos = reproduce.grid_cells("paper")[0]
    cells = [reproduce.Cell("paper", *combo, seed) for combo in combos for seed in (0, 1, 2)]
    # by hand: per cell, frames x (step + updates per frame x update), 3 seeds of each combo
    by_hand = 0.0
    for learner, (frames, per_frame) in reproduce.PAPER_RUN.items():
        n = sum(c.learner == learner for c in cells)
        by_hand += n * frames * (0.1 + per_frame * 2.0)
    hours = reproduce.paper_hours(cells, 2, _paper_cost(update_s=2.0, step_s=0.1))
    assert hours == pytest.approx(by_hand / 2 / 3600)
    assert f"Estimated time here: ~{hours:,.0f} h on 2 workers" in message
    assert "at commit 0123456" in message and "On a GPU: not measured" in message
    broken = _paper_cost(update_s=2.0, step_s=0.1)
    broken["updates"]["ppo-raw"]["seconds_per_update"] = None  # too few updates were measured
    cost_file.write_text(json.dumps(broken))
    assert "not estimated: paper_cost.json lacks 'ppo-raw: too few updates" in refusal()
    assert not results.exists()


def test_the_paper_runs_frames_and_updates_are_the_presets():
    sac, ppo = load_recipe("examples/sac/sac.py"), load_recipe("examples/ppo/ppo.py")
    dreamer = load_recipe("examples/dreamer/dreamer.py")
    cfg = sac.parse_config(sac.SACConfig, ["--preset", "paper", "--loss", "relaxed"], sac.PRESETS)
    assert reproduce.PAPER_RUN["sac-relaxed"] == (
        cfg.total_frames,
        cfg.updates_per_batch / cfg.frames_per_batch,
    )
    cfg = ppo.parse_config(ppo.PPOConfig, ["--preset", "paper"], ppo.PRESETS)
    assert reproduce.PAPER_RUN["ppo"] == (
        cfg.total_frames,
        cfg.epochs * cfg.minibatches / cfg.frames_per_batch,
    )
    assert reproduce.PAPER_IMAGE_SIZE["ppo"] == cfg.image_size
    cfg = dreamer.parse_config(dreamer.DreamerConfig, ["--preset", "paper"], dreamer.PRESETS)
    horizon = 5  # a RAPS episode's calls (Metaworld and Kitchen single-task)
    assert reproduce.PAPER_RUN["dreamer"] == pytest.approx(
        (cfg.total_frames, cfg.updates_per_iteration / (cfg.collect_episodes * horizon))
    )


def test_every_cell_of_every_grid_is_a_valid_recipe_command_line():
    """Each cell's argv parses into its recipe's config, with the cell's values (no run)."""
    configs = {
        "sac": load_recipe("examples/sac/sac.py"),
        "ppo": load_recipe("examples/ppo/ppo.py"),
        "dreamer": load_recipe("examples/dreamer/dreamer.py"),
    }
    config_types = {"sac": "SACConfig", "ppo": "PPOConfig", "dreamer": "DreamerConfig"}
    counts = {}
    for grid in reproduce.GRIDS:
        combos, _, budget = reproduce.grid_cells(grid)
        counts[grid] = len(combos)
        for combo in combos:
            cell = reproduce.Cell(grid, *combo, 1)
            recipe = reproduce.LEARNERS[cell.learner][0]
            module = configs[recipe]
            cfg = module.parse_config(
                getattr(module, config_types[recipe]),
                reproduce.recipe_argv(cell, Path("/nonexistent/run"), budget, resume=False),
                module.PRESETS,
            )
            no_dummy = cell.action_space == "raps-no-dummy"
            space = "raps" if no_dummy else cell.action_space
            assert (cfg.action_space, cfg.suite, cfg.task, cfg.seed) == (space, *combo[2:], 1)
            assert cfg.drop_primitives == (("go_to_pose",) if no_dummy else ())
            assert cfg.budget_minutes == budget and not cfg.progress
            assert cfg.from_pixels == (grid == "paper"), cell
            if recipe == "sac" and space == "raps":
                assert cfg.loss == cell.learner.removeprefix("sac-")
            if grid == "cpu" and recipe == "sac":  # the default job's runs, flag for flag
                preset = ["--preset", "raw" if space == "raw" else "raps"]
                default = module.parse_config(module.SACConfig, preset, module.PRESETS)
                assert (cfg.hidden, cfg.updates_per_batch, cfg.frames_per_batch) == (
                    default.hidden,
                    default.updates_per_batch,
                    default.frames_per_batch,
                )
    # 3 seeds each: cpu 16 x 3 = 48 cells, algorithms 14 x 3 = 42
    assert counts == {"smoke": 2, "cpu": 16, "algorithms": 14, "paper": 72}
