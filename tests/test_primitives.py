"""The primitive library: layout, encode/decode, ranges, presets (no simulator)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from torchrl_raps.primitives import (
    PRIMITIVE_NAMES,
    RobotState,
    full_library,
    kitchen_library,
    make_primitive,
    metaworld_library,
    robosuite_library,
)
from torchrl_raps.primitives.quaternion import quat_angle_between

# the layout tests below were written against the tuned ranges (on Metaworld's 12.5 ms step)
TUNED = {"semantics": "tuned", "control_period": 0.0125}


def _state():
    return RobotState(np.array([0.1, 0.2, 0.3]), np.array([1.0, 0.0, 0.0, 0.0]), 1.0)


def test_the_papers_fourteen_primitives():
    assert len(PRIMITIVE_NAMES) == 14
    lib = full_library()
    assert lib.names == PRIMITIVE_NAMES
    assert lib.primitive("top_grasp").arg_names == ("x", "y", "z", "d")
    assert lib.primitive("angled_forward_grasp").arg_names == ("theta", "x", "y", "d")
    assert lib.primitive("x_twist").low == (-math.pi,) and lib.primitive("x_twist").high == (
        math.pi,
    )


@pytest.mark.parametrize(
    "factory, k, has, lacks",
    [
        (metaworld_library, 10, {"top_grasp", "go_to_pose"}, {"x_twist", "y_twist", "top_z_grasp"}),
        (robosuite_library, 10, {"top_z_grasp"}, {"x_twist", "top_grasp", "angled_forward_grasp"}),
        (
            kitchen_library,
            12,
            {"x_twist", "y_twist", "angled_forward_grasp"},
            {"top_grasp", "top_z_grasp"},
        ),
    ],
)
def test_suite_presets_follow_the_paper(factory, k, has, lacks):
    lib = factory()
    assert lib.num_primitives == k
    assert has <= set(lib.names) and not (lacks & set(lib.names))
    assert lib.flat_dim == k + sum(p.num_args for p in lib.primitives)


def test_arg_slices_tile_the_args():
    lib = metaworld_library()
    covered = []
    for name in lib.names:
        sl = lib.arg_slice(name)
        assert sl.stop - sl.start == lib.primitive(name).num_args
        covered.extend(range(sl.start, sl.stop))
    assert covered == list(range(lib.num_args))


def test_encode_decode_round_trip_in_physical_units():
    lib = metaworld_library(**TUNED)
    action = lib.encode("top_grasp", 0.05, -0.1, 0.2, 0.8)
    assert action.shape == (lib.flat_dim,) and action.dtype == torch.float32
    decision = lib.decode(action)
    assert decision.name == "top_grasp" and decision.index == lib.index("top_grasp")
    np.testing.assert_allclose(decision.physical_args, [0.05, -0.1, 0.2, 0.8], atol=1e-6)


@pytest.mark.parametrize(
    "factory", [metaworld_library, kitchen_library], ids=["metaworld", "kitchen"]
)
def test_a_library_without_the_dummy_decodes_the_rest_as_the_whole_library_does(factory):
    whole = factory()
    smaller = whole.without(["go_to_pose"])
    assert "go_to_pose" not in smaller.names and smaller.num_primitives == whole.num_primitives - 1
    assert smaller.num_args == whole.num_args - whole.primitive("go_to_pose").num_args
    # Kitchen lays its args out in another order than its one-hot: that order is kept, less one
    assert smaller.arg_order == tuple(n for n in whole.arg_order if n != "go_to_pose")
    assert smaller.score_scale == whole.score_scale and smaller.semantics == whole.semantics
    rng = np.random.default_rng(0)
    for name in smaller.names:
        primitive = smaller.primitive(name)
        args = [float(rng.uniform(lo, hi)) for lo, hi in zip(primitive.low, primitive.high)]
        ours, theirs = (
            smaller.decode(smaller.encode(name, *args)),
            whole.decode(whole.encode(name, *args)),
        )
        assert ours.name == theirs.name == name
        np.testing.assert_allclose(ours.physical_args, theirs.physical_args, atol=1e-6)


def test_dropping_an_unknown_or_every_primitive_is_refused_with_the_names():
    lib = metaworld_library()
    with pytest.raises(
        ValueError, match=r"cannot drop \['dummy'\]: this library has \['go_to_pose'"
    ):
        lib.without(["dummy"])
    with pytest.raises(ValueError, match="would leave no primitive"):
        lib.without(lib.names)
    assert lib.without("go_to_pose").names == lib.names[1:]  # one name, not its letters


def test_composite_encoding_matches_flat():
    lib = kitchen_library()
    flat = lib.encode("x_twist", 0.3)
    comp = lib.encode_composite("x_twist", 0.3)
    assert comp["primitive"].dtype == torch.int64 and comp["primitive"].sum() == 1
    a, b = lib.decode(flat), lib.decode_composite(comp["primitive"], comp["args"])
    assert a.index == b.index
    np.testing.assert_array_equal(a.physical_args, b.physical_args)


def test_out_of_range_args_are_clipped_on_decode():
    lib = metaworld_library(**TUNED)
    action = lib.encode("lift", 0.3)
    action[lib.num_primitives + lib.arg_slice("lift").start] = 7.0
    assert lib.decode(action).physical_args[0] == pytest.approx(0.3)


def test_argmax_of_scores_picks_the_primitive():
    lib = metaworld_library()
    action = torch.zeros(lib.flat_dim)
    action[: lib.num_primitives] = torch.linspace(-1, 0.5, lib.num_primitives)
    assert lib.decode(action).index == lib.num_primitives - 1


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda lib: lib.encode("teleport", 0.1), "unknown primitive 'teleport'.*go_to_pose"),
        (lambda lib: lib.encode("lift", 0.1, 0.2), r"takes 1 args \('z',\)"),
        (lambda lib: lib.encode("lift", 0.5), r"z in \[0, 0.3\]"),
        (lambda lib: lib.decode(torch.zeros(3)), r"flat action \(K \+ A = 25,\)"),
        (lambda lib: lib.decode(torch.zeros(25, dtype=torch.int64)), "floating point"),
        (lambda lib: lib.decode(torch.full((25,), float("nan"))), "finite"),
        (lambda lib: lib.decode_composite(torch.ones(10), torch.zeros(15)), "one-hot of shape"),
    ],
)
def test_bad_input_names_the_expected_spec(call, match):
    with pytest.raises(ValueError, match=match):
        call(metaworld_library(**TUNED))


def test_targets_are_state_plus_args():
    state = _state()
    (phase,) = make_primitive("lift", 10).phases(state, np.array([0.1]))
    np.testing.assert_allclose(phase.position, state.ee_pos + [0, 0, 0.1])
    assert phase.grip is None  # a lift keeps holding
    (phase,) = make_primitive("pull", 10).phases(state, np.array([0.2]))
    np.testing.assert_allclose(phase.position, state.ee_pos - [0, 0.2, 0])
    (phase,) = make_primitive("y_twist", 10).phases(state, np.array([0.5]))
    assert quat_angle_between(phase.orientation, state.ee_quat) == pytest.approx(0.5)
    np.testing.assert_allclose(phase.position, state.ee_pos)


def test_multi_phase_primitives_split_the_horizon():
    state = _state()
    primitive = make_primitive("top_grasp", 3.75)  # seconds: 300 steps of Metaworld's 12.5 ms
    phases = primitive.phases(state, np.array([0.1, 0.0, 0.05, 1.0]))
    assert sum(p.duration for p in phases) == pytest.approx(3.75)
    assert primitive.steps(0.0125) == 300
    assert [p.grip for p in phases] == [-1.0, -1.0, 1.0]  # open, open, close fully
    np.testing.assert_allclose(phases[-1].position, state.ee_pos + [0.1, 0, -0.05])


def test_horizon_overrides_and_unknown_names():
    lib = metaworld_library(horizons={"lift": 0.4})
    assert lib.primitive("lift").horizon == 0.4
    assert (
        metaworld_library(semantics="tuned", control_period=0.0125, horizons={"lift": 0.5})
        .primitive("lift")
        .horizon
        == 0.5
    )
    with pytest.raises(ValueError, match="not in this library"):
        metaworld_library(horizons={"x_twist": 10})
