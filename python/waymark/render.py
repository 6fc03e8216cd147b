"""`rgb_array` frames of a waymark env: the env's own MJCF model, loaded by the `mujoco` wheel
and drawn by MuJoCo's offscreen renderer from straight above the maze.

Headless machines need an OpenGL that works without a display: EGL (Mesa's `libegl-mesa0`
and `libgl1-mesa-dri` on Debian, which `scripts/setup-system.sh` installs) is the default
here; set `MUJOCO_GL` to choose another (`osmesa`, `glfw`).
"""

from __future__ import annotations

import os

import numpy as np


class TopDownRenderer:
    def __init__(self, model_xml: str, height: int, width: int):
        os.environ.setdefault("MUJOCO_GL", "egl")
        import mujoco

        self._mujoco = mujoco
        self._model = mujoco.MjModel.from_xml_string(model_xml)
        self._model.vis.global_.offwidth = max(width, self._model.vis.global_.offwidth)
        self._model.vis.global_.offheight = max(height, self._model.vis.global_.offheight)
        self._data = mujoco.MjData(self._model)
        self._renderer = mujoco.Renderer(self._model, height, width)
        # The whole maze from above: MuJoCo's own bounding centre and extent of the model.
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._camera.lookat[:] = self._model.stat.center
        self._camera.distance = 1.6 * self._model.stat.extent
        self._camera.elevation = -90.0
        self._camera.azimuth = 90.0

    def render(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        self._data.qpos[:] = qpos
        self._data.qvel[:] = qvel
        self._mujoco.mj_forward(self._model, self._data)
        self._renderer.update_scene(self._data, camera=self._camera)
        return self._renderer.render().copy()

    def close(self) -> None:
        self._renderer.close()
