"""Camera images of an ALOHA scene at one of two render qualities, shared by the recorder and the env.

- ``"stock"``: MuJoCo's defaults, i.e. what gym-aloha (and so ``--env.type=aloha``) renders:
  shadows from the scene's 4096 shadow map, reflections, skybox. About 100-130 ms for the top
  camera at 480x640 on a 2-core CPU.
- ``"fast"``: shadows, reflections and skybox off, 1024 shadow map. About 20-30 ms per frame.

The two look different: a policy trained on one quality must be evaluated on the same one, and
one dataset never mixes them (the recorder writes the quality into ``meta/chronos_sim.json``).
Headless machines need ``MUJOCO_GL=egl`` (or ``osmesa``) in the environment.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, get_args

import numpy as np

RenderQuality = Literal["stock", "fast"]
RENDER_QUALITIES: tuple[str, ...] = get_args(RenderQuality)

_FAST_FLAGS = {"shadow": False, "reflection": False, "skybox": False}
_FAST_SHADOW_MAP = 1024


def camera_names(physics) -> list[str]:
    model = physics.model
    return [model.id2name(i, "camera") for i in range(model.ncam)]


class CameraRig:
    """Renders a fixed set of the scene's cameras, each at ``height`` x ``width``, as uint8 HWC.

    Build it before anything else renders this ``physics``: the shadow-map size of the fast
    quality is read when MuJoCo creates the physics' GL context, at the first render.
    """

    def __init__(self, physics, cameras: Sequence[str], height: int, width: int, quality: RenderQuality):
        if quality not in RENDER_QUALITIES:
            raise ValueError(f"render quality must be one of {RENDER_QUALITIES}, got {quality!r}.")
        known = camera_names(physics)
        unknown = [c for c in cameras if c not in known]
        if unknown:
            raise ValueError(f"Unknown camera(s) {unknown}; this scene has {known}.")
        if len(set(cameras)) != len(cameras):
            raise ValueError(f"Cameras must be distinct, got {list(cameras)}.")
        offscreen = (physics.model.vis.global_.offheight, physics.model.vis.global_.offwidth)
        if not (0 < height <= offscreen[0] and 0 < width <= offscreen[1]):
            raise ValueError(
                f"Image size {height}x{width} must be positive and at most the scene's offscreen "
                f"buffer {offscreen[0]}x{offscreen[1]}."
            )
        from dm_control.mujoco import engine  # here, so that importing this module loads no renderer

        if quality == "fast":
            physics.model.vis.quality.shadowsize = _FAST_SHADOW_MAP
        self.quality = quality
        self.height, self.width = height, width
        self._flags = dict(_FAST_FLAGS) if quality == "fast" else None
        self._cameras = {
            name: engine.Camera(physics, height=height, width=width, camera_id=name) for name in cameras
        }

    @property
    def cameras(self) -> list[str]:
        return list(self._cameras)

    def render(self) -> dict[str, np.ndarray]:
        """The current physics state seen from every camera: {name: (height, width, 3) uint8}.

        Each image is its own array: dm_control returns a view of the camera's render buffer, which the
        next render overwrites, so an observation kept across steps would change under its holder.
        """
        return {
            name: camera.render(render_flag_overrides=None if self._flags is None else dict(self._flags)).copy()
            for name, camera in self._cameras.items()
        }
