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
from torchrl_raps.training.run import EVAL_COLUMNS, Counters, Progress, RunLog, Schedule

__all__ = [
    "Counters",
    "Progress",
    "EVAL_COLUMNS",
    "EvalResult",
    "RunLog",
    "Schedule",
    "annotate_frame",
    "count_primitives",
    "describe_action",
    "evaluate",
    "primitive_usage",
    "save_video",
]
