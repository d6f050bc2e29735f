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
from torchrl_raps.training.run import EVAL_COLUMNS, Counters, Progress, RunLog, Schedule

__all__ = [
    "CheckpointError",
    "Counters",
    "EnvRNG",
    "MAY_CHANGE_ON_RESUME",
    "Progress",
    "EVAL_COLUMNS",
    "EvalResult",
    "RunLog",
    "Schedule",
    "annotate_frame",
    "compare_configs",
    "count_primitives",
    "describe_action",
    "evaluate",
    "primitive_usage",
    "read_snapshot",
    "save_video",
    "write_snapshot",
]
