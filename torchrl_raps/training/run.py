"""Run bookkeeping shared by the recipes: logger, counters, wall-clock, evaluation table, checkpoints."""
from __future__ import annotations

import csv
import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import torch
from torchrl._utils import logger as torchrl_logger
from torchrl.record.loggers import get_logger

__all__ = ["Counters", "Progress", "RunLog", "Schedule", "EVAL_COLUMNS"]

#: Columns of ``evaluations.csv``, one row per evaluation; ``examples/plot.py`` reads them.
EVAL_COLUMNS = ("updates", "low_level_steps", "frames", "wall_clock", "success_rate", "return")


@dataclass
class Counters:
    """What a run has consumed so far (saved in checkpoints, restored on resume)."""

    frames: int = 0  # outer steps collected (primitive calls for RAPS)
    low_level_steps: int = 0  # simulator steps those took
    updates: int = 0  # gradient steps
    wall_clock: float = 0.0  # seconds of training, summed over resumed segments


class Schedule:
    """When a recipe's loop evaluates and when it stops.

    It evaluates at the first batch, each time the frame counter enters a new multiple of
    ``eval_every``, and at the end; it stops at ``total_frames`` or when ``budget_minutes`` of
    wall-clock have passed (checked once per batch, so a run may overshoot by one batch).

    Args:
        total_frames: outer steps to collect in all (resumed segments included).
        eval_every: outer steps between evaluations.
        budget_minutes: wall-clock cap of this segment, or ``None``.
        frames: the counter at start; a resumed run does not evaluate again at the frames it resumed from.

    Examples:
        >>> schedule = Schedule(total_frames=30, eval_every=20)
        >>> [schedule.check(frames) for frames in (10, 20, 30)]
        [(True, False), (True, False), (True, True)]
    """

    def __init__(self, total_frames: int, eval_every: int, budget_minutes: float | None = None, frames: int = 0) -> None:
        self.total_frames = total_frames
        self.eval_every = eval_every
        self.deadline = time.perf_counter() + 60 * budget_minutes if budget_minutes else None
        self._last_eval = frames // eval_every if frames else -1

    def check(self, frames: int) -> tuple[bool, bool]:
        """``(evaluate_now, finished)`` after a batch brought the counter to ``frames``."""
        finished = frames >= self.total_frames or (self.deadline is not None and time.perf_counter() > self.deadline)
        index = frames // self.eval_every
        evaluate_now = finished or index != self._last_eval
        if evaluate_now:
            self._last_eval = index
        return evaluate_now, finished


class Progress:
    """A progress bar over what ends the run: wall-clock seconds when a budget is set, else frames.

    Its postfix shows the last evaluation's success, the updates so far and primitive calls (outer
    steps) per second of this segment, so the bar and its ETA tell when the run will really end.

    Args:
        total_frames: the frame target of the run.
        budget_minutes: the wall-clock cap of this segment, or ``None``.
        frames: the frame counter at start (a resumed run).
        desc, disable, position: as ``tqdm``'s.
    """

    def __init__(
        self, total_frames: int, budget_minutes: float | None, frames: int = 0, *, desc: str = "",
        disable: bool = False, position: int = 0,
    ) -> None:
        import tqdm

        self.budget = 60.0 * budget_minutes if budget_minutes else None
        total, initial, unit = (round(self.budget), 0, "s") if self.budget else (total_frames, frames, "frame")
        self.bar = tqdm.tqdm(
            total=total, initial=initial, unit=unit, desc=desc, disable=disable, position=position
        )
        self._start = time.perf_counter()
        self._frames_at_start = frames
        self._success: float | None = None

    def update(self, counters: Counters, success: float | None = None) -> None:
        """Advance to the counters' frames (or the segment's elapsed seconds) and refresh the postfix."""
        elapsed = time.perf_counter() - self._start
        if success is not None:
            self._success = success
        self.bar.n = min(round(elapsed), self.bar.total) if self.budget else counters.frames
        postfix = {"updates": counters.updates}
        if self._success is not None:
            postfix["success"] = f"{self._success:.2f}"
        postfix["calls/s"] = f"{(counters.frames - self._frames_at_start) / max(elapsed, 1e-9):.1f}"
        self.bar.set_postfix(postfix, refresh=True)

    def close(self) -> None:
        self.bar.close()


