"""Synthetic water scenes with exact ground truth, deterministic from a seed (pure numpy/cv2).

A scene is rendered by ray casting through a pinhole camera (``CameraModel``, with optional
radial distortion) standing ``camera_height_m`` above a spherical sea:

- ``geometry``: frames, camera rotation, projection, and the horizon as the set of rays at
  the geometric dip angle below level (``acos(R / (R + h))``), for the camera's roll and
  pitch; lens distortion bends it gently;
- ``sky``: a gradient from a hazy horizon to a deeper zenith, a sun halo, clouds;
- ``sea``: the water (``'sea'`` or ``'lake'``), a height field of travelling gravity waves;
- ``objects``: buoys, boats and swimmers (``ObstacleSpec``) standing on the water;
- ``world``: everything random about a scene, drawn once from its seed;
- ``render``: one frame (``make_scene``) and its ground truth, with the camera's slight
  optical blur, vignetting and sensor noise;
- ``sequences``: one world over time (``make_sequence``, ``crossing_turn_sequence``).

The ground truth follows the conventions of the JSON of ``watercraft detect`` (see
``render``).
"""

from watercraft_vision.scenes.geometry import horizon_dip_rad
from watercraft_vision.scenes.objects import OBSTACLE_KINDS
from watercraft_vision.scenes.objects import ObstacleSpec
from watercraft_vision.scenes.objects import random_obstacles
from watercraft_vision.scenes.render import LABEL_FIRST_OBSTACLE
from watercraft_vision.scenes.render import LABEL_SKY
from watercraft_vision.scenes.render import LABEL_WATER
from watercraft_vision.scenes.render import make_camera
from watercraft_vision.scenes.render import make_scene
from watercraft_vision.scenes.render import Scene
from watercraft_vision.scenes.sequences import crossing_turn_sequence
from watercraft_vision.scenes.sequences import make_sequence
from watercraft_vision.scenes.sequences import turn_profile
from watercraft_vision.scenes.world import SEA_STATES
from watercraft_vision.scenes.world import WATER_KINDS

__all__ = [
    'crossing_turn_sequence', 'horizon_dip_rad', 'LABEL_FIRST_OBSTACLE', 'LABEL_SKY',
    'LABEL_WATER', 'make_camera', 'make_scene', 'make_sequence', 'OBSTACLE_KINDS',
    'ObstacleSpec', 'random_obstacles', 'Scene', 'SEA_STATES', 'turn_profile', 'WATER_KINDS',
]
