"""Every recipe config: each field's bad values fail with their exact message when the config is
built, each field's docstring is its ``--help`` text, and a bad start writes nothing.

The bad values come from each field's domain (:func:`~torchrl_raps.training.config.field_domains`),
so a new field gets its bad values tried without editing this file. Built in Python a bad config
raises a ``ValueError``/``TypeError`` naming the field and its domain; on the command line the
recipe stops with that error before any env, network or file exists.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import math
import subprocess
import sys
import textwrap
import types
import typing
from pathlib import Path

import pytest

from torchrl_raps.training.config import Domain, check_config, field_domains, parse_config

from _helpers import load_recipe

ROOT = Path(__file__).resolve().parents[1]

RECIPES = {
    "sac": ("examples/sac/sac.py", "SACConfig"),
    "ppo": ("examples/ppo/ppo.py", "PPOConfig"),
    "dreamer": ("examples/dreamer/dreamer.py", "DreamerConfig"),
    "sac_trainer": ("examples/trainers/sac_trainer.py", "SACTrainerConfig"),
    "ppo_trainer": ("examples/trainers/ppo_trainer.py", "PPOTrainerConfig"),
}

#: Values outside each domain (NaN is tried on every float field with a domain).
BAD_VALUES = {
    Domain.positive: [0, -1],
    Domain.non_negative: [-1],
    Domain.probability: [-0.1, 1.5],
    Domain.fraction: [0, 1.5],
    Domain.open_unit: [0, 1],
    Domain.image_size: [0, 4],
    Domain.any: [],
}


def _config_class(recipe: str):
    path, name = RECIPES[recipe]
    return getattr(load_recipe(path), name)


def _value_types(config, field: str) -> tuple[list[str], bool]:
    """The type names a field accepts, as the annotation spells them, and whether None is one."""
    hint = typing.get_type_hints(config)[field]
    parts = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    names = []
    for part in parts:
        if typing.get_origin(part) is typing.Literal:
            names += [type(c).__name__ for c in typing.get_args(part)]
        elif part is not type(None):
            names.append(part.__name__)
    return list(dict.fromkeys(names)), type(None) in parts


def _bad_values(config):
    """``(field, value, error type, exact message)`` for every field of ``config``."""
    name = config.__name__
    for field, domain in field_domains(config).items():
        names, optional = _value_types(config, field)
        expected = " | ".join(names + (["None"] if optional else []))
        wrong = {"str": 3, "bool": "yes"}.get(names[0], "3")
        wrong_types = [wrong] + ([2.5, True] if names == ["int"] else [])
        for value in wrong_types:
            message = f"{name}.{field} must be {expected}, got {value!r} ({type(value).__name__})"
            yield field, value, TypeError, message
        if isinstance(domain, tuple):
            message = f"{name}.{field} must be one of {list(domain)}, got 'no-such-choice'"
            yield field, "no-such-choice", ValueError, message
        elif isinstance(domain, Domain):
            floating = "float" in names
            for value in BAD_VALUES[domain] + (
                [math.nan] if floating and BAD_VALUES[domain] else []
            ):
                value = float(value) if floating else value
                yield (
                    field,
                    value,
                    ValueError,
                    f"{name}.{field} must be {domain.description}, got {value!r}",
                )


@pytest.mark.parametrize("recipe", list(RECIPES))
def test_every_bad_value_of_every_field_fails_with_its_message(recipe):
    config = _config_class(recipe)
    wrong = []
    tried = 0
    for field, value, error, message in _bad_values(config):
        tried += 1
        try:
            config(**{field: value})
        except error as raised:
            if str(raised) != message:
                wrong.append(f"{field}={value!r}: {raised!s} != {message}")
        else:
            wrong.append(f"{field}={value!r}: no {error.__name__}")
    assert not wrong, "\n".join(wrong)
    assert tried >= 2 * len(dataclasses.fields(config))  # a type error and a domain error at least


@pytest.mark.parametrize("recipe", list(RECIPES))
def test_defaults_and_presets_are_valid_and_every_field_has_a_domain(recipe):
    module = load_recipe(RECIPES[recipe][0])
    config = _config_class(recipe)
    assert list(field_domains(config)) == [f.name for f in dataclasses.fields(config)]
    check_config(config())
    for overrides in module.PRESETS.values():
        check_config(config(**overrides))


def test_a_field_of_a_type_without_a_default_domain_must_declare_one():
    @dataclasses.dataclass
    class Tiny:
        sizes: tuple = (1, 2)

    with pytest.raises(TypeError, match=r"Tiny\.sizes: a field of type .* needs its domain"):
        check_config(Tiny())


@pytest.mark.parametrize("recipe", ["sac", "ppo", "dreamer"])
@pytest.mark.parametrize(
    "overrides,message",
    [
        ({"suite": "nope"}, "unknown suite 'nope'; valid suites"),
        ({"task": "nope"}, "unknown metaworld task 'nope'; valid tasks"),
        ({"semantics": "nope"}, "unknown semantics 'nope'; valid: \\['paper', 'tuned'\\]"),
        ({"resume": True, "overwrite": True}, "overwrite=True deletes it: choose one"),
        ({"drop_primitives": ("dummy",)}, "cannot drop \\['dummy'\\]: this library has"),
        ({"robot": "UR5e"}, "robot='UR5e' is a Robosuite option; suite is 'metaworld'"),
        (
            {"suite": "robosuite", "task": "Lift", "robot": "R2D2"},
            "unknown robosuite robot 'R2D2'; valid robots: \\['Panda'",
        ),
        ({"action_space": "raw", "drop_primitives": ("go_to_pose",)}, "needs action_space='raps'"),
    ],
)
def test_unknown_names_list_the_valid_ones(recipe, overrides, message):
    with pytest.raises(ValueError, match=message):
        _config_class(recipe)(**overrides)


def test_cross_field_rules():
    ppo = _config_class("ppo")
    with pytest.raises(ValueError, match="must be a multiple of workers"):
        ppo(workers=3, frames_per_batch=500)
    trainer = _config_class("ppo_trainer")
    with pytest.raises(ValueError, match="collector='single' has one env"):
        trainer(collector="single", workers=2)
    with pytest.raises(ValueError, match="multiple of minibatch_size"):
        trainer(frames_per_batch=500, minibatch_size=30)


def test_parse_config_presets_then_flags_and_lowercase_bools():
    sac = _config_class("sac")
    cfg = parse_config(
        sac,
        ["--preset", "debug", "--hidden", "48", "--resume", "true", "--budget_minutes", "None"],
        load_recipe(RECIPES["sac"][0]).PRESETS,
    )
    assert (cfg.suite, cfg.hidden, cfg.resume, cfg.budget_minutes) == ("toy", 48, True, None)


# ---------------------------------------------------------------------------- a bad start
@pytest.mark.parametrize("recipe", ["sac", "ppo", "dreamer"])
@pytest.mark.parametrize(
    "flags, message",
    [
        (["--suite", "atari"], "unknown suite 'atari'; valid suites: "),
        (["--task", "no-such-task"], "unknown toy task 'no-such-task'; valid tasks: "),
        (["--budget_minutes", "-1"], "{config}.budget_minutes must be > 0 and finite, got -1.0"),
        (["--eval_every", "0"], "{config}.eval_every must be > 0 and finite, got 0"),
    ],
)
def test_bad_config_fails_at_start_and_writes_nothing(tmp_path, recipe, flags, message):
    module = load_recipe(RECIPES[recipe][0])
    run_dir = tmp_path / "bad"
    with pytest.raises(ValueError) as raised:
        module.main(["--preset", "debug", "--run_dir", str(run_dir), *flags])
    assert str(raised.value).startswith(message.format(config=RECIPES[recipe][1]))
    assert not run_dir.exists()


@pytest.mark.parametrize("recipe", ["sac", "ppo", "dreamer"])
def test_a_choice_not_offered_exits_listing_the_choices_and_writes_nothing(
    recipe, tmp_path, capsys
):
    module = load_recipe(RECIPES[recipe][0])
    run_dir = tmp_path / "bad"
    with pytest.raises(SystemExit) as exited:
        module.main(["--preset", "debug", "--action_space", "joint", "--run_dir", str(run_dir)])
    assert exited.value.code == 2
    err = " ".join(capsys.readouterr().err.split())
    assert "--action_space" in err and "raps" in err and "raw" in err
    assert not run_dir.exists()


@pytest.mark.slow  # a subprocess
def test_a_bad_flag_on_the_command_line_exits_before_any_file_is_written(tmp_path):
    run_dir = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, RECIPES["sac"][0], "--preset", "debug", "--eval_every", "0"]
        + ["--run_dir", str(run_dir)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode != 0
    assert "ValueError: SACConfig.eval_every must be > 0 and finite, got 0" in result.stderr
    assert not run_dir.exists()


# ---------------------------------------------------------------------------- --help
def _field_docstrings(config) -> dict[str, str]:
    """Each field's docstring, read from the source (the string under the field), base classes
    first: what the recipe's author wrote, independent of how tyro reads it.
    """
    docs: dict[str, str] = {}
    for cls in reversed(config.__mro__):
        if not dataclasses.is_dataclass(cls):
            continue
        body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
        for statement, following in zip(body, body[1:]):
            if (
                isinstance(statement, ast.AnnAssign)
                and isinstance(following, ast.Expr)
                and isinstance(following.value, ast.Constant)
                and isinstance(following.value.value, str)
            ):
                docs[statement.target.id] = " ".join(following.value.value.split())
    return docs


def _help_entries(text: str) -> dict[str, str]:
    """``--help``'s text of each flag, whitespace collapsed (the box wraps lines anywhere)."""
    entries: dict[str, list[str]] = {}
    current = None
    for line in text.splitlines():
        content = line.replace("│", "").rstrip()  # the box of a terminal; none when piped
        stripped = content.lstrip()
        indent = len(content) - len(stripped)
        if stripped.startswith("--") and indent < 4:
            flag, _, rest = stripped.partition(" ")
            current = flag[2:]
            entries[current] = [rest]
        elif current is not None and stripped and indent >= 4:
            entries[current].append(stripped)
        else:
            current = None
    return {flag: " ".join(" ".join(parts).split()) for flag, parts in entries.items()}


@pytest.mark.parametrize("recipe", list(RECIPES))
def test_help_shows_each_field_with_its_own_docstring_and_no_other(recipe, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "120")
    module = load_recipe(RECIPES[recipe][0])
    config = _config_class(recipe)
    with pytest.raises(SystemExit) as exited:
        parse_config(config, ["--help"], module.PRESETS)
    assert exited.value.code == 0
    out = capsys.readouterr().out
    entries = _help_entries(out)
    docs = _field_docstrings(config)
    fields = [f.name for f in dataclasses.fields(config)]
    assert sorted(docs) == sorted(fields), "every field has a docstring"
    assert "--preset NAME" in out
    for field in fields:
        assert field in entries, f"--{field} is not in --help"
        assert docs[field] in entries[field], f"--{field}: {entries[field]!r}"
        others = [other for other in fields if other != field and docs[other] in entries[field]]
        assert not others, f"--{field} shows the docstring of {others}"