class RunLog:
    """A run directory with a TorchRL logger (``csv`` default, ``tensorboard``, ``wandb``), an
    ``evaluations.csv`` table, the config, and checkpoints.

    Args:
        run_dir: where everything goes (``<run_dir>/logs``, ``evaluations.csv``, ``checkpoint.pt``).
        logger: ``"csv"``, ``"tensorboard"``, ``"wandb"`` or ``"none"``.
        config: the run's configuration, written to ``config.json``.
    """

    def __init__(self, run_dir: str | Path, *, logger: str = "csv", config: dict | None = None) -> None:
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.logger = None if logger == "none" else get_logger(
            logger, logger_name=str(self.run_dir / "logs"), experiment_name=self.run_dir.name
        )
        if config is not None:
            (self.run_dir / "config.json").write_text(json.dumps(config, indent=2, default=str))
        self.counters = Counters()
        self._segment_start = time.perf_counter()
        self._best_success: float | None = None
        self._wall_clock_at_start = 0.0

    @property
    def wall_clock(self) -> float:
        return self._wall_clock_at_start + time.perf_counter() - self._segment_start

    def log(self, metrics: dict[str, float], step: int | None = None) -> None:
        if self.logger is None:
            return
        step = self.counters.updates if step is None else step
        for name, value in metrics.items():
            self.logger.log_scalar(name, float(value), step=step)

    def log_counters(self) -> None:
        self.counters.wall_clock = self.wall_clock
        self.log({f"counters/{k}": v for k, v in asdict(self.counters).items()})

    def log_evaluation(self, success_rate: float, mean_return: float, extra: dict[str, float]) -> None:
        self.counters.wall_clock = self.wall_clock
        path = self.run_dir / "evaluations.csv"
        new = not path.exists()
        with path.open("a", newline="") as f:
            writer = csv.writer(f)
            if new:
                writer.writerow(EVAL_COLUMNS)
            c = self.counters
            writer.writerow([c.updates, c.low_level_steps, c.frames, f"{c.wall_clock:.3f}", success_rate, mean_return])
        self.log(extra)

    def log_video(self, frames, name: str = "eval/video") -> Path | None:
        from torchrl_raps.training.evaluation import save_video

        if not frames:
            return None
        return save_video(frames, self.run_dir / "videos" / f"{name.replace('/', '_')}_{self.counters.updates:07d}.gif")

    def evaluate_and_save(
        self,
        env,
        policy,
        *,
        episodes: int,
        max_steps: int,
        record_frames: bool,
        modules: dict[str, Any],
        replay_buffer=None,
    ):
        """Evaluate the deterministic policy, log it (table, scalars, video), then checkpoint.

        The checkpoint is the last snapshot; the models of the best evaluation so far (ties: the
        later one) are also kept, in :attr:`best_checkpoint_path`, without the replay buffer.
        """
        from torchrl_raps.training.evaluation import evaluate

        result = evaluate(env, policy, episodes=episodes, max_steps=max_steps, record_frames=record_frames)
        self.log_evaluation(result.success_rate, result.mean_return, result.metrics())
        self.log_video(result.frames)
        self.save(modules, replay_buffer)
        if self.best_success is None or result.success_rate >= self.best_success:
            self.best_success = result.success_rate
            best = self.best_checkpoint_path.with_suffix(".tmp")
            best.write_bytes(self.checkpoint_path.read_bytes())
            best.replace(self.best_checkpoint_path)
        return result

    @property
    def best_checkpoint_path(self) -> Path:
        return self.run_dir / "best_checkpoint.pt"

    @property
    def best_success(self) -> float | None:
        """The best evaluation's success rate so far (read from ``evaluations.csv`` on resume)."""
        if self._best_success is None:
            path = self.run_dir / "evaluations.csv"
            if path.exists() and self.best_checkpoint_path.exists():
                with path.open() as f:
                    rates = [float(row["success_rate"]) for row in csv.DictReader(f)]
                self._best_success = max(rates) if rates else None
        return self._best_success

    @best_success.setter
    def best_success(self, value: float) -> None:
        self._best_success = value

    # ------------------------------------------------------------------ checkpoints
    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / "checkpoint.pt"

    def save(self, modules: dict[str, Any], replay_buffer=None) -> Path:
        """Models, optimizers (anything with ``state_dict``), counters, and the replay buffer."""
        self.counters.wall_clock = self.wall_clock
        state = {name: m.state_dict() for name, m in modules.items()}
        state["counters"] = asdict(self.counters)
        tmp = self.checkpoint_path.with_suffix(".tmp")
        torch.save(state, tmp)
        tmp.replace(self.checkpoint_path)
        if replay_buffer is not None:
            replay_buffer.dumps(self.run_dir / "replay_buffer")
        return self.checkpoint_path

    def resume(self, modules: dict[str, Any], replay_buffer=None) -> bool:
        """Restore what :meth:`save` wrote; ``False`` when there is no checkpoint."""
        if not self.checkpoint_path.exists():
            return False
        state = torch.load(self.checkpoint_path, weights_only=False)
        for name, module in modules.items():
            module.load_state_dict(state[name])
        self.counters = Counters(**state["counters"])
        self._wall_clock_at_start = self.counters.wall_clock
        self._segment_start = time.perf_counter()
        if replay_buffer is not None and (self.run_dir / "replay_buffer").exists():
            replay_buffer.loads(self.run_dir / "replay_buffer")
        torchrl_logger.info(f"resumed from {self.checkpoint_path} at {self.counters}")
        return True
