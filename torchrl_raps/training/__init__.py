"""What the recipes share: evaluation, annotated videos, logging, counters and checkpoints."""

from __future__ import annotations

from torchrl_raps.training.checkpoint import (
    MAY_CHANGE_ON_RESUME,
    CheckpointError,
    EnvRNG,
    compare_configs,
    read_snapshot,
    write_snapshot,
)
from torchrl_raps.training.evaluation import (
    EvalResult,
    annotate_frame,
    count_primitives,
    describe_action,
    evaluate,
    primitive_usage,
    save_video,
)
from torchrl_raps.training.hooks import LossHistory
from torchrl_raps.training.launch import as_flags, launch
from torchrl_raps.training.plots import load_run, mean_ci, plot_groups
from torchrl_raps.training.run import EVAL_COLUMNS, Counters, Progress, RunLog, Schedule

__all__ = [
    "CheckpointError",
    "Counters",
    "EnvRNG",
    "MAY_CHANGE_ON_RESUME",
    "Progress",
    "EVAL_COLUMNS",
    "EvalResult",
    "LossHistory",
    "RunLog",
    "Schedule",
    "annotate_frame",
    "as_flags",
    "compare_configs",
    "count_primitives",
    "describe_action",
    "evaluate",
    "launch",
    "load_run",
    "mean_ci",
    "plot_groups",
    "primitive_usage",
    "read_snapshot",
    "save_video",
    "write_snapshot",
]
