"""Run bookkeeping shared by the recipes: logger, counters, wall-clock, evaluation table and
checkpoints (one consistent snapshot each: :mod:`torchrl_raps.training.checkpoint`)."""

from __future__ import annotations

import csv
import datetime
import json
import shutil
import time
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from torchrl._utils import logger as torchrl_logger
from torchrl.record.loggers import get_logger

from torchrl_raps.training.checkpoint import (
    MANIFEST,
    SNAPSHOTS,
    STATE,
    CheckpointError,
    EnvRNG,
    _link_or_copy,
    _write_json_atomic,
    compare_configs,
    csv_positions,
    get_rng_state,
    kill_point,
    read_manifest,
    read_snapshot,
    set_rng_state,
    truncate_csvs,
    write_snapshot,
)

__all__ = [
    "Counters",
    "Progress",
    "RunLog",
    "Schedule",
    "TimeBreakdown",
    "EVAL_COLUMNS",
    "RUN_ENTRIES",
    "earlier_run",
    "refuse_an_earlier_run",
]

#: Columns of ``evaluations.csv``, one row per evaluation; ``examples/plot.py`` reads them.
EVAL_COLUMNS = ("updates", "low_level_steps", "frames", "wall_clock", "success_rate", "return")

#: What a run writes into its directory (the recipes add ``summary.json``); ``--overwrite true``
#: deletes these and nothing else.
RUN_ENTRIES = (
    "config.json",
    "logs",
    "evaluations.csv",
    MANIFEST,
    SNAPSHOTS,
    "checkpoint.pt",
    "best_checkpoint.pt",
    "resumes.jsonl",
    "videos",
    "summary.json",
)


def earlier_run(run_dir: str | Path) -> list[str]:
    """The entries of :data:`RUN_ENTRIES` that ``run_dir`` holds: an earlier run's, when any.

    Examples:
        >>> import tempfile
        >>> run_dir = Path(tempfile.mkdtemp())
        >>> earlier_run(run_dir)
        []
        >>> _ = (run_dir / "evaluations.csv").write_text("updates")
        >>> earlier_run(run_dir)
        ['evaluations.csv']
    """
    run_dir = Path(run_dir)
    return [name for name in RUN_ENTRIES if (run_dir / name).exists()]


def refuse_an_earlier_run(run_dir: str | Path, *, resume: bool, overwrite: bool) -> None:
    """Stop a fresh run (neither ``resume`` nor ``overwrite``) whose ``run_dir`` holds an earlier
    run, before anything is written: its CSV logs would be appended to.

    Raises:
        FileExistsError: naming the run directory, what it holds, and the two ways on.
    """
    found = earlier_run(run_dir)
    if found and not resume and not overwrite:
        raise FileExistsError(
            f"{run_dir} holds an earlier run ({', '.join(found)}): --resume true continues it, "
            "--overwrite true deletes it and starts over, or choose another --run_dir"
        )


@dataclass
class Counters:
    """What a run has consumed so far (saved in checkpoints, restored on resume)."""

    frames: int = 0  # outer steps collected (primitive calls for RAPS)
    low_level_steps: int = 0  # simulator steps those took
    updates: int = 0  # gradient steps
    wall_clock: float = 0.0  # seconds of training, summed over resumed segments


