"""What the recipes share: evaluation, annotated videos, logging, counters and checkpoints."""
from __future__ import annotations

from torchrl_raps.training.evaluation import EvalResult, annotate_frame, describe_action, evaluate, save_video
from torchrl_raps.training.run import EVAL_COLUMNS, Counters, RunLog

__all__ = [
    "Counters",
    "EVAL_COLUMNS",
    "EvalResult",
    "RunLog",
    "annotate_frame",
    "describe_action",
    "evaluate",
    "save_video",
]
