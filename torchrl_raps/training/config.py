"""Typed recipe configs: tyro flags on the recipe's dataclass, named presets, every field checked.

Each recipe defines its config as a dataclass in its own file (CleanRL style). A field is documented
once, by the docstring under it (``--help`` shows it), and its valid values come from its type:

* a number (``int``, ``float``) must be > 0 and finite unless its annotation names another
  :class:`Domain` (``seed: Annotated[int, Domain.any]``, ``tau: Annotated[float,
  Domain.fraction]``);
* a ``Literal[...]`` must be one of its choices (``action_space: Literal["raps", "raw"]``);
* a ``str`` or ``bool`` may be any value of its type (the names a recipe shares, suite, task and
  semantics, are checked against the registries by :func:`check_common`);
* a ``tuple[str, ...]`` takes several names (``--drop_primitives go_to_pose``);
* ``X | None`` also accepts ``None``; any other type needs a :class:`Domain` in its annotation.

:func:`check_config` (called from the dataclass's ``__post_init__``) rejects a value outside its
domain or of the wrong type with a ``ValueError`` / ``TypeError`` that names the field and the
domain, so a bad config fails when it is built, before any env, network or file exists.
:func:`parse_config` builds the config from the command line with
`tyro <https://brentyi.github.io/tyro/>`_: ``--field value`` for every field, ``--help`` lists each
field with its docstring, and ``--preset NAME`` starts from a named set of overrides.
"""

from __future__ import annotations

import argparse
import contextvars
import dataclasses
import importlib
import math
import types
import typing
from collections.abc import Callable, Mapping, Sequence
from typing import Annotated, Any, Literal, TypeVar, get_type_hints

import tyro

from torchrl_raps.envs import check_task, episode_horizon, make_library
from torchrl_raps.objectives import raps_discount
from torchrl_raps.primitives import check_semantics

__all__ = [
    "LOGGERS",
    "LOGGER_EXTRAS",
    "Domain",
    "Logger",
    "RecipeConfig",
    "check_collector",
    "check_common",
    "check_config",
    "check_logger",
    "field_domains",
    "parse_config",
    "resolve_gamma",
]

C = TypeVar("C")

Logger = Literal["csv", "tensorboard", "wandb", "none"]
LOGGERS: tuple[str, ...] = typing.get_args(Logger)

#: ``--logger NAME`` -> (the package it imports, the extra of pyproject.toml that installs it).
LOGGER_EXTRAS: dict[str, tuple[str, str]] = {
    "tensorboard": ("tensorboard", "tensorboard"),
    "wandb": ("wandb", "wandb"),
}


@dataclasses.dataclass(frozen=True)
class Domain:
    """The valid values of a numeric config field, declared in its annotation.

    ``Annotated[float, Domain.fraction]`` makes the field's values ``(0, 1]``; a number without one
    gets :attr:`Domain.positive`. NaN is outside every domain but :attr:`Domain.any`.

    Args:
        description: what an error message says the value must be.
        predicate: ``True`` for a valid (non-NaN) number.

    Examples:
        >>> Domain.fraction.accepts(0.5), Domain.fraction.accepts(0), Domain.fraction.description
        (True, False, 'in (0, 1]')
    """

    description: str
    predicate: Callable[[float], bool] = dataclasses.field(repr=False, compare=False)

    # the domains, set below the class: Domain.positive, Domain.non_negative, ...
    positive: typing.ClassVar[Domain]
    non_negative: typing.ClassVar[Domain]
    probability: typing.ClassVar[Domain]
    fraction: typing.ClassVar[Domain]
    open_unit: typing.ClassVar[Domain]
    image_size: typing.ClassVar[Domain]
    any: typing.ClassVar[Domain]

    def accepts(self, value: float) -> bool:
        """Whether ``value`` is in the domain (NaN only in :attr:`Domain.any`)."""
        if self is Domain.any:
            return True
        return not math.isnan(value) and bool(self.predicate(value))


Domain.positive = Domain("> 0 and finite", lambda v: v > 0 and math.isfinite(v))
Domain.non_negative = Domain(">= 0 and finite", lambda v: v >= 0 and math.isfinite(v))
Domain.probability = Domain("in [0, 1]", lambda v: 0 <= v <= 1)
Domain.fraction = Domain("in (0, 1]", lambda v: 0 < v <= 1)
Domain.open_unit = Domain("in (0, 1)", lambda v: 0 < v < 1)
Domain.image_size = Domain(">= 8 (pixels per side)", lambda v: v >= 8)
Domain.any = Domain("any value", lambda v: True)

