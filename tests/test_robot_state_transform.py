"""RobotStateTransform: primitives on a stock TorchRL env (TorchRL's GymWrapper of Metaworld)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torchrl.collectors import Collector
from torchrl.data import Binary, Unbounded
from torchrl.envs import Compose, TransformedEnv
from torchrl.envs.gym_like import BaseInfoDictReader
from torchrl.envs.utils import check_env_specs, step_mdp

from torchrl_raps.contract import ROBOT_KEYS, RobotSpec
from torchrl_raps.envs import check_robot_env
from torchrl_raps.primitives import full_library, metaworld_library
from torchrl_raps.transforms import PrimitiveTransform, RobotStateTransform

from _point_robot import PointRobot

# Metaworld's native control: mocap += 1 cm per unit, 5 simulator steps of 2.5 ms; the hand lags
# the mocap, so the P-gain is MetaworldRobotEnv's (0.1)
METAWORLD_SPEC = RobotSpec(metres_per_unit=0.01, position_gain=0.1, control_period=0.0125)
# observation[3] is Metaworld's finger distance / 0.1, clipped: ~0.297 closed on nothing, 1 open
METAWORLD_GRIPPER_RANGE = (0.297, 1.0)


class _Success(BaseInfoDictReader):
    """Metaworld's ``info["success"]`` (a float) as a bool entry."""

    def __call__(self, info, tensordict):
        tensordict.set("success", torch.tensor([float(info.get("success", 0.0)) > 0.0]))
        return tensordict

    @property
    def info_spec(self):
        return {"success": Binary(n=1, dtype=torch.bool)}


def stock_metaworld(task: str = "drawer-close-v3", seed: int = 0):
    """TorchRL's own wrapper of Metaworld's gymnasium env, nothing of ours inside."""
    gymnasium = pytest.importorskip("gymnasium")
    pytest.importorskip("metaworld")
    from torchrl.envs import GymWrapper

    # GymEnv("Meta-World/MT1", env_name=...) cannot be spelled: GymEnv's own first argument is
    # env_name, so the gymnasium env is made here and wrapped
    env = GymWrapper(gymnasium.make("Meta-World/MT1", env_name=task, seed=seed))
    env.set_info_dict_reader(_Success())
    # MT1's observation_space bounds the goal (entries 36-38) to 0 while the goal is visible
    spec = env.observation_spec.clone()
    spec["observation"] = Unbounded(spec["observation"].shape, dtype=spec["observation"].dtype)
    env.observation_spec = spec
    return env


def metaworld_adapter() -> RobotStateTransform:
    return RobotStateTransform(
        ee_pos=("observation", slice(0, 3)),
        gripper=("observation", slice(3, 4)),
        gripper_range=METAWORLD_GRIPPER_RANGE,
    )


def stock_metaworld_raps():
    library = metaworld_library(semantics="tuned", control_period=METAWORLD_SPEC.control_period)
    return TransformedEnv(
        stock_metaworld(),
        Compose(metaworld_adapter(), PrimitiveTransform(library, robot_spec=METAWORLD_SPEC)),
    )


# ---------------------------------------------------------------- Metaworld through GymWrapper
@pytest.mark.slow
def test_adapter_writes_the_robot_keys_from_the_observation():
    env = TransformedEnv(stock_metaworld(), metaworld_adapter())
    td = env.reset()
    np.testing.assert_allclose(
        td["robot", "ee_pos"].numpy(), td["observation"][:3].numpy(), atol=1e-6
    )
    assert td["robot", "ee_quat"].tolist() == [1.0, 0.0, 0.0, 0.0]  # position-only robot
    assert td["robot", "gripper"].item() == pytest.approx(1.0, abs=0.02)
    assert all(td[key].dtype == torch.float32 for key in ROBOT_KEYS.values())


@pytest.mark.slow
def test_stock_metaworld_with_the_adapter_passes_check_robot_env():
    check_robot_env(
        TransformedEnv(stock_metaworld(), metaworld_adapter()), robot_spec=METAWORLD_SPEC
    )


@pytest.mark.slow
def test_stock_metaworld_without_the_adapter_is_refused_with_a_hint():
    with pytest.raises(
        ValueError, match=r"\('robot', 'ee_pos'\) \(3,\) is missing.*RobotStateTransform"
    ):
        TransformedEnv(
            stock_metaworld(), PrimitiveTransform(metaworld_library(), robot_spec=METAWORLD_SPEC)
        )


@pytest.mark.slow
def test_stock_metaworld_raps_passes_check_env_specs():
    check_env_specs(stock_metaworld_raps())


