"""Every recipe config field with a value out of its domain fails when the config is built.

The table is generated from each config's ``DOMAINS`` (which :func:`check_config` requires to name
every field), so a new field gets its bad values tried without editing this file. Built in Python a
bad config raises a ``ValueError``/``TypeError`` naming the field and its domain; on the command
line the recipe stops with that error before any env, network or file exists.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys
from pathlib import Path

import pytest

from torchrl_raps.training.config import check_config, parse_config

from _helpers import load_recipe

ROOT = Path(__file__).resolve().parents[1]

RECIPES = {
    "sac": ("examples/sac/sac.py", "SACConfig"),
    "ppo": ("examples/ppo/ppo.py", "PPOConfig"),
    "dreamer": ("examples/dreamer/dreamer.py", "DreamerConfig"),
    "sac_trainer": ("examples/trainers/sac_trainer.py", "SACTrainerConfig"),
    "ppo_trainer": ("examples/trainers/ppo_trainer.py", "PPOTrainerConfig"),
}

BAD_VALUES = {
    "positive": [0, -1],
    "non_negative": [-1],
    "probability": [-0.1, 1.5],
    "fraction": [0, 1.5],
    "open_unit": [0, 1],
    "image_size": [0, 4],
}


def _config_class(recipe: str):
    path, name = RECIPES[recipe]
    return getattr(load_recipe(path), name)


def _cases():
    for recipe in RECIPES:
        config = _config_class(recipe)
        for field in dataclasses.fields(config):
            domain = config.DOMAINS[field.name]
            floating = isinstance(field.default, float) or "float" in str(field.type)
            if isinstance(domain, tuple):
                yield pytest.param(
                    recipe,
                    field.name,
                    "no-such-choice",
                    ValueError,
                    id=f"{recipe}-{field.name}-choice",
                )
            for value in BAD_VALUES.get(domain, []):
                yield pytest.param(
                    recipe, field.name, value, ValueError, id=f"{recipe}-{field.name}-{value}"
                )
            if domain in BAD_VALUES and floating:
                yield pytest.param(
                    recipe, field.name, math.nan, ValueError, id=f"{recipe}-{field.name}-nan"
                )
            if "int" in str(field.type) and "float" not in str(field.type):
                for value in ("3", 2.5, True):
                    yield pytest.param(
                        recipe, field.name, value, TypeError, id=f"{recipe}-{field.name}-{value!r}"
                    )
            if str(field.type).startswith("str"):
                yield pytest.param(
                    recipe, field.name, 3, TypeError, id=f"{recipe}-{field.name}-int"
                )
            if str(field.type) == "bool":
                yield pytest.param(
                    recipe, field.name, "yes", TypeError, id=f"{recipe}-{field.name}-str"
                )


@pytest.mark.parametrize("recipe,field,value,error", list(_cases()))
def test_a_value_out_of_its_domain_fails_when_the_config_is_built(recipe, field, value, error):
    config = _config_class(recipe)
    with pytest.raises(error, match=rf"{config.__name__}\.{field} must be|{field}"):
        config(**{field: value})


@pytest.mark.parametrize("recipe", list(RECIPES))
def test_defaults_and_presets_are_valid_and_every_field_has_a_domain(recipe):
    module = load_recipe(RECIPES[recipe][0])
    config = _config_class(recipe)
    assert set(config.DOMAINS) == {f.name for f in dataclasses.fields(config)}
    check_config(config())
    for overrides in module.PRESETS.values():
        check_config(config(**overrides))


@pytest.mark.parametrize("recipe", ["sac", "ppo", "dreamer"])
@pytest.mark.parametrize(
    "overrides,message",
    [
        ({"suite": "nope"}, "unknown suite 'nope'; valid suites"),
        ({"task": "nope"}, "unknown metaworld task 'nope'; valid tasks"),
        ({"semantics": "nope"}, "unknown semantics 'nope'; valid: \\['paper', 'tuned'\\]"),
    ],
)
def test_unknown_names_list_the_valid_ones(recipe, overrides, message):
    with pytest.raises(ValueError, match=message):
        _config_class(recipe)(**overrides)


def test_cross_field_rules():
    sac = _config_class("sac")
    with pytest.raises(ValueError, match="loss='hybrid' needs action_space='raps'"):
        sac(loss="hybrid", action_space="raw")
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


@pytest.mark.parametrize("recipe", ["sac", "ppo", "dreamer"])
def test_a_bad_flag_exits_before_any_file_is_written(recipe, tmp_path):
    run_dir = tmp_path / "run"
    result = subprocess.run(
        [
            sys.executable,
            RECIPES[recipe][0],
            "--preset",
            "debug",
            "--eval_every",
            "0",
            "--run_dir",
            str(run_dir),
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode != 0
    assert "ValueError" in result.stderr and "eval_every must be > 0" in result.stderr
    assert not run_dir.exists()


def test_help_lists_each_field_with_its_comment():
    result = subprocess.run(
        [sys.executable, "examples/sac/sac.py", "--help"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0
    assert "--init_random_frames" in result.stdout and "paper: 2500 warm-up steps" in result.stdout
    assert "--preset NAME" in result.stdout
