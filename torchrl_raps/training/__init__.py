"""What the recipes share: evaluation, annotated videos, logging, counters and checkpoints."""

from __future__ import annotations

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
    "Counters",
    "Progress",
    "EVAL_COLUMNS",
    "EvalResult",
    "LossHistory",
    "RunLog",
    "Schedule",
    "annotate_frame",
    "as_flags",
    "count_primitives",
    "describe_action",
    "evaluate",
    "launch",
    "load_run",
    "mean_ci",
    "plot_groups",
    "primitive_usage",
    "save_video",
]
