"""Metaworld's step without its per-step observation and dense reward, bit for bit.

``SawyerXYZEnv.step`` (metaworld 3.1) does, at every step: move the mocap, ``mj_step``,
``mj_rnePostConstraint``, re-place the goal sites, ``mj_forward``, build and clip the 39-D
observation (this frame, the previous frame, the goal) and ``evaluate_state``, whose dense reward
is most of the cost and whose success flag is one comparison. :class:`FastMetaworldStep` keeps
the physics and drops the rest from the per-step path:

- ``mj_step`` then ``mj_forward``, as Metaworld does: that ``mj_forward`` is not only for the
  observation, it writes the solver's warm start (``qacc_warmstart``) the next ``mj_step``
  starts from, so skipping it changes the next state in the last bits. The skipped
  ``mj_rnePostConstraint`` writes ``cacc``/``cfrc_*`` only (nothing reads them), and the goal
  sites Metaworld places by hand are overwritten by that ``mj_forward`` in both paths.
- success from the poses it depends on (:data:`SUCCESS_CHECKS`: each task's own
  ``evaluate_state`` success line, the same floating-point operations on the same values).
- the observation only when asked (:meth:`FastMetaworldStep.observation`, once per primitive
  call), by Metaworld's own ``_get_obs``. Its previous frame is the observation Metaworld would
  have built after the step before: kept by Metaworld when that state was observed, otherwise
  rebuilt from a copy of that state (``qpos`` and mocap) by kinematics on a scratch ``MjData``.

A task without an entry in :data:`SUCCESS_CHECKS` runs Metaworld's own ``step``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = ["FastMetaworldStep", "SUCCESS_CHECKS", "supports_fast_step"]

# SawyerXYZEnv.set_xyz_action writes this mocap orientation at every step.
_MOCAP_QUAT = np.array([1.0, 0.0, 1.0, 0.0])


def norm3(x: float, y: float, z: float) -> float:
    """``np.linalg.norm`` of a 3-vector, on Python floats: numpy's ``dot`` of so short a vector
    sums its products in order, so this is its value bit for bit (the exactness check,
    ``benchmarks/step_cost.py --check``, holds it), at a fraction of three numpy calls' cost."""
    return math.sqrt(x * x + y * y + z * z)


def _drawer_check(offset: tuple[float, float, float], radius: Callable[[Any], float]):
    """Drawer tasks: ``||xpos(drawer_link) + offset - target|| <= radius`` (obs[4:7] is the
    handle)."""

    def build(sim) -> Callable[[], bool]:
        drawer = sim.data.xpos[sim.model.body("drawer_link").id]
        (dx, dy, dz), limit = offset, radius(sim)

        def success() -> bool:
            (x, y, z), (tx, ty, tz) = drawer.tolist(), sim._target_pos.tolist()
            return norm3(x + dx - tx, y + dy - ty, z + dz - tz) <= limit

        return success

    return build


def _sweep_into(sim) -> Callable[[], bool]:
    """``||obj - (target_x, target_y, obj_z)|| <= 0.05``, obj = ``get_body_com("obj")``."""
    xpos, body = sim.data.xpos, sim.model.body("obj").id

    def success() -> bool:
        (x, y, z), (tx, ty, _) = xpos[body].tolist(), sim._target_pos.tolist()
        return norm3(x - tx, y - ty, z - z) <= 0.05

    return success


def _assembly(sim) -> Callable[[], bool]:
    """``_reward_pos``: the nut's centre within 2 cm of the peg in x-y, and below its top."""
    site_xpos, site = sim.data.site_xpos, sim.model.site("RoundNut").id

    def success() -> bool:
        (x, y, z), (tx, ty, tz) = site_xpos[site].tolist(), sim._target_pos.tolist()
        ex, ey = tx - x, ty - y  # the planar norm, as norm3's
        return math.sqrt(ex * ex + ey * ey) < 0.02 and tz - z > 0.0

    return success


def _peg_unplug_side(sim) -> Callable[[], bool]:
    """``||site(pegEnd) - target|| <= 0.07``."""
    site_xpos, site = sim.data.site_xpos, sim.model.site("pegEnd").id

    def success() -> bool:
        (x, y, z), (tx, ty, tz) = site_xpos[site].tolist(), sim._target_pos.tolist()
        return norm3(x - tx, y - ty, z - tz) <= 0.07

    return success


#: Task -> builder of its success check on a Metaworld env (``reward_function_version="v2"``).
SUCCESS_CHECKS: dict[str, Callable[[Any], Callable[[], bool]]] = {
    "drawer-open": _drawer_check((0.0, -0.16, 0.0), lambda sim: 0.03),
    "drawer-close": _drawer_check((0.0, -0.16, 0.05), lambda sim: sim.TARGET_RADIUS + 0.015),
    "sweep-into": _sweep_into,
    "assembly": _assembly,
    "peg-unplug-side": _peg_unplug_side,
}