_TRUE, _FALSE = ("true", "yes", "1"), ("false", "no", "0")

# Set while tyro builds a config: the checks run once, after parsing, so that ``main(argv)`` raises
# the ValueError itself instead of tyro turning it into SystemExit.
_PARSING = contextvars.ContextVar("parsing_recipe_config", default=False)


class RecipeConfig:
    """Base of the recipes' config dataclasses: every field checked when the config is built.

    A subclass is a ``@dataclass`` whose fields take their domains from their types (see the
    module docstring) and may override :meth:`check` for rules across fields.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Tiny(RecipeConfig):
        ...     workers: int = 2
        ...     frames_per_batch: int = 10
        ...     def check(self):
        ...         if self.frames_per_batch % self.workers:
        ...             raise ValueError("frames_per_batch must be a multiple of workers")
        >>> Tiny(workers=3)
        Traceback (most recent call last):
        ...
        ValueError: frames_per_batch must be a multiple of workers
        >>> Tiny(workers=0)
        Traceback (most recent call last):
        ...
        ValueError: Tiny.workers must be > 0 and finite, got 0
    """

    def __post_init__(self) -> None:
        if not _PARSING.get():
            self.validate()

    def validate(self) -> None:
        """Types and domains of every field, the shared names (suite, task, ...), the logger's
        package, ``resume`` against ``overwrite``, then :meth:`check`.
        """
        check_config(self)
        if hasattr(self, "suite") and hasattr(self, "task"):
            check_common(self)
        if hasattr(self, "logger"):
            check_logger(self.logger)
        if getattr(self, "resume", False) and getattr(self, "overwrite", False):
            raise ValueError(
                "resume=True continues the run in run_dir and overwrite=True deletes it: choose one"
            )
        self.check()

    def check(self) -> None:
        """Rules across fields; nothing by default."""


@dataclasses.dataclass(frozen=True)
class _FieldRule:
    """What a config field accepts: its types, its choices (a ``Literal``), its numeric domain."""

    types: tuple[type, ...]
    choices: tuple[Any, ...] | None
    domain: Domain | None
    optional: bool
    element: type | None = None  # a tuple field's element type


def _field_rule(config_name: str, name: str, hint: Any) -> _FieldRule:
    domain = None
    if typing.get_origin(hint) is Annotated:
        hint, *extras = typing.get_args(hint)
        domains = [e for e in extras if isinstance(e, Domain)]
        domain = domains[0] if domains else None
    parts = (
        typing.get_args(hint)
        if isinstance(hint, types.UnionType) or typing.get_origin(hint) is typing.Union
        else (hint,)
    )
    optional = type(None) in parts
    parts = tuple(p for p in parts if p is not type(None))
    choices = None
    if len(parts) == 1 and typing.get_origin(parts[0]) is Literal:
        choices = typing.get_args(parts[0])
        parts = tuple(dict.fromkeys(type(c) for c in choices))
    if len(parts) == 1 and typing.get_origin(parts[0]) is tuple:
        # tuple[str, ...]: a flag taking several names (``--drop_primitives go_to_pose lift``)
        if typing.get_args(parts[0]) != (str, Ellipsis):
            raise TypeError(f"{config_name}.{name}: of tuples only tuple[str, ...] is supported")
        return _FieldRule((tuple,), None, None, optional, str)
    numeric = all(p in (int, float) for p in parts)
    if domain is None and choices is None:
        if numeric:
            domain = Domain.positive
        elif not all(p in (str, bool) for p in parts):
            raise TypeError(
                f"{config_name}.{name}: a field of type {hint} needs its domain in its annotation, "
                "e.g. Annotated[..., Domain.any]"
            )
    return _FieldRule(parts, choices, domain, optional)


def _field_rules(config_type: type) -> dict[str, _FieldRule]:
    """``field -> _FieldRule``, from the dataclass's annotations."""
    hints = get_type_hints(config_type, include_extras=True)
    return {
        f.name: _field_rule(config_type.__name__, f.name, hints[f.name])
        for f in dataclasses.fields(config_type)
    }


