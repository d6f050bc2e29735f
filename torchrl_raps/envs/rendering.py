"""One reused ``mujoco.Renderer`` per env, with the costly effects off and the image upright."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import numpy as np

__all__ = ["FreeCamera", "MujocoFrameRenderer", "ensure_mujoco_gl"]

_GL_BACKENDS = ("egl", "osmesa", "glfw")


def ensure_mujoco_gl() -> str:
    """Pick a headless GL backend before MuJoCo's renderer is first imported.

    MuJoCo raises a ``FatalError`` deep inside rendering when ``MUJOCO_GL`` is unset on a machine
    with no display; we default to ``egl`` (``osmesa`` works too, slower) and reject unknown
    values early.
    """
    backend = os.environ.get("MUJOCO_GL")
    if backend is None:
        backend = "egl"
        os.environ["MUJOCO_GL"] = backend
        os.environ.setdefault("PYOPENGL_PLATFORM", backend)
        _switch_loaded_mujoco_to(backend)
    elif backend.lower() not in _GL_BACKENDS:
        raise ValueError(
            f"MUJOCO_GL={backend!r} is not a MuJoCo GL backend; expected one of {_GL_BACKENDS} "
            "(headless machines: 'egl' with libegl1, or 'osmesa' with libosmesa6)."
        )
    return backend


def _switch_loaded_mujoco_to(backend: str) -> None:
    """Point an already imported MuJoCo at ``backend``.

    ``mujoco`` picks its GL context class once, at import (``import torchrl.envs`` already imports
    it): with ``MUJOCO_GL`` unset that is GLFW, which needs a display. ``mujoco.Renderer`` looks the
    class up at construction, so replacing it here is enough.
    """
    gl_context = sys.modules.get("mujoco.gl_context")
    if gl_context is None or getattr(gl_context, "_MUJOCO_GL", None) != "":
        return  # not imported yet (it will read MUJOCO_GL), or the user chose a backend
    if backend == "egl":
        from mujoco.egl import GLContext
    else:
        from mujoco.osmesa import GLContext
    gl_context.GLContext = GLContext


@dataclass(frozen=True)
class FreeCamera:
    """A MuJoCo free camera: it looks at ``lookat`` from ``distance`` metres, turned ``azimuth``
    degrees about the world z axis and ``elevation`` degrees above the horizon (negative: from
    above). The authors' configs set their cameras this way.

    Examples:
        >>> camera = FreeCamera(2.2, lookat=(-0.2, 0.5, 2.0), azimuth=70.0, elevation=-35.0)
        >>> camera.mjv_camera().distance
        2.2
    """

    distance: float
    lookat: tuple[float, float, float]
    azimuth: float
    elevation: float

    def mjv_camera(self):
        """The ``mujoco.MjvCamera`` of this pose."""
        import mujoco

        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.distance = self.distance
        camera.lookat[:] = self.lookat
        camera.azimuth = self.azimuth
        camera.elevation = self.elevation
        return camera


class MujocoFrameRenderer:
    """Renders uint8 ``(H, W, 3)`` upright frames of a MuJoCo model from one camera.

    Shadows, reflections and offscreen anti-aliasing are turned off (5-25x faster on software GL).
    The renderer owns its GL context, so frames stay correct after other envs are closed (the
    gymnasium offscreen viewer's shared context renders black frames then).

    Args:
        model: the ``mujoco.MjModel``.
        width, height: image size in pixels.
        camera: a camera name or id, a :class:`FreeCamera`, or a ``mujoco.MjvCamera``.
        flip: ``"none"``, ``"vertical"`` or ``"both"``; how to turn the camera's image upright.
    """

    #: renderers built and not yet closed, in this process (each holds a GL context)
    open_count: int = 0

    def __init__(self, model, width: int, height: int, camera, flip: str = "none") -> None:
        ensure_mujoco_gl()
        import mujoco

        if flip not in ("none", "vertical", "both"):
            raise ValueError(f"flip must be 'none', 'vertical' or 'both', got {flip!r}")
        model.vis.quality.offsamples = 0
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self._renderer = mujoco.Renderer(model, height=height, width=width)
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0
        self._camera = camera.mjv_camera() if isinstance(camera, FreeCamera) else camera
        self._flip = flip
        self.frames_rendered = 0
        MujocoFrameRenderer.open_count += 1

    def render(self, data) -> np.ndarray:
        import mujoco

        self._renderer.update_scene(data, camera=self._camera)
        # update_scene resets the scene flags from defaults on some versions; keep them off
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        image = self._renderer.render()
        if self._flip == "vertical":
            image = image[::-1]
        elif self._flip == "both":
            image = image[::-1, ::-1]
        self.frames_rendered += 1
        return np.ascontiguousarray(image)

    def close(self) -> None:
        if self._renderer is not None:
            try:
                self._renderer.close()
            except Exception:  # noqa: BLE001 - GL teardown at exit may fail harmlessly
                pass
            self._renderer = None
            MujocoFrameRenderer.open_count -= 1
