"""The experiment harness: what the recipes share beside the extension.

Collectors (:func:`make_collector`), worker-failure reporting (:mod:`.workers`), evaluation and
annotated videos, run logs, counters, checkpoints, launching and plots, and the reproducibility
check (:mod:`.determinism`). It imports the extension (``torchrl_raps.envs``, ...); nothing of the
extension imports it.
"""

from __future__ import annotations

from torchrl_raps.training.checkpoint import (
    MAY_CHANGE_ON_RESUME,
    CheckpointError,
    EnvRNG,
    compare_configs,
    read_snapshot,
    write_snapshot,
)
from torchrl_raps.training.collectors import COLLECTOR_KINDS, local_ray_init_config, make_collector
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
from torchrl_raps.training.plots import (
    ci_half_width,
    load_run,
    mean_ci,
    plot_groups,
    plot_summary,
    seed_mean_ci,
)
from torchrl_raps.training.reward_scaling import ReturnScaler
from torchrl_raps.training.run import EVAL_COLUMNS, Counters, Progress, RunLog, Schedule
from torchrl_raps.training.workers import (
    CheckedParallelEnv,
    ReportingMultiAsyncCollector,
    ReportingMultiSyncCollector,
    WorkerFailedError,
    make_batched_env,
)

__all__ = [
    "COLLECTOR_KINDS",
    "CheckedParallelEnv",
    "CheckpointError",
    "Counters",
    "EnvRNG",
    "MAY_CHANGE_ON_RESUME",
    "Progress",
    "EVAL_COLUMNS",
    "EvalResult",
    "LossHistory",
    "ReportingMultiAsyncCollector",
    "ReportingMultiSyncCollector",
    "ReturnScaler",
    "RunLog",
    "Schedule",
    "WorkerFailedError",
    "annotate_frame",
    "as_flags",
    "compare_configs",
    "count_primitives",
    "describe_action",
    "evaluate",
    "launch",
    "load_run",
    "local_ray_init_config",
    "make_batched_env",
    "make_collector",
    "mean_ci",
    "plot_groups",
    "plot_summary",
    "ci_half_width",
    "seed_mean_ci",
    "primitive_usage",
    "read_snapshot",
    "save_video",
    "write_snapshot",
]
