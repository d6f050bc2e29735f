"""Robosuite's side of the adapter: building a robosuite env as the adapter runs it, stepping it
as ``env.step`` does (without observables), and its grippers' drive and calibration.

:class:`~torchrl_raps.envs.robosuite.RobosuiteRobotEnv` is the robot env; this module holds what
touches robosuite's own objects, so that the adapter reads as the robot contract.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "ramp_of",
    "fit_gripper",
    "make_robosuite",
    "measure_gripper_range",
    "osc_position_config",
    "step_robosuite",
]

#: Gripper classes whose command ramp robosuite 1.5 runs slower than the parallel grippers' 0.2 a
#: control step: Jaco's three fingers ramp at 0.01 (~300 control steps to close, longer than any
#: gripper primitive), so here they ramp as fast as Panda's. ``+1`` closes every gripper,
#: Jaco's included (measured: its fingertips 2.6 cm apart on +1, 10 cm on -1).
GRIPPER_RAMP = {"JacoThreeFingerGripper": 0.2}

# control steps a calibration waits for the fingers to settle
_GRIPPER_CALIBRATION_STEPS = 80


def step_robosuite(env, substeps: int, action: np.ndarray, *, keep_arm_goal: bool = False) -> None:
    """``env.step(action)`` of robosuite (the same ``step1 / controller / step2`` substeps, bit for
    bit) without refreshing observables, building the observation dict or the reward.

    ``keep_arm_goal``: set only the grippers' goals from ``action`` and keep the arm's last one
    (every substep with ``policy_step=False``, as the authors' gripper primitives step it)."""
    sim = env.sim
    env.timestep += 1
    policy_step = not keep_arm_goal
    if keep_arm_goal:
        composite = env.robots[0].composite_controller
        for part, gripper in composite.grippers.items():
            start, end = composite._action_split_indexes[part]
            composite.part_controllers[part].set_goal(gripper.format_action(action[start:end]))
    for _ in range(substeps):
        if env.lite_physics:
            sim.step1()
        else:
            sim.forward()
        env._pre_action(action, policy_step)
        if env.lite_physics:
            sim.step2()
        else:
            sim.step()
        policy_step = False
    env.cur_time += env.control_timestep


def measure_gripper_range(
    robot: str, *, control_freq: int, max_action: float
) -> tuple[np.ndarray, np.ndarray]:
    """Open and closed gripper joint positions of ``robot``, on a seeded Lift of its own."""
    env = make_robosuite(
        "Lift",
        robot,
        seed=0,
        use_object_obs=False,
        control_freq=control_freq,
        max_action=max_action,
    )
    try:
        env.reset()
        qpos_index = np.array(env.robots[0]._ref_gripper_joint_pos_indexes["right"])
        substeps = int(env.control_timestep / env.model_timestep)
        qpos_of = env.sim.data._data.qpos
        ends = []
        for grip in (1.0, -1.0):
            previous = qpos_of[qpos_index].copy()
            for _ in range(_GRIPPER_CALIBRATION_STEPS):
                step_robosuite(env, substeps, np.array([0.0, 0.0, 0.0, grip]))
                qpos = qpos_of[qpos_index].copy()
                settled = np.abs(qpos - previous).max() < 1e-5
                previous = qpos
                if settled:
                    break
            ends.append(previous)
    finally:
        env.close()
    closed, opened = ends
    if np.linalg.norm(opened - closed) < 1e-3:
        raise RuntimeError(f"{robot}'s gripper did not move when commanded ({opened})")
    return opened, closed


def make_robosuite(
    task: str,
    robot: str,
    *,
    seed: int | None,
    control_freq: int,
    max_action: float,
    use_object_obs: bool = True,
):
    """``robosuite.make`` as this adapter runs it: OSC position control at the task's rate, no
    rendering, no camera observations, soft resets, sparse reward, no done."""
    import robosuite

    env = robosuite.make(
        task,
        robots=robot,
        controller_configs=osc_position_config(max_action),
        control_freq=control_freq,
        ignore_done=True,
        hard_reset=False,
        reward_shaping=False,
        use_camera_obs=False,
        use_object_obs=use_object_obs,
        has_renderer=False,
        has_offscreen_renderer=False,
        seed=seed,
    )
    fit_gripper(env)
    return env


def ramp_of(gripper) -> float | None:
    """The command ramp speed this package gives a robosuite gripper (:data:`GRIPPER_RAMP`), or
    None for robosuite's own."""
    for cls in type(gripper).__mro__:
        if cls.__name__ in GRIPPER_RAMP:
            return GRIPPER_RAMP[cls.__name__]
    return None


def fit_gripper(env) -> None:
    """Jaco's ramp as fast as the parallel grippers' (:data:`GRIPPER_RAMP`), again after a hard
    reset (it rebuilds the gripper). robosuite's ``speed`` is a read-only class property, so the
    instance gets a subclass that overrides it."""
    gripper = env.robots[0].gripper["right"]
    speed = ramp_of(gripper)
    if speed is not None and gripper.speed != speed:
        base = type(gripper)
        gripper.__class__ = type(base.__name__, (base,), {"speed": speed})


def osc_position_config(max_action: float) -> dict:
    """A composite ``BASIC`` config: OSC_POSITION on the arm (world-frame deltas), GRIP on the
    gripper."""
    from robosuite.controllers import load_part_controller_config

    arm = load_part_controller_config(default_controller="OSC_POSITION")
    arm.update(
        output_max=[max_action] * 3,
        output_min=[-max_action] * 3,
        input_ref_frame="world",
        gripper={"type": "GRIP"},
    )
    return {"type": "BASIC", "body_parts": {"right": arm}}