def field_domains(config_type: type) -> dict[str, Domain | tuple[Any, ...] | None]:
    """Each field's domain: a :class:`Domain`, a tuple of choices, or ``None`` (its type's any).

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Tiny:
        ...     seed: Annotated[int, Domain.any] = 0
        ...     hidden: int = 32
        ...     logger: Logger = "csv"
        ...     run_dir: str = "runs"
        >>> field_domains(Tiny)
        {'seed': Domain(description='any value'), 'hidden': Domain(description='> 0 and finite'), \
'logger': ('csv', 'tensorboard', 'wandb', 'none'), 'run_dir': None}
    """
    return {
        name: rule.choices if rule.choices is not None else rule.domain
        for name, rule in _field_rules(config_type).items()
    }


def _type_ok(value: Any, rule: _FieldRule) -> bool:
    if value is None:
        return rule.optional
    if isinstance(value, bool):  # a bool is an int to Python, never to a config
        return bool in rule.types
    if isinstance(value, int) and (int in rule.types or float in rule.types):
        return True
    if rule.element is not None:
        return isinstance(value, tuple) and all(isinstance(v, rule.element) for v in value)
    return any(isinstance(value, t) for t in rule.types)


def check_config(cfg: Any) -> None:
    """Check every field of a recipe config against its type and its domain.

    Raises:
        TypeError: a value of the wrong type (``seed="3"``, ``horizon=2.5``, ``hidden=True``).
        ValueError: a value outside its domain (``hidden=0``, ``logger="foo"``).

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Tiny:
        ...     hidden: int = 32
        ...     tau: Annotated[float, Domain.fraction] = 0.01
        ...     layout: Literal["flat", "composite"] = "flat"
        >>> check_config(Tiny(hidden=0))
        Traceback (most recent call last):
        ...
        ValueError: Tiny.hidden must be > 0 and finite, got 0
        >>> check_config(Tiny(tau=2.0))
        Traceback (most recent call last):
        ...
        ValueError: Tiny.tau must be in (0, 1], got 2.0
        >>> check_config(Tiny(layout="wide"))
        Traceback (most recent call last):
        ...
        ValueError: Tiny.layout must be one of ['flat', 'composite'], got 'wide'
        >>> check_config(Tiny(hidden=2.5))
        Traceback (most recent call last):
        ...
        TypeError: Tiny.hidden must be int, got 2.5 (float)
    """
    name = type(cfg).__name__
    for field, rule in _field_rules(type(cfg)).items():
        value = getattr(cfg, field)
        if not _type_ok(value, rule):
            expected = " | ".join(
                [t.__name__ for t in rule.types] + (["None"] if rule.optional else [])
            )
            raise TypeError(
                f"{name}.{field} must be {expected}, got {value!r} ({type(value).__name__})"
            )
        if value is None:
            continue
        if rule.choices is not None:
            if value not in rule.choices:
                raise ValueError(
                    f"{name}.{field} must be one of {list(rule.choices)}, got {value!r}"
                )
            continue
        numeric = isinstance(value, (int, float)) and not isinstance(value, bool)
        if rule.domain is not None and numeric and not rule.domain.accepts(value):
            raise ValueError(f"{name}.{field} must be {rule.domain.description}, got {value!r}")


def check_common(cfg: Any) -> None:
    """Fail at start, with the valid values, on the suite / task / semantics every recipe shares."""
    check_task(cfg.suite, cfg.task)
    semantics = getattr(cfg, "semantics", None)
    if semantics is not None:
        check_semantics(semantics)
    robot = getattr(cfg, "robot", None)
    if robot is not None:
        from torchrl_raps.envs.robosuite import ROBOSUITE_ROBOTS

        if cfg.suite != "robosuite":
            raise ValueError(f"robot={robot!r} is a Robosuite option; suite is {cfg.suite!r}")
        if robot not in ROBOSUITE_ROBOTS:
            raise ValueError(
                f"unknown robosuite robot {robot!r}; valid robots: {list(ROBOSUITE_ROBOTS)}"
            )
    dropped = getattr(cfg, "drop_primitives", ())
    if dropped:
        if getattr(cfg, "action_space", "raps") != "raps":
            raise ValueError(
                f"drop_primitives={list(dropped)} needs action_space='raps' (raw has no primitives)"
            )
        make_library(cfg.suite, cfg.task, semantics, drop_primitives=dropped)  # names checked


