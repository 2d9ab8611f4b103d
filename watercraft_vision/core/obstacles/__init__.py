"""Obstacles in water: Otsu's threshold across scale-space and the intensity rules.

``ObstacleDetector`` (detector) with ``ObstacleParams`` (params: faithful and improved
presets), the intensity rules (rules), where obstacles lie (geometry) and boxes from masks
(boxes).  Pure core: numpy and OpenCV, no rclpy.
"""

from watercraft_vision.core.components import component_stats
from watercraft_vision.core.obstacles.boxes import boxes_of_mask
from watercraft_vision.core.obstacles.boxes import merge_boxes
from watercraft_vision.core.obstacles.detector import ObstacleDetector
from watercraft_vision.core.obstacles.detector import row_normalised
from watercraft_vision.core.obstacles.geometry import locate_box
from watercraft_vision.core.obstacles.geometry import obstacle_from_box
from watercraft_vision.core.obstacles.geometry import obstacle_position
from watercraft_vision.core.obstacles.geometry import obstacle_scan_ranges
from watercraft_vision.core.obstacles.geometry import polygon_mask
from watercraft_vision.core.obstacles.geometry import scan_angles
from watercraft_vision.core.obstacles.geometry import water_mask_below
from watercraft_vision.core.obstacles.horizon_band import horizon_objects
from watercraft_vision.core.obstacles.params import ObstacleParams
from watercraft_vision.core.obstacles.params import VARIANTS
from watercraft_vision.core.obstacles.result import Obstacle
from watercraft_vision.core.obstacles.result import ObstacleResult
from watercraft_vision.core.obstacles.rules import dark_bodies
from watercraft_vision.core.obstacles.rules import is_faint
from watercraft_vision.core.obstacles.rules import is_glint_field
from watercraft_vision.core.obstacles.rules import water_range

__all__ = [
    'boxes_of_mask', 'component_stats', 'dark_bodies', 'horizon_objects', 'is_faint',
    'is_glint_field',
    'locate_box',
    'merge_boxes', 'Obstacle', 'obstacle_from_box', 'obstacle_position',
    'obstacle_scan_ranges', 'ObstacleDetector', 'ObstacleParams', 'ObstacleResult',
    'polygon_mask',
    'row_normalised', 'scan_angles', 'VARIANTS', 'water_mask_below', 'water_range',
]
