"""The robot inside lit, cluttered 3-D scenes: seeded scene specs, their MJCF, and the renderer.

- :mod:`sim.scene.ranges`: the documented ranges a scene is drawn from (:class:`SceneRanges`);
- :mod:`sim.scene.spec`: what one scene is (:class:`SceneSpec`);
- :mod:`sim.scene.sample`: the seeded draw (:func:`sample_scene`, the camera's jitter :func:`sample_camera`);
- :mod:`sim.scene.mjcf`: the robot's MJCF plus named scene slots, compiled once;
- :mod:`sim.scene.render`: :class:`SceneRenderer`, which re-dresses that model per sample and renders the lit
  image, the visible robot mask and depth;
- :mod:`sim.scene.motion`: the image motion of the robot's pixels between two poses (for motion blur).
"""

from sim.scene.motion import pixel_flow, spread_flow
from sim.scene.ranges import SceneRanges
from sim.scene.render import SceneRender, SceneRenderer
from sim.scene.sample import sample_camera, sample_scene
from sim.scene.spec import SceneFrame, SceneSpec, kelvin_to_rgb

__all__ = [
    "SceneFrame",
    "SceneRanges",
    "SceneRender",
    "SceneRenderer",
    "SceneSpec",
    "kelvin_to_rgb",
    "pixel_flow",
    "sample_camera",
    "sample_scene",
    "spread_flow",
]