@pytest.mark.slow
def test_scripted_drawer_close_solves_through_the_stock_env():
    env = stock_metaworld_raps()
    lib = env.transform[-1].library
    td = env.reset()
    handle = td["observation"][4:7].double().numpy()  # a scripted policy may read the object
    hand = td["robot", "ee_pos"].double().numpy()
    td["action"] = lib.encode("go_to_pose", *(handle + [0.0, -0.05, 0.045] - hand))  # in front
    stepped = env.step(td)
    out, td = stepped["next"], step_mdp(stepped)
    assert not out["success"].item()
    assert np.linalg.norm(out["robot", "ee_pos"].numpy() - (handle + [0.0, -0.05, 0.045])) < 0.01
    td["action"] = lib.encode("push", 0.25)
    out = env.step(td)["next"]
    assert out["success"].item()
    assert out["low_level_steps"].item() == lib.primitive("push").steps(
        METAWORLD_SPEC.control_period
    )


@pytest.mark.slow  # two spawned workers import Metaworld
def test_stock_metaworld_raps_in_a_parallel_env():
    from torchrl.envs import ParallelEnv

    env = ParallelEnv(2, stock_metaworld_raps, mp_start_method="spawn")
    try:
        check_env_specs(env)
        td = env.reset()
        lib = metaworld_library(semantics="tuned", control_period=METAWORLD_SPEC.control_period)
        td["action"] = torch.stack([lib.encode("grasp", 1.0), lib.encode("lift", 0.05)])
        out = env.step(td)["next"]
        assert out["grip_command"].squeeze(-1).tolist() == [1.0, -1.0]
        assert out["primitive"].squeeze(-1).tolist() == [lib.index("grasp"), lib.index("lift")]
    finally:
        env.close()


@pytest.mark.slow
def test_stock_metaworld_raps_in_a_collector():
    collector = Collector(stock_metaworld_raps(), policy=None, frames_per_batch=2, total_frames=2)
    (batch,) = list(collector)
    collector.shutdown()
    assert batch["action"].shape == (
        2,
        metaworld_library(semantics="tuned", control_period=METAWORLD_SPEC.control_period).flat_dim,
    )
    assert (batch["next", "low_level_steps"] >= 1).all()


# ---------------------------------------------------------------- grip sign, sources, scale
def test_grip_sign_fixes_a_robot_whose_plus_one_opens():
    with pytest.raises(ValueError, match="grip:"):
        check_robot_env(PointRobot("grip_opens"))
    adapter = RobotStateTransform(
        ee_pos=("observation", slice(0, 3)),
        ee_quat=lambda td: td["robot", "ee_quat"],
        gripper=lambda td: td["robot", "gripper"],
        grip_sign=-1,
    )
    env = TransformedEnv(PointRobot("grip_opens"), adapter)
    check_robot_env(env, robot_spec=env.base_env.robot_spec)
    raps = TransformedEnv(
        PointRobot("grip_opens"), Compose(adapter.clone(), PrimitiveTransform(full_library()))
    )
    td = raps.reset()
    td["action"] = raps.transform[-1].library.encode("grasp", 1.0)
    assert raps.step(td)["next", "robot", "gripper"].item() < 0.05  # grasp closes


def test_gripper_range_maps_readings_onto_zero_one_and_clips():
    # a sensor that reports closure in percent (0 open, 100 closed) rather than the opening
    closure = RobotStateTransform(
        ee_pos=("observation", slice(0, 3)),
        gripper=lambda td: (1.0 - td["robot", "gripper"]) * 100.0,
        gripper_range=(100.0, 0.0),
    )
    env = TransformedEnv(PointRobot(), closure)
    assert env.reset()["robot", "gripper"].item() == 1.0  # open
    beyond = RobotStateTransform(
        ee_pos=("observation", slice(0, 3)), gripper=lambda td: td["robot", "gripper"] * 2.0
    )
    assert TransformedEnv(PointRobot(), beyond).reset()["robot", "gripper"].item() == 1.0  # clipped
    with pytest.raises(ValueError, match="two different readings"):
        RobotStateTransform(
            ee_pos=("observation", slice(0, 3)),
            gripper=("observation", slice(3, 4)),
            gripper_range=(1, 1),
        )
    with pytest.raises(TypeError, match=r"expected \(key, slice\)"):
        RobotStateTransform(ee_pos="observation", gripper=("observation", slice(3, 4)))


def test_a_source_of_the_wrong_shape_is_named():
    adapter = RobotStateTransform(
        ee_pos=("observation", slice(0, 2)), gripper=lambda td: td["robot", "gripper"]
    )
    with pytest.raises(
        ValueError, match=r"ee_pos read from .* has shape \(2,\), expected batch \(\) \+ \(3,\)"
    ):
        TransformedEnv(PointRobot(), adapter).reset()
