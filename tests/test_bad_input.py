"""Every way of calling the env, the transform or the library wrongly, tried.

Each case must raise ``ValueError`` (or ``TypeError``) whose message names the expected value, and
a rejected step must leave the simulator as it was (``qpos``/``qvel`` compared before and after;
the env still works afterwards). Recipe config fields (SAC/PPO/Dreamer CLIs) are tested elsewhere.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from tensordict import TensorDict

from torchrl_raps.envs import ToyRobotEnv, make_env, primitive_transform_of
from torchrl_raps.primitives import (
    PrimitiveLibrary,
    full_library,
    kitchen_library,
    make_primitive,
    metaworld_library,
    robosuite_library,
)
from torchrl_raps.training import make_collector
from torchrl_raps.transforms import PrimitiveTransform, Stall

LIB = full_library()
K, A = LIB.num_primitives, LIB.num_args  # 14, 23
NAN, INF = float("nan"), float("inf")


def _flat(**changes) -> torch.Tensor:
    action = LIB.encode("lift", 0.05)
    for index, value in changes.get("at", {}).items():
        action[index] = value
    return action


def _onehot(index: int = 0) -> torch.Tensor:
    return torch.eye(K, dtype=torch.int64)[index]


def _composite(primitive=None, args=None) -> TensorDict:
    entries = {}
    if primitive is not None:
        entries["primitive"] = primitive
    if args is not None:
        entries["args"] = args
    return TensorDict(entries, batch_size=[])


# ------------------------------------------------------------------ a step with a bad action
# (id, make_env kwargs, action, exception, message regex)
STEP_CASES = [
    (
        "flat-short",
        {},
        torch.zeros(5),
        ValueError,
        r"expected flat action Bounded\(-1, 1, \(37,\)\) float, got tensor of shape \(5,\)",
    ),
    ("flat-long", {}, torch.zeros(38), ValueError, r"Bounded\(-1, 1, \(37,\)\)"),
    (
        "flat-batched",
        {},
        torch.zeros(1, 37),
        ValueError,
        r"Bounded\(-1, 1, \(37,\)\).*shape \(1, 37\)",
    ),
    ("flat-scalar", {}, torch.tensor(0.0), ValueError, r"Bounded\(-1, 1, \(37,\)\).*shape \(\)"),
    (
        "flat-int",
        {},
        torch.zeros(37, dtype=torch.int64),
        ValueError,
        r"flat action \(K \+ A = 37,\) must be floating point, got dtype torch.int64",
    ),
    (
        "flat-bool",
        {},
        torch.zeros(37, dtype=torch.bool),
        ValueError,
        "must be floating point, got dtype torch.bool",
    ),
    (
        "flat-meta-device",
        {},
        torch.zeros(37, device="meta"),
        ValueError,
        r"on device cpu, got it on meta",
    ),
    ("flat-nan-score", {}, _flat(at={0: NAN}), ValueError, r"must be finite \(no NaN/inf\)"),
    ("flat-inf-score", {}, _flat(at={3: INF}), ValueError, r"must be finite \(no NaN/inf\)"),
    ("flat-neg-inf-score", {}, _flat(at={3: -INF}), ValueError, r"must be finite \(no NaN/inf\)"),
    ("flat-nan-arg", {}, _flat(at={K + 2: NAN}), ValueError, r"must be finite \(no NaN/inf\)"),
    (
        "flat-nan-unused-arg",
        {},
        _flat(at={K + 20: NAN}),
        ValueError,
        r"must be finite \(no NaN/inf\)",
    ),
    ("flat-inf-arg", {}, _flat(at={K: INF}), ValueError, r"must be finite \(no NaN/inf\)"),
    (
        "composite-zeros",
        {"layout": "composite"},
        _composite(torch.zeros(K, dtype=torch.int64), torch.zeros(A)),
        ValueError,
        r"'primitive' must be a one-hot of shape \(14,\) \(one 1, zeros\)",
    ),
    (
        "composite-two-ones",
        {"layout": "composite"},
        _composite(_onehot(0) + _onehot(1), torch.zeros(A)),
        ValueError,
        r"one-hot of shape \(14,\) \(one 1, zeros\)",
    ),
    (
        "composite-a-two",
        {"layout": "composite"},
        _composite(2 * _onehot(0), torch.zeros(A)),
        ValueError,
        r"one-hot of shape \(14,\) \(one 1, zeros\)",
    ),
    (
        "composite-negative",
        {"layout": "composite"},
        _composite(_onehot(0) - _onehot(1), torch.zeros(A)),
        ValueError,
        r"one-hot of shape \(14,\)",
    ),
    (
        "composite-soft",
        {"layout": "composite"},
        _composite(torch.full((K,), 1.0 / K), torch.zeros(A)),
        ValueError,
        r"one-hot of shape \(14,\)",
    ),
    (
        "composite-nan-primitive",
        {"layout": "composite"},
        _composite(torch.full((K,), NAN), torch.zeros(A)),
        ValueError,
        r"'primitive' has NaN/inf",
    ),
    (
        "composite-short-primitive",
        {"layout": "composite"},
        _composite(torch.eye(3, dtype=torch.int64)[0], torch.zeros(A)),
        ValueError,
        r"primitive: OneHot \(14,\) int64.*'primitive' is tensor of shape \(3,\)",
    ),
    (
        "composite-short-args",
        {"layout": "composite"},
        _composite(_onehot(), torch.zeros(3)),
        ValueError,
        r"args: Bounded\(-1, 1, \(23,\)\) float.*'args' is tensor of shape \(3,\)",
    ),
    (
        "composite-no-args",
        {"layout": "composite"},
        _composite(_onehot()),
        ValueError,
        r"'args' is nothing",
    ),
    (
        "composite-nan-args",
        {"layout": "composite"},
        _composite(_onehot(), torch.full((A,), NAN)),
        ValueError,
        r"'args' \(23,\) must be finite",
    ),
    (
        "composite-int-args",
        {"layout": "composite"},
        _composite(_onehot(), torch.zeros(A, dtype=torch.int64)),
        ValueError,
        r"'args' \(23,\) must be floating point",
    ),
    (
        "composite-flat-given",
        {"layout": "composite"},
        _flat(),
        ValueError,
        r"composite action \{primitive: OneHot \(14,\)",
    ),
    (
        "flat-composite-given",
        {},
        _composite(_onehot(), torch.zeros(A)),
        ValueError,
        r"expected flat action Bounded\(-1, 1, \(37,\)\)",
    ),
    (
        "raw-short",
        {"action_space": "raw"},
        torch.zeros(3),
        ValueError,
        r"expects a raw action of shape \(7,\) in \[-1, 1\] \(\[dx, dy, dz, drx, dry, drz, "
        r"grip\]\)",
    ),
    (
        "raw-int",
        {"action_space": "raw"},
        torch.zeros(7, dtype=torch.int64),
        ValueError,
        "raw action must be floating point, got dtype torch.int64",
    ),
    (
        "raw-nan",
        {"action_space": "raw"},
        torch.full((7,), NAN),
        ValueError,
        "raw action must be finite",
    ),
    (
        "raw-inf",
        {"action_space": "raw"},
        torch.tensor([0, 0, 0, 0, 0, 0, INF]),
        ValueError,
        "raw action must be finite",
    ),
]


def _raises_exactly(error: type[Exception], match: str, call) -> None:
    """``call()`` raises exactly ``error`` (one of the two documented kinds), matching ``match``."""
    with pytest.raises((ValueError, TypeError), match=match) as raised:
        call()
    assert raised.type is error, f"raised {raised.type.__name__}, the table says {error.__name__}"


def _sim(env):
    data = env.base_env.data
    return data.qpos.copy(), data.qvel.copy(), data.mocap_pos.copy(), env.base_env.episode_steps


@pytest.mark.parametrize(
    "kwargs, action, error, match", [c[1:] for c in STEP_CASES], ids=[c[0] for c in STEP_CASES]
)
def test_a_bad_action_raises_and_leaves_the_simulator_unchanged(kwargs, action, error, match):
    env = make_env("toy", "lift", seed=0, **kwargs)
    try:
        td = env.reset()
        before = _sim(env)
        if isinstance(action, torch.Tensor) and action.device != td.device:
            td = td.clear_device_()  # a TensorDict on cpu would move (or fail to move) it itself
        td["action"] = action
        _raises_exactly(error, match, lambda: env.step(td))
        after = _sim(env)
        for was, now in zip(before, after):
            np.testing.assert_array_equal(now, was)
        # the env still works afterwards
        if kwargs.get("action_space") == "raw":
            td["action"] = torch.zeros(7)
            assert not env.step(td)["next", "done"].item()
        else:
            lib = primitive_transform_of(env).library
            good = lib.encode("lift", 0.05)
            td["action"] = (
                TensorDict(lib.split_flat(good), [])
                if kwargs.get("layout") == "composite"
                else good
            )
            assert env.step(td)["next", "low_level_steps"].item() == 100
    finally:
        env.close()


# ------------------------------------------------------------------ a bad call
def _dup_library():
    lift = make_primitive("lift", 1.0)
    return PrimitiveLibrary([lift, make_primitive("drop", 1.0), lift])


# (id, call, exception, message regex)
CALL_CASES = [
    # make_env: names
    (
        "unknown-suite",
        lambda: make_env("mujoco", "lift"),
        ValueError,
        r"unknown suite 'mujoco'; valid suites: \['toy', 'metaworld', 'robosuite', 'kitchen'\]",
    ),
    (
        "unknown-suite-none",
        lambda: make_env(None, "lift"),
        ValueError,
        r"unknown suite None; valid suites",
    ),
    (
        "unknown-task",
        lambda: make_env("toy", "stack"),
        ValueError,
        r"unknown toy task 'stack'; valid tasks: \['reach', 'lift'\]",
    ),
    (
        "unknown-task-int",
        lambda: make_env("toy", 3),
        ValueError,
        r"unknown toy task 3; valid tasks",
    ),
    (
        "unknown-semantics",
        lambda: make_env("toy", "lift", semantics="authors"),
        ValueError,
        r"unknown semantics 'authors'; valid: \['paper', 'tuned'\]",
    ),
    (
        "unknown-action-space",
        lambda: make_env("toy", "lift", action_space="joint"),
        ValueError,
        r"action_space must be 'raps' or 'raw', got 'joint'",
    ),
    (
        "unknown-layout",
        lambda: make_env("toy", "lift", layout="dense"),
        ValueError,
        r"layout must be 'flat' or 'composite', got 'dense'",
    ),
    (
        "unknown-reward",
        lambda: make_env("toy", "lift", reward="mean"),
        ValueError,
        r"reward must be one of \('sum', 'any', 'last'\), got 'mean'",
    ),
    (
        "unknown-suite-kwarg",
        lambda: make_env("toy", "lift", robot="Sawyer"),
        TypeError,
        r"unexpected keyword argument 'robot'",
    ),
    # make_env: numbers
    (
        "horizon-negative",
        lambda: make_env("toy", "lift", horizon=-1),
        ValueError,
        r"horizon must be a positive int \(outer steps\) or None, got -1",
    ),
    (
        "horizon-zero",
        lambda: make_env("toy", "lift", horizon=0),
        ValueError,
        r"horizon must be a positive int \(outer steps\) or None, got 0",
    ),
    (
        "horizon-float",
        lambda: make_env("toy", "lift", horizon=2.5),
        ValueError,
        r"horizon must be a positive int .* got 2.5",
    ),
    (
        "horizon-bool",
        lambda: make_env("toy", "lift", horizon=True),
        ValueError,
        r"horizon must be a positive int .* got True",
    ),
    (
        "horizon-str",
        lambda: make_env("toy", "lift", horizon="5"),
        ValueError,
        r"horizon must be a positive int .* got '5'",
    ),
    (
        "image-size-zero",
        lambda: make_env("toy", "lift", image_size=0),
        ValueError,
        r"image_size must be an int >= 8 \(pixels a side\), got 0",
    ),
    (
        "image-size-float",
        lambda: make_env("toy", "lift", image_size=64.0),
        ValueError,
        r"image_size must be an int >= 8 .* got 64.0",
    ),
    (
        "video-size-zero",
        lambda: make_env("toy", "lift", video_size=0),
        ValueError,
        r"video_size must be an int >= 8 or None, got 0",
    ),
    (
        "seed-str",
        lambda: make_env("toy", "lift", seed="3"),
        ValueError,
        r"seed must be a non-negative int or None, got '3'",
    ),
    (
        "seed-float",
        lambda: make_env("toy", "lift", seed=3.0),
        ValueError,
        r"seed must be a non-negative int or None, got 3.0",
    ),
    (
        "seed-bool",
        lambda: make_env("toy", "lift", seed=True),
        ValueError,
        r"seed must be a non-negative int or None, got True",
    ),
    (
        "seed-negative",
        lambda: make_env("toy", "lift", seed=-1),
        ValueError,
        r"seed must be a non-negative int or None, got -1",
    ),
    (
        "tolerance-zero",
        lambda: make_env("toy", "lift", tolerance=0),
        ValueError,
        r"tolerance must be finite and > 0 \(metres / radians\) or None, got 0",
    ),
    (
        "tolerance-negative",
        lambda: make_env("toy", "lift", tolerance=-0.01),
        ValueError,
        r"tolerance must be finite and > 0 .* got -0.01",
    ),
    (
        "tolerance-nan",
        lambda: make_env("toy", "lift", tolerance=NAN),
        ValueError,
        r"tolerance must be finite and > 0 .* got nan",
    ),
    (
        "tolerance-inf",
        lambda: make_env("toy", "lift", tolerance=INF),
        ValueError,
        r"tolerance must be finite and > 0 .* got inf",
    ),
    (
        "tolerance-bool",
        lambda: make_env("toy", "lift", tolerance=True),
        ValueError,
        r"tolerance must be finite and > 0 .* got True",
    ),
    (
        "tolerance-str",
        lambda: make_env("toy", "lift", tolerance="0.01"),
        ValueError,
        r"tolerance must be finite and > 0 .* got '0.01'",
    ),
    (
        "stall-window-zero",
        lambda: make_env("toy", "lift", stall=(0, 1e-3)),
        ValueError,
        r"Stall needs an int window >= 1 \(steps\) and a finite distance > 0, got window=0, "
        r"distance=0.001",
    ),
    (
        "stall-window-float",
        lambda: make_env("toy", "lift", stall=(2.5, 1e-3)),
        ValueError,
        r"Stall needs an int window >= 1 .* got window=2.5",
    ),
    (
        "stall-distance-negative",
        lambda: make_env("toy", "lift", stall=(10, -1.0)),
        ValueError,
        r"Stall needs .* distance > 0, got window=10, distance=-1.0",
    ),
    (
        "stall-distance-nan",
        lambda: Stall(10, NAN),
        ValueError,
        r"finite distance > 0, got window=10, distance=nan",
    ),
    (
        "stall-too-many",
        lambda: make_env("toy", "lift", stall=(10, 1e-3, 5)),
        ValueError,
        r"stall must be a Stall or \(window, distance\), got \(10, 0.001, 5\)",
    ),
    (
        "max-episode-steps-negative",
        lambda: ToyRobotEnv("lift", max_episode_steps=-5),
        ValueError,
        r"max_episode_steps must be an int >= 1 or None, got -5",
    ),
    (
        "max-episode-steps-float",
        lambda: ToyRobotEnv("lift", max_episode_steps=2.5),
        ValueError,
        r"max_episode_steps must be an int >= 1 or None, got 2.5",
    ),
    (
        "library-not-a-library",
        lambda: make_env("toy", "lift", library="full"),
        TypeError,
        r"library must be a PrimitiveLibrary, got str",
    ),
    # the transform
    (
        "transform-library-list",
        lambda: PrimitiveTransform([make_primitive("lift", 1.0)]),
        TypeError,
        r"library must be a PrimitiveLibrary, got list",
    ),
    (
        "transform-tolerance-zero",
        lambda: PrimitiveTransform(LIB, tolerance=0.0),
        ValueError,
        r"tolerance must be finite and > 0",
    ),
    (
        "transform-rotating-library-on-4d",
        lambda: make_env("toy", "lift", has_rotation=False),
        ValueError,
        r"need a 7-D raw action \[dx, dy, dz, drx, dry, drz, grip\]",
    ),
    # the library
    (
        "library-duplicates",
        _dup_library,
        ValueError,
        r"primitive names must be unique, got \['lift', 'drop', 'lift'\] \(twice: \['lift'\]\)",
    ),
    (
        "library-empty",
        lambda: PrimitiveLibrary([]),
        ValueError,
        "a PrimitiveLibrary needs at least one primitive",
    ),
    (
        "library-not-primitives",
        lambda: PrimitiveLibrary(["lift"]),
        TypeError,
        r"a PrimitiveLibrary takes Primitive objects, got str",
    ),
    (
        "library-gain-zero",
        lambda: PrimitiveLibrary([make_primitive("lift", 1.0)], position_gain=0),
        ValueError,
        r"position_gain must be in \(0, 10\] or None, got 0",
    ),
    (
        "library-gain-nan",
        lambda: PrimitiveLibrary([make_primitive("lift", 1.0)], rotation_gain=NAN),
        ValueError,
        r"rotation_gain must be in \(0, 10\] or None, got nan",
    ),
    (
        "library-gain-bool",
        lambda: PrimitiveLibrary([make_primitive("lift", 1.0)], position_gain=True),
        ValueError,
        r"position_gain must be in \(0, 10\] or None, got True",
    ),
    (
        "library-unknown-semantics",
        lambda: metaworld_library(semantics="authors"),
        ValueError,
        r"unknown semantics 'authors'; valid: \['paper', 'tuned'\]",
    ),
    (
        "library-unknown-robosuite-task",
        lambda: robosuite_library(task="Stack"),
        ValueError,
        r"unknown robosuite task 'Stack'; valid: \['Lift', 'Door'\]",
    ),
    (
        "library-horizon-negative",
        lambda: kitchen_library(horizons={"lift": -1.0}),
        ValueError,
        r"horizons\['lift'\] must be positive finite simulated seconds, got -1.0",
    ),
    (
        "library-horizon-str",
        lambda: metaworld_library(horizons={"lift": "5"}),
        ValueError,
        r"horizons\['lift'\] must be positive finite simulated seconds, got '5'",
    ),
    (
        "library-horizon-nan",
        lambda: full_library(horizons={"lift": NAN}),
        ValueError,
        r"horizons\['lift'\] must be positive finite simulated seconds, got nan",
    ),
    (
        "library-horizon-unknown",
        lambda: full_library(horizons={"teleport": 1.0}),
        ValueError,
        r"horizons given for primitives not in this library: \['teleport'\]",
    ),
    (
        "library-max-translation-negative",
        lambda: full_library(max_translation=-0.1),
        ValueError,
        r"max_translation must be a finite number > 0 \(metres\), got -0.1",
    ),
    (
        "make-primitive-unknown",
        lambda: make_primitive("teleport", 1.0),
        ValueError,
        r"unknown primitive 'teleport'; valid names: \['grasp', 'release', 'lift'",
    ),
    (
        "make-primitive-horizon-negative",
        lambda: make_primitive("lift", -1.0),
        ValueError,
        r"lift: horizon must be positive simulated seconds, got -1.0",
    ),
    (
        "make-primitive-horizon-inf",
        lambda: make_primitive("lift", INF),
        ValueError,
        r"lift: horizon must be positive simulated seconds, got inf",
    ),
    (
        "make-primitive-horizon-bool",
        lambda: make_primitive("lift", True),
        ValueError,
        r"lift: horizon must be positive simulated seconds, got True",
    ),
    (
        "unknown-primitive-index",
        lambda: LIB.index("teleport"),
        ValueError,
        r"unknown primitive 'teleport'; this library has \['grasp', 'release', 'lift'",
    ),
    (
        "unknown-primitive-by-number",
        lambda: LIB.primitive(99),
        ValueError,
        r"primitive index 99 out of range: this library has 14 primitives \(0 to 13\)",
    ),
    (
        "unknown-primitive-negative",
        lambda: LIB.arg_slice(-20),
        ValueError,
        r"primitive index -20 out of range: this library has 14 primitives",
    ),
    (
        "max-steps-period-zero",
        lambda: LIB.max_steps(0.0),
        ValueError,
        r"control_period must be a finite number of seconds > 0, got 0.0",
    ),
    (
        "encode-unknown",
        lambda: LIB.encode("teleport", 0.1),
        ValueError,
        r"unknown primitive 'teleport'; this library has",
    ),
    (
        "encode-too-many-args",
        lambda: LIB.encode("lift", 0.1, 0.2),
        ValueError,
        r"takes 1 args \('z',\), got 2",
    ),
    (
        "encode-too-few-args",
        lambda: LIB.encode("go_to_pose"),
        ValueError,
        r"takes 3 args \('x', 'y', 'z'\), got 0",
    ),
    (
        "encode-out-of-range-high",
        lambda: LIB.encode("lift", 0.5),
        ValueError,
        r"lift\(0.5\) out of range: z in \[0, 0.3\]",
    ),
    (
        "encode-out-of-range-low",
        lambda: LIB.encode("lift", -0.1),
        ValueError,
        r"lift\(-0.1\) out of range: z in \[0, 0.3\]",
    ),
    (
        "encode-nan",
        lambda: LIB.encode("lift", NAN),
        ValueError,
        r"lift\(nan\) out of range: z in \[0, 0.3\]",
    ),
    (
        "encode-inf",
        lambda: LIB.encode("go_to_pose", 0.0, INF, 0.0),
        ValueError,
        r"out of range: x in \[-0.3, 0.3\], y in \[-0.3, 0.3\]",
    ),
    (
        "encode-str-arg",
        lambda: LIB.encode("lift", "0.1"),
        TypeError,
        r"lift takes real numbers \('z',\), got \['0.1'\]",
    ),
    (
        "encode-bool-arg",
        lambda: LIB.encode("grasp", True),
        TypeError,
        r"grasp takes real numbers \('d',\), got \[True\]",
    ),
    (
        "encode-composite-out-of-range",
        lambda: LIB.encode_composite("lift", 1.0),
        ValueError,
        r"z in \[0, 0.3\]",
    ),
    (
        "decode-short",
        lambda: LIB.decode(torch.zeros(3)),
        ValueError,
        r"expected flat action \(K \+ A = 37,\), got shape \(3,\)",
    ),
    (
        "decode-int",
        lambda: LIB.decode(np.zeros(37, dtype=np.int64)),
        ValueError,
        r"must be floating point, got dtype int64",
    ),
    (
        "decode-nan",
        lambda: LIB.decode(np.full(37, NAN)),
        ValueError,
        r"must be finite \(no NaN/inf\)",
    ),
    (
        "decode-composite-not-one-hot",
        lambda: LIB.decode_composite(torch.ones(K), torch.zeros(A)),
        ValueError,
        r"one-hot of shape \(14,\)",
    ),
    (
        "decode-composite-short-args",
        lambda: LIB.decode_composite(_onehot(), torch.zeros(2)),
        ValueError,
        r"expected 'args' \(23,\), got shape \(2,\)",
    ),
    # collectors (not recipe configs): budgets
    (
        "collector-frames-zero",
        lambda: make_collector(lambda: None, frames_per_batch=0),
        ValueError,
        r"frames_per_batch must be positive, got 0",
    ),
    (
        "collector-workers-zero",
        lambda: make_collector(lambda: None, kind="sync", num_workers=0, frames_per_batch=4),
        ValueError,
        r"num_workers must be a positive int, got 0",
    ),
    (
        "collector-unknown-kind",
        lambda: make_collector(lambda: None, kind="threads", frames_per_batch=4),
        ValueError,
        r"kind must be one of \('single', 'sync', 'async', 'ray'\), got 'threads'",
    ),
]


@pytest.mark.parametrize(
    "call, error, match", [c[1:] for c in CALL_CASES], ids=[c[0] for c in CALL_CASES]
)
def test_a_bad_call_raises_a_message_naming_the_expected_value(call, error, match):
    _raises_exactly(error, match, call)


def test_every_case_has_an_id_of_its_own():
    """pytest would give a repeated id a numbered suffix: a copied case would hide as a new one."""
    ids = [c[0] for c in STEP_CASES + CALL_CASES]
    assert sorted(i for i in set(ids) if ids.count(i) > 1) == []


@pytest.mark.slow
def test_bad_actions_on_metaworld_leave_its_simulator_unchanged(monkeypatch, tmp_path):
    """The same checks on a real suite: nothing reaches MuJoCo."""
    pytest.importorskip("metaworld")
    monkeypatch.chdir(tmp_path)  # MuJoCo writes MUJOCO_LOG.TXT into the working directory
    env = make_env("metaworld", "drawer-close", seed=0)
    try:
        lib = primitive_transform_of(env).library
        k = lib.num_primitives
        nan_score, inf_arg = lib.encode("lift", 0.1), lib.encode("lift", 0.1)
        nan_score[0], inf_arg[k] = NAN, INF
        cases = [
            (nan_score, r"must be finite \(no NaN/inf\)"),
            (inf_arg, r"must be finite \(no NaN/inf\)"),
            (torch.zeros(lib.flat_dim + 1), rf"flat action Bounded\(-1, 1, \({lib.flat_dim},\)\)"),
            (
                lib.encode("lift", 0.1).to(torch.int32),
                "must be floating point, got dtype torch.int32",
            ),
        ]
        td = env.reset()
        for action, match in cases:
            before = _sim(env)
            td["action"] = action
            with pytest.raises(ValueError, match=match):
                env.step(td)
            for was, now in zip(before, _sim(env)):
                np.testing.assert_array_equal(now, was)
        td["action"] = lib.encode("lift", 0.1)
        assert env.step(td)["next", "low_level_steps"].item() > 0
    finally:
        env.close()