class TimeBreakdown:
    """Seconds a run spent in each of its phases: :data:`PARTS` but ``"other"``, which is the
    wall-clock less the rest (setup, logging, replay-buffer writes, weight syncs).

    A recipe wraps each phase where it happens, so the loop reads as what it does:
    ``with run.timer("updates"): ...`` and ``for batch in run.timer.iterate("simulation",
    collector):`` (each ``next`` of the collector is simulation). The totals go into the
    snapshots, so a resumed run's breakdown covers all its segments.

    Examples:
        >>> timer = TimeBreakdown()
        >>> with timer("updates"):
        ...     pass
        >>> batches = list(timer.iterate("simulation", range(3)))
        >>> parts = timer.summary(wall_clock=1.0)
        >>> list(parts), round(sum(p["seconds"] for p in parts.values()), 6)
        (['simulation', 'updates', 'evaluation', 'snapshots', 'other'], 1.0)
    """

    #: The phases, in the order they are reported; ``"other"`` is never timed, it is the rest.
    PARTS = ("simulation", "updates", "evaluation", "snapshots", "other")

    def __init__(self, seconds: dict[str, float] | None = None) -> None:
        self.seconds = {part: 0.0 for part in self.PARTS[:-1]}
        for part, value in (seconds or {}).items():
            self._check(part)
            self.seconds[part] = float(value)

    def _check(self, part: str) -> None:
        if part not in self.seconds:
            raise ValueError(f"unknown phase {part!r}: expected one of {list(self.seconds)}")

    @contextmanager
    def __call__(self, part: str) -> Iterator[None]:
        """Add the time spent in the ``with`` block to ``part``."""
        self._check(part)
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[part] += time.perf_counter() - start

    def iterate(self, part: str, iterable: Iterable) -> Iterator:
        """Yield ``iterable``'s items, adding the time each ``next`` takes to ``part``."""
        iterator = iter(iterable)
        while True:
            with self(part):
                try:
                    item = next(iterator)
                except StopIteration:
                    return
            yield item

    def summary(self, wall_clock: float) -> dict[str, dict[str, float]]:
        """``{part: {"seconds": s, "share": s / wall_clock}}`` over :data:`PARTS`; the parts sum
        to ``wall_clock`` (``"other"`` is what the timed ones leave, never below 0)."""
        seconds = {**self.seconds, "other": max(wall_clock - sum(self.seconds.values()), 0.0)}
        return {
            part: {"seconds": value, "share": value / wall_clock if wall_clock > 0 else 0.0}
            for part, value in seconds.items()
        }

    @staticmethod
    def format(summary: dict[str, dict[str, float]]) -> str:
        """One line: ``simulation 12.0 s (40%), updates ...`` from :meth:`summary`'s output.

        Examples:
            >>> TimeBreakdown.format({"updates": {"seconds": 3.0, "share": 0.75}})
            'updates 3.0 s (75%)'
        """
        return ", ".join(
            f"{part} {value['seconds']:.1f} s ({value['share']:.0%})"
            for part, value in summary.items()
        )


