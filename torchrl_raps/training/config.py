"""Typed recipe configs from the command line: ``--field value`` overrides, presets, checks at start."""
from __future__ import annotations

import argparse
import dataclasses
from typing import Any, Sequence, TypeVar, get_type_hints

__all__ = ["parse_config", "check_common"]

C = TypeVar("C")


def _parser_for(value_type: Any):
    if value_type is bool:
        return lambda s: {"true": True, "1": True, "yes": True, "false": False, "0": False, "no": False}[s.lower()]
    text = str(value_type)
    if "None" in text:  # ``float | None`` etc.
        inner = float if "float" in text else int if "int" in text else str
        return lambda s: None if s.lower() == "none" else inner(s)
    return value_type


def parse_config(config_type: type[C], argv: Sequence[str] | None = None, presets: dict[str, dict] | None = None) -> C:
    """Build a config dataclass from defaults, an optional ``--preset``, then ``--field value`` flags."""
    hints = get_type_hints(config_type)
    parser = argparse.ArgumentParser(description=config_type.__doc__)
    parser.add_argument("--preset", choices=sorted(presets or {}), default=None, help="a named set of overrides")
    for field in dataclasses.fields(config_type):
        parser.add_argument(f"--{field.name}", type=_parser_for(hints[field.name]), default=None, help=f"default: {field.default!r}")
    args = vars(parser.parse_args(argv))
    values = dict((presets or {}).get(args.pop("preset") or "", {}))
    values.update({k: v for k, v in args.items() if v is not None})
    return config_type(**values)


def check_common(cfg: Any) -> None:
    """Fail at start, with a clear message, on values every recipe shares."""
    from torchrl_raps.envs import SUITES, suite_tasks

    if cfg.suite not in SUITES:
        raise ValueError(f"unknown suite {cfg.suite!r}; valid suites: {list(SUITES)}")
    tasks = suite_tasks(cfg.suite)
    if cfg.task not in tasks and cfg.task.removesuffix("-v3") not in tasks:
        raise ValueError(f"unknown {cfg.suite} task {cfg.task!r}; valid tasks: {list(tasks)}")
    if cfg.action_space not in ("raps", "raw"):
        raise ValueError(f"action_space must be 'raps' or 'raw', got {cfg.action_space!r}")
    from torchrl_raps.primitives import SEMANTICS

    semantics = getattr(cfg, "semantics", None)
    if semantics is not None and semantics not in SEMANTICS:
        raise ValueError(f"unknown semantics {semantics!r}; valid: {list(SEMANTICS)}")
    # sizes and periods every recipe shares: a zero would only fail later (a ZeroDivisionError after
    # the first batch, a reduction error inside a network)
    for name in ("total_frames", "eval_episodes", "eval_every", "hidden"):
        if hasattr(cfg, name) and getattr(cfg, name) <= 0:
            raise ValueError(f"{name} must be positive, got {getattr(cfg, name)}")
    if cfg.budget_minutes is not None and cfg.budget_minutes <= 0:
        raise ValueError(f"budget_minutes must be positive or None, got {cfg.budget_minutes}")
    if cfg.logger not in ("csv", "tensorboard", "wandb", "none"):
        raise ValueError(f"logger must be csv, tensorboard, wandb or none, got {cfg.logger!r}")
