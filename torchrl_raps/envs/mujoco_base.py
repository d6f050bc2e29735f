"""``MujocoRobotEnv``: what the four MuJoCo suite adapters share (renderers, warnings, close).

Each adapter (toy, Metaworld, Robosuite, Kitchen) owns one ``MjModel`` / ``MjData`` pair. This base
class builds one reused :class:`~torchrl_raps.envs.rendering.MujocoFrameRenderer` per image size on
the first frame asked for, counts the frames rendered at the policy's size, closes the renderers
(and their GL contexts) in :meth:`close`, and checks MuJoCo's warning counters after every
low-level step (MuJoCo resets a blown-up ``MjData`` itself and only its warnings tell).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from torchrl_raps.envs.rendering import MujocoFrameRenderer
from torchrl_raps.envs.robot_env import RobotEnv

__all__ = ["MujocoRobotEnv", "DEFAULT_BAD_WARNINGS"]

#: The MuJoCo warnings that flag a blown-up simulation (``mjtWarning`` names): bad accelerations,
#: positions and velocities (NaN, inf or huge; MuJoCo then resets the data itself).
DEFAULT_BAD_WARNINGS = ("mjWARN_BADQACC", "mjWARN_BADQPOS", "mjWARN_BADQVEL")


class _WarningCounters:
    """The warning counters of the env's ``MjData`` (a view into it), read anew when the env's data
    is another: ``data.warning`` builds its wrappers anew on every access (~10 us a step). A copy
    or an unpickled env starts empty, so that it reads the view of its own data."""

    __slots__ = ("data", "number")

    def __init__(self) -> None:
        self.data = self.number = None

    def __deepcopy__(self, memo) -> _WarningCounters:
        return _WarningCounters()

    def __reduce__(self):
        return _WarningCounters, ()


class MujocoRobotEnv(RobotEnv):
    """A :class:`RobotEnv` on one MuJoCo ``MjModel`` / ``MjData``.

    Subclasses set, before calling ``super().__init__``: ``self.model`` (the ``MjModel``),
    ``self.data`` (the ``MjData`` rendered and checked), ``self._image_size`` (the policy's frame
    side) and ``self._camera`` (a camera name or id, or a ``mujoco.MjvCamera``; or override
    :meth:`_render_camera`). They call :meth:`_set_bad_warnings` with the warnings that mean the
    simulation blew up (default :data:`DEFAULT_BAD_WARNINGS`).

    What they get:

    - :meth:`render` with one lazily built renderer per size (``_renderers``, kept out of
      ``nn.Module``'s attribute machinery), :attr:`frames_rendered`, :attr:`open_renderers`;
    - :meth:`close` that closes the renderers (then the base env);
    - :meth:`_sim_instability` that reports the bad warnings, then :meth:`_sim_nonfinite`.

    Args:
        **kwargs: the arguments of :class:`RobotEnv`.
    """

    #: how to turn the camera's raw image upright (see :class:`MujocoFrameRenderer`)
    _camera_flip: str = "none"

    def __init__(self, **kwargs) -> None:
        if not hasattr(self, "_bad_warning_ids"):
            self._set_bad_warnings(DEFAULT_BAD_WARNINGS)
        super().__init__(**kwargs)

    # ------------------------------------------------------------------ instability
    def _set_bad_warnings(self, names: Sequence[str]) -> None:
        """Choose the ``mjtWarning`` names whose counters mark the simulation unstable."""
        import mujoco

        self._bad_warning_ids = tuple(int(getattr(mujoco.mjtWarning, name)) for name in names)
        self._warning_counters = _WarningCounters()

    def _mujoco_warnings(self) -> str | None:
        """``"MuJoCo warnings A, B"`` when a bad warning fired since the last reset, else ``None``.

        ``mj_resetData`` (every suite's reset) clears the counters.
        """
        data, counters = self.data, self._warning_counters
        if counters.data is not data:
            counters.data, counters.number = data, data.warning.number
        number = counters.number.tolist()  # indexing a list, not numpy
        bad = [w for w in self._bad_warning_ids if number[w] > 0]
        if not bad:
            return None
        import mujoco

        return "MuJoCo warnings " + ", ".join(mujoco.mjtWarning(w).name for w in bad)

    def _sim_nonfinite(self) -> str | None:
        """Checks beyond MuJoCo's warnings (non-finite state); default none."""
        return None

    def _sim_instability(self) -> str | None:
        return self._mujoco_warnings() or self._sim_nonfinite()

    def _finite_ee_problem(self) -> str | None:
        """:class:`RobotEnv`'s check that the end-effector state is finite (for
        :meth:`_sim_nonfinite`).
        """
        return RobotEnv._sim_instability(self)

    # ------------------------------------------------------------------ rendering
    def _render_camera(self):
        """The camera :meth:`_make_renderer` renders from (default ``self._camera``)."""
        return self._camera

    def _make_renderer(self, size: int) -> MujocoFrameRenderer:
        """A renderer of ``size x size`` upright frames (built once per size by :meth:`render`)."""
        return MujocoFrameRenderer(
            self.model, size, size, camera=self._render_camera(), flip=self._camera_flip
        )

    def render(self, size: int | None = None) -> np.ndarray:
        """One upright uint8 ``(size, size, 3)`` frame of the current state.

        ``size`` defaults to the env's ``image_size`` (what a pixel policy sees); another size (a
        viewing size for videos) gets a renderer of its own. Renderers are built once and reused.
        """
        size = self._image_size if size is None else int(size)
        renderers = self.__dict__.setdefault("_renderers", {})
        renderer = renderers.get(size)
        if renderer is None:
            renderer = renderers[size] = self._make_renderer(size)
        return renderer.render(self.data)

    @property
    def frames_rendered(self) -> int:
        """Frames rendered at the policy's image size (tests count one per outer step)."""
        renderer = self.__dict__.get("_renderers", {}).get(self._image_size)
        return 0 if renderer is None else renderer.frames_rendered

    @property
    def open_renderers(self) -> int:
        """Renderers (each with its own GL context) this env holds: one per size rendered."""
        return len(self.__dict__.get("_renderers", {}))

    def _close_renderers(self) -> None:
        """Close every renderer (their GL contexts); the next :meth:`render` builds anew."""
        for renderer in self.__dict__.pop("_renderers", {}).values():
            renderer.close()

    def close(self, *, raise_if_closed: bool = True) -> None:
        self._close_renderers()
        super().close(raise_if_closed=raise_if_closed)