class Schedule:
    """When a recipe's loop evaluates and when it stops.

    It evaluates at the first batch, each time the frame counter enters a new multiple of
    ``eval_every``, and at the end; it stops at ``total_frames`` or when the run's training
    wall-clock reaches ``budget_minutes`` (checked once per batch, so a run may overshoot by one
    batch). Both are totals over the run, resumed segments included, as the logged counters are:
    a 14-minute run resumed with ``budget_minutes=35`` trains 21 more minutes.

    Args:
        total_frames: outer steps to collect in all (resumed segments included).
        eval_every: outer steps between evaluations.
        budget_minutes: wall-clock cap of the whole run (resumed segments included), or ``None``.
        frames: the counter at start; a resumed run does not evaluate again at the frames it resumed
            from.
        elapsed: seconds of training the run already has (``RunLog.counters.wall_clock`` after a
            resume); they count against ``budget_minutes``.

    Raises:
        ValueError: when a resumed run has already spent ``budget_minutes``, naming what it spent.

    Examples:
        >>> schedule = Schedule(total_frames=30, eval_every=20)
        >>> [schedule.check(frames) for frames in (10, 20, 30)]
        [(True, False), (True, False), (True, True)]
    """

    def __init__(
        self,
        total_frames: int,
        eval_every: int,
        budget_minutes: float | None = None,
        frames: int = 0,
        elapsed: float = 0.0,
    ) -> None:
        self.total_frames = total_frames
        self.eval_every = eval_every
        self.deadline = None
        if budget_minutes:
            left = 60 * budget_minutes - elapsed
            if left <= 0:
                raise ValueError(
                    f"the run has already trained {elapsed / 60:.1f} minutes, its whole "
                    f"--budget_minutes {budget_minutes:g} (a total, resumed segments included): "
                    "give a larger --budget_minutes to continue it"
                )
            self.deadline = time.perf_counter() + left
        self._last_eval = frames // eval_every if frames else -1

    def check(self, frames: int) -> tuple[bool, bool]:
        """``(evaluate_now, finished)`` after a batch brought the counter to ``frames``."""
        finished = frames >= self.total_frames or (
            self.deadline is not None and time.perf_counter() > self.deadline
        )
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
        budget_minutes: the wall-clock cap of the whole run (resumed segments included), or
            ``None``.
        frames: the frame counter at start (a resumed run).
        elapsed: the training seconds the run already has (a resumed run): where a timed bar
            starts.
        desc, disable, position: as ``tqdm``'s.
    """

    def __init__(
        self,
        total_frames: int,
        budget_minutes: float | None,
        frames: int = 0,
        *,
        elapsed: float = 0.0,
        desc: str = "",
        disable: bool = False,
        position: int = 0,
    ) -> None:
        import tqdm

        self.budget = 60.0 * budget_minutes if budget_minutes else None
        self._elapsed_at_start = elapsed
        total, initial, unit = (
            (round(self.budget), min(round(elapsed), round(self.budget)), "s")
            if self.budget
            else (total_frames, frames, "frame")
        )
        self.bar = tqdm.tqdm(
            total=total, initial=initial, unit=unit, desc=desc, disable=disable, position=position
        )
        self._start = time.perf_counter()
        self._frames_at_start = frames
        self._success: float | None = None

    def update(self, counters: Counters, success: float | None = None) -> None:
        """Advance to the counters' frames (or the segment's seconds); refresh the postfix."""
        elapsed = time.perf_counter() - self._start
        if success is not None:
            self._success = success
        self.bar.n = (
            min(round(self._elapsed_at_start + elapsed), self.bar.total)
            if self.budget
            else counters.frames
        )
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

    Each :meth:`save` writes one consistent snapshot (:mod:`torchrl_raps.training.checkpoint`):
    models, optimizers, replay buffer, counters, RNG states (with the envs of :meth:`track_envs`)
    and the CSV logs' position, committed atomically by ``checkpoint.json``; ``checkpoint.pt``
    holds its models and optimizers for ``torch.load``. :meth:`resume` verifies and restores it,
    cuts the CSV logs back to it, and checks the config (see
    :data:`~torchrl_raps.training.checkpoint.MAY_CHANGE_ON_RESUME`).

    Nothing is written until the run writes its first log, evaluation or snapshot, so a start
    that fails (a bad env, a network that does not fit, a collector that does not start) leaves
    no half-made run directory behind.

    Args:
        run_dir: where everything goes (``<run_dir>/logs``, ``evaluations.csv``, ``config.json``,
            ``checkpoint.json``, ``snapshots/``, ``checkpoint.pt``, ``resumes.jsonl``).
        logger: ``"csv"``, ``"tensorboard"``, ``"wandb"`` or ``"none"``.
        config: the run's configuration (``dataclasses.asdict``), written to ``config.json``. A
            recipe's config says how the run meets an earlier run in ``run_dir``: with neither
            ``resume=True`` nor ``overwrite=True`` it is refused here (``FileExistsError``, see
            :func:`refuse_an_earlier_run`); with ``overwrite=True`` the earlier run's
            :data:`RUN_ENTRIES` are deleted when this run first writes; with ``resume=True`` and
            a snapshot, the config is compared with the snapshot's right here (before models are
            built): a field outside
            :data:`~torchrl_raps.training.checkpoint.MAY_CHANGE_ON_RESUME` that differs raises
            ``ValueError``, listing each one. Without a config (programmatic use) the directory
            is used as it is.
    """

    def __init__(
        self, run_dir: str | Path, *, logger: str = "csv", config: dict | None = None
    ) -> None:
        self.run_dir = Path(run_dir)
        self.config = config
        self._envs: dict[str, EnvRNG] = {}
        self._overrides: dict[str, dict] | None = None
        resume = bool(config is not None and config.get("resume"))
        self._overwrite = bool(config is not None and config.get("overwrite"))
        if config is not None:
            refuse_an_earlier_run(self.run_dir, resume=resume, overwrite=self._overwrite)
        manifest = read_manifest(self.run_dir) if resume else None
        self._config_to_write = config
        if manifest is not None and manifest.get("config") is not None:
            self._overrides = compare_configs(manifest["config"], config, context=str(self.run_dir))
            self._config_to_write = None  # the resumed run keeps its config.json
        self._logger_kind = logger
        self._logger = None
        self._opened = False
        self.counters = Counters()
        self.timer = TimeBreakdown()
        self._segment_start = time.perf_counter()
        self._best_success: float | None = None
        self._wall_clock_at_start = 0.0
        self._said_repeats = False

    def _open(self) -> None:
        """Make the run directory at the first write: delete the earlier run (``overwrite``),
        write ``config.json``, start the logger.
        """
        if self._opened:
            return
        self._opened = True
        if self._overwrite:
            for name in earlier_run(self.run_dir):
                path = self.run_dir / name
                shutil.rmtree(path) if path.is_dir() else path.unlink()
            torchrl_logger.info(f"--overwrite: deleted the earlier run in {self.run_dir}")
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self._config_to_write is not None:
            _write_json_atomic(self.run_dir / "config.json", self._config_to_write)
        if self._logger_kind != "none":
            self._logger = get_logger(
                self._logger_kind,
                logger_name=str(self.run_dir / "logs"),
                experiment_name=self.run_dir.name,
            )

    @property
    def logger(self):
        """The TorchRL logger (``None`` for ``"none"``), started at the run's first write."""
        self._open()
        return self._logger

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
        kill_point("counters")

    def log_evaluation(
        self, success_rate: float, mean_return: float, extra: dict[str, float]
    ) -> None:
        self.counters.wall_clock = self.wall_clock
        self._open()
        path = self.run_dir / "evaluations.csv"
        new = not path.exists()
        with path.open("a", newline="") as f:
            writer = csv.writer(f)
            if new:
                writer.writerow(EVAL_COLUMNS)
            c = self.counters
            writer.writerow(
                [
                    c.updates,
                    c.low_level_steps,
                    c.frames,
                    f"{c.wall_clock:.3f}",
                    success_rate,
                    mean_return,
                ]
            )
        self.log(extra)

    def log_video(self, frames, name: str = "eval/video") -> Path | None:
        from torchrl_raps.training.evaluation import save_video

        if not frames:
            return None
        self._open()
        return save_video(
            frames,
            self.run_dir / "videos" / f"{name.replace('/', '_')}_{self.counters.updates:07d}.gif",
        )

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
        """Evaluate the deterministic policy, log it (table, scalars, video), then snapshot; the
        two are timed as :attr:`timer`'s ``"evaluation"`` and ``"snapshots"``.

        The snapshot is the last one; the models of the best evaluation so far (ties: the later
        one) are also kept, in :attr:`best_checkpoint_path`, without the replay buffer.
        """
        from torchrl_raps.training.evaluation import evaluate

        with self.timer("evaluation"):
            result = evaluate(
                env, policy, episodes=episodes, max_steps=max_steps, record_frames=record_frames
            )
            if result.episodes < episodes and not self._said_repeats:
                self._said_repeats = True
                torchrl_logger.info(
                    f"the eval env resets to one state and the policy is deterministic: each "
                    f"evaluation runs {result.episodes} episode, not {episodes} copies of it"
                )
            self.log_evaluation(result.success_rate, result.mean_return, result.metrics())
            self.log_video(result.frames)
        best = self.best_success is None or result.success_rate >= self.best_success
        if best:
            self.best_success = result.success_rate
        with self.timer("snapshots"):
            self.save(modules, replay_buffer, best=best)
        return result

    def write_summary(self, **results: Any) -> dict:
        """Write ``summary.json`` (``results``, the counters, and the wall-clock's breakdown under
        ``"time"``: :meth:`TimeBreakdown.summary`), log the breakdown, and return the summary."""
        self.counters.wall_clock = self.wall_clock
        summary = {
            **results,
            **asdict(self.counters),
            "time": self.timer.summary(self.counters.wall_clock),
        }
        self._open()
        (self.run_dir / "summary.json").write_text(json.dumps(summary))
        torchrl_logger.info(
            f"{self.counters.wall_clock:.1f} s: {TimeBreakdown.format(summary['time'])}"
        )
        return summary

    @property
    def best_checkpoint_path(self) -> Path:
        return self.run_dir / "best_checkpoint.pt"

    @property
    def best_success(self) -> float | None:
        """The best evaluation's success rate so far (restored from the snapshot on resume)."""
        return self._best_success

    @best_success.setter
    def best_success(self, value: float | None) -> None:
        self._best_success = value

    # ------------------------------------------------------------------ checkpoints
    @property
    def checkpoint_path(self) -> Path:
        """``checkpoint.pt``: the current snapshot's models, optimizers, counters (torch.load)."""
        return self.run_dir / "checkpoint.pt"

    @property
    def manifest_path(self) -> Path:
        """``checkpoint.json``: the current snapshot's manifest (files, sizes, sha256, ...)."""
        return self.run_dir / MANIFEST

    def track_envs(self, **envs) -> None:
        """Put these envs' random-number generators into the snapshots (see :class:`EnvRNG`).

        Call it before the envs are first reset (before a collector is built), e.g.
        ``run.track_envs(train_env=train_env, eval_env=eval_env)``, in fresh and resumed runs alike.
        """
        for name, env in envs.items():
            if name not in self._envs:
                self._envs[name] = EnvRNG(env)

    def save(self, modules: dict[str, Any], replay_buffer=None, *, best: bool = False) -> Path:
        """Snapshot the models, optimizers (anything with ``state_dict``), counters, RNG states,
        CSV logs' position and the replay buffer; ``best``: also keep its models as the best.

        Returns :attr:`checkpoint_path`.
        """
        self.counters.wall_clock = self.wall_clock
        self._open()
        kill_point("save:begin")
        state = {name: m.state_dict() for name, m in modules.items()}
        state["counters"] = asdict(self.counters)
        state["time"] = dict(self.timer.seconds)  # at the same moment as counters.wall_clock
        state["rng"] = get_rng_state(self._envs)
        extra = {
            "counters": asdict(self.counters),
            "modules": sorted(modules),
            "replay_buffer_len": None if replay_buffer is None else len(replay_buffer),
            "best_success": self.best_success,
            "best": best,
            "logger": csv_positions(self.run_dir),
            "config": self.config,
        }
        write_snapshot(
            self.run_dir, state, replay_buffer=replay_buffer, extra=extra, on_commit=self._export
        )
        return self.checkpoint_path

    def _export(self, manifest: dict) -> None:
        """Point ``checkpoint.pt`` at the snapshot (and ``best_checkpoint.pt``, when it is the
        best evaluation so far or there is none yet)."""
        state = self.run_dir / manifest["snapshot"] / STATE
        _link_or_copy(state, self.checkpoint_path)
        if manifest.get("best") or not self.best_checkpoint_path.exists():
            _link_or_copy(state, self.best_checkpoint_path)

    def resume(self, modules: dict[str, Any], replay_buffer=None) -> bool:
        """Restore the last snapshot; ``False`` (and the CSV logs of the killed attempt removed)
        when there is none.

        Every file is checked against the manifest before anything is loaded. The CSV logs are cut
        back to the snapshot's position, the config's changes (see :class:`RunLog`) are recorded
        in ``resumes.jsonl`` and under ``"overrides"`` in ``config.json``, and the RNG states are
        restored last, so that the run continues as if it had not stopped.

        Raises:
            CheckpointError: a snapshot file is missing, truncated or corrupted, or the snapshot
                lacks one of ``modules``.
            ValueError: the config changes a run-defining field, or a module does not fit.
        """
        self._open()
        snapshot = read_snapshot(self.run_dir, map_location="cpu")
        if snapshot is None:
            removed = truncate_csvs(self.run_dir, {})
            if removed:
                torchrl_logger.info(
                    f"no snapshot in {self.run_dir}: removed the logs of the attempt without one"
                )
            return False
        manifest, state = snapshot.manifest, snapshot.state
        if (
            self.config is not None
            and self._overrides is None
            and manifest.get("config") is not None
        ):
            self._overrides = compare_configs(
                manifest["config"], self.config, context=str(self.run_dir)
            )
        missing = [name for name in modules if name not in state]
        if missing:
            raise CheckpointError(
                f"the snapshot {snapshot.directory / STATE} has no state for {missing} (it has "
                f"{manifest.get('modules')})"
            )
        if replay_buffer is not None:
            if snapshot.buffer_path is None:
                torchrl_logger.warning(
                    f"the snapshot {snapshot.directory} has no replay buffer: it starts empty"
                )
            else:
                replay_buffer.loads(snapshot.buffer_path)
                if manifest.get("replay_buffer_len") not in (None, len(replay_buffer)):
                    raise CheckpointError(
                        f"{snapshot.buffer_path}: {len(replay_buffer)} transitions loaded, the "
                        f"manifest says {manifest['replay_buffer_len']}"
                    )
        for name, module in modules.items():
            try:
                module.load_state_dict(state[name])
            except (RuntimeError, KeyError, ValueError) as error:
                raise ValueError(
                    f"the snapshot's {name!r} does not fit the {type(module).__name__} built from "
                    f"this config (saved config: {self.manifest_path}): "
                    f"{str(error).splitlines()[0]}"
                ) from error
        self.counters = Counters(**state["counters"])
        self._wall_clock_at_start = self.counters.wall_clock
        self.timer = TimeBreakdown(state.get("time"))  # snapshots from before it: none
        self.best_success = manifest.get("best_success")
        removed = truncate_csvs(self.run_dir, manifest.get("logger", {}))
        self._record_resume(manifest, removed)
        self._export({**manifest, "best": False})
        set_rng_state(state["rng"], self._envs)  # last: nothing below draws random numbers
        self._segment_start = time.perf_counter()
        torchrl_logger.info(
            f"resumed from {self.run_dir / manifest['snapshot']} at {self.counters}"
        )
        return True

    def _record_resume(self, manifest: dict, removed: dict[str, int]) -> None:
        overrides = {k: v for k, v in (self._overrides or {}).items()}
        record = {
            "resumed_at": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
            "snapshot": manifest["snapshot"],
            "counters": manifest["counters"],
            "overrides": overrides,
            "csv_rows_removed": {  # after the snapshot: redone by this segment
                "evaluations.csv": removed.get("evaluations.csv", 0),
                "logs": sum(n for name, n in removed.items() if name != "evaluations.csv"),
            },
        }
        with (self.run_dir / "resumes.jsonl").open("a") as f:
            f.write(json.dumps(record, default=str) + "\n")
        if self.config is None:
            return
        path = self.run_dir / "config.json"
        original = (
            json.loads(path.read_text()) if path.exists() else dict(manifest.get("config") or {})
        )
        original["overrides"] = {
            **original.get("overrides", {}),
            **{k: v["new"] for k, v in overrides.items()},
        }
        _write_json_atomic(path, original)