def check_logger(logger: str) -> None:
    """Fail at start when ``--logger`` names a logger whose package is not installed.

    The CSV logger needs nothing; TensorBoard and wandb are optional extras of the package.

    Raises:
        ImportError: naming the extra to install (``pip install -e ".[tensorboard]"``).
    """
    if logger not in LOGGER_EXTRAS:
        return
    package, extra = LOGGER_EXTRAS[logger]
    try:
        importlib.import_module(package)
    except ImportError as error:
        raise ImportError(
            f"--logger {logger} needs the {package} package, an optional extra: "
            f'pip install -e ".[{extra}]" (or ".[loggers]" for tensorboard and wandb)'
        ) from error


def check_collector(cfg: Any) -> None:
    """The ``collector`` / ``workers`` / ``frames_per_batch`` fields of a collector-fed recipe."""
    if cfg.collector == "single" and cfg.workers != 1:
        raise ValueError(f"collector='single' has one env; got workers={cfg.workers}")
    if cfg.frames_per_batch % cfg.workers:
        raise ValueError(
            f"frames_per_batch={cfg.frames_per_batch} must be a multiple of workers={cfg.workers}"
        )


def _normalise_bools(config_type: type, argv: Sequence[str]) -> list[str]:
    """``--flag true`` / ``--flag no`` -> ``--flag True`` / ``--flag False`` for bool fields."""
    bools = {f"--{f}" for f, rule in _field_rules(config_type).items() if bool in rule.types}
    out = list(argv)
    for i in range(len(out) - 1):
        if out[i] in bools and out[i + 1].lower() in _TRUE + _FALSE:
            out[i + 1] = "True" if out[i + 1].lower() in _TRUE else "False"
    return out


def parse_config(
    config_type: type[C],
    argv: Sequence[str] | None = None,
    presets: Mapping[str, Mapping[str, Any]] | None = None,
) -> C:
    """Build a recipe config from defaults, an optional ``--preset NAME``, then tyro flags.

    Args:
        config_type: the recipe's config dataclass.
        argv: the command line (``None``: ``sys.argv[1:]``).
        presets: named overrides of the defaults, e.g. ``{"debug": {"suite": "toy"}}``.

    A malformed flag (an unknown name, ``--hidden abc``, a choice not offered) exits like any tyro
    error (status 2); a well-formed value outside its domain raises the config's ``ValueError`` /
    ``TypeError``.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Tiny:
        ...     hidden: int = 32
        ...     '''Units per layer.'''
        ...     resume: bool = False
        >>> parse_config(Tiny, ["--preset", "wide", "--resume", "true"], {"wide": {"hidden": 256}})
        Tiny(hidden=256, resume=True)
    """
    import sys

    presets = presets or {}
    argv = list(sys.argv[1:] if argv is None else argv)
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--preset", choices=sorted(presets), default=None)
    known, rest = pre.parse_known_args(argv)
    description = (config_type.__doc__ or "").strip()
    if presets:
        description += (
            f"\n\n--preset NAME starts from a named set of overrides: {', '.join(sorted(presets))}."
        )
    token = _PARSING.set(True)
    try:
        default = config_type(**presets[known.preset]) if known.preset else config_type()
        cfg = tyro.cli(
            config_type,
            args=_normalise_bools(config_type, rest),
            default=default,
            description=description,
            config=(tyro.conf.FlagConversionOff,),
            use_underscores=True,
        )
    finally:
        _PARSING.reset(token)
    if isinstance(cfg, RecipeConfig):
        cfg.validate()
    return cfg


def resolve_gamma(gamma: float | None, env: Any, action_space: str) -> float:
    """The discount of a recipe: ``gamma`` when given, else the paper's rule for the env.

    RAPS: :func:`~torchrl_raps.objectives.raps_discount` of the env's episode horizon ``H``
    (``1 - 1/H``: 0.8 for 5 primitive calls, 0.933 for 15); raw actions: 0.99.
    """
    if gamma is not None:
        return gamma
    if action_space != "raps":
        return 0.99
    return raps_discount(episode_horizon(env))