def supports_fast_step(task: str, sim) -> bool:
    """Whether :class:`FastMetaworldStep` reproduces ``sim.step`` for this task exactly: a
    success check, the v2 reward's success line, and the base class's step and observation."""
    from metaworld.sawyer_xyz_env import SawyerXYZEnv

    cls = type(sim)
    inherited = all(
        getattr(cls, name) is getattr(SawyerXYZEnv, name)
        for name in ("step", "_get_obs", "set_xyz_action", "do_simulation")
    )
    one_mocap = sim.model.nmocap == 1  # Metaworld's step moves every mocap body, clips the first
    return (
        task in SUCCESS_CHECKS and sim.reward_function_version == "v2" and inherited and one_mocap
    )


class FastMetaworldStep:
    """Metaworld's ``step`` for one task, success per step and the observation on demand.

    Args:
        task: the short task name (a key of :data:`SUCCESS_CHECKS`).
        sim: the unwrapped Metaworld env (its ``frame_skip`` and ``action_scale`` are read at
            every step, so the caller may change them).
        relative: place the mocap at the hand before the action moves it (``control="sim_step"``).
    """

    __slots__ = (
        "sim", "model", "data", "relative", "success", "pending", "obs", "_mj", "_hand_pos",
        "_qpos", "_ctrl", "_mocap_pos", "_box", "_target", "_scratch", "_prev_qpos",
        "_prev_target", "_last_qpos",
    )  # fmt: skip

    def __init__(self, task: str, sim, *, relative: bool) -> None:
        import mujoco

        self._mj = mujoco
        self.sim, self.model, self.data = sim, sim.model, sim.data
        self.relative = relative
        self.success = SUCCESS_CHECKS[task](sim)
        # views into MjData's buffers (stable for its lifetime): each numpy call on the step's
        # path costs microseconds, a fresh view included
        data = sim.data
        self._hand_pos = data.xpos[sim.model.body("hand").id]
        self._qpos, self._ctrl, self._mocap_pos = data.qpos, data.ctrl, data.mocap_pos[0]
        # steps since the observation was last built (0: ``obs`` is the current one)
        self.pending = 0
        self.obs: np.ndarray | None = None
        self._target = self._prev_target = None
        self._box = tuple(zip(sim.mocap_low.tolist(), sim.mocap_high.tolist()))
        self._scratch = mujoco.MjData(sim.model)
        # the state (qpos, mocap target) after the last step and after the one before, copied
        # as each step ends: Metaworld observes a state there, before anything else can touch it
        self._prev_qpos = np.empty_like(data.qpos)
        self._last_qpos = np.empty_like(data.qpos)

    def reset(self, obs: np.ndarray) -> None:
        """After Metaworld's own ``reset``: ``obs`` is current, its ``_prev_obs`` is set."""
        self.obs = obs
        self.pending = 0
        self._box = tuple(zip(self.sim.mocap_low.tolist(), self.sim.mocap_high.tolist()))

    def step(self, action: np.ndarray) -> bool:
        """One step of an action already clipped to [-1, 1]; whether the task succeeds after it.

        The mocap target is computed on Python floats (the same IEEE operations as Metaworld's
        ``mocap_pos + action * action_scale`` and ``np.clip``): numpy's per-call cost on 3-vectors
        is most of a step otherwise.
        """
        data, sim = self.data, self.sim
        if not self.pending:  # the first step since an observation; later ones keep the quat
            data.mocap_quat[0] = _MOCAP_QUAT
        self.pending += 1
        dx, dy, dz, grip = action.tolist()
        x, y, z = (self._hand_pos if self.relative else self._mocap_pos).tolist()
        scale = sim.action_scale
        (x_low, x_high), (y_low, y_high), (z_low, z_high) = self._box
        target = (
            min(max(x + dx * scale, x_low), x_high),
            min(max(y + dy * scale, y_low), y_high),
            min(max(z + dz * scale, z_low), z_high),
        )
        self._mocap_pos[:] = target
        self._ctrl[:] = (grip, -grip)
        mj = self._mj
        mj.mj_step(self.model, data, sim.frame_skip)
        # Metaworld's mj_forward after the step is not only for its observation: it writes the
        # solver's warm start (qacc_warmstart) that the next mj_step starts from
        mj.mj_forward(self.model, data)
        sim.curr_path_length += 1
        self._prev_qpos, self._last_qpos = self._last_qpos, self._prev_qpos
        self._last_qpos[:] = self._qpos
        self._prev_target = self._target
        self._target = target
        return self.success()

    def observation(self) -> np.ndarray:
        """The 39-D observation ``sim.step`` would have returned after the last step."""
        if self.pending == 0:
            return self.obs
        sim = self.sim
        if self.pending > 1:  # Metaworld's _prev_obs is older than the state before the last step
            scratch = self._scratch
            scratch.qpos[:] = self._prev_qpos
            scratch.mocap_pos[0] = self._prev_target
            scratch.mocap_quat[0] = _MOCAP_QUAT
            self._mj.mj_kinematics(self.model, scratch)
            sim.data = scratch
            try:
                sim._prev_obs = sim._get_curr_obs_combined_no_goal()
            finally:
                sim.data = self.data
        space = sim.sawyer_observation_space
        obs = np.clip(sim._get_obs(), a_max=space.high, a_min=space.low, dtype=np.float64)
        sim._last_stable_obs = obs
        self.obs = np.array(obs, dtype=np.float64)
        self.pending = 0
        return self.obs
