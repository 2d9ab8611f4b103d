"""Everything random about a synthetic scene, drawn once from its seed.

A ``World`` (waves, colours, sun, clouds, obstacles and their styles, camera effects) is
fixed for a whole sequence; ``render`` turns it into frames.
"""

from dataclasses import dataclass
from dataclasses import field
import math

import cv2
import numpy as np

from watercraft_msgs_py.frames import enu_yaw_of_target
from watercraft_msgs_py.frames import heading_deg_to_enu_yaw
from watercraft_vision.scenes.objects import jittered_colour
from watercraft_vision.scenes.objects import OBSTACLE_KINDS
from watercraft_vision.scenes.objects import obstacle_parts
from watercraft_vision.scenes.objects import ObstacleSpec
from watercraft_vision.scenes.sea import wave_field

WATER_KINDS = ('sea', 'lake')
SEA_STATES = ('calm', 'rough')


@dataclass
class World:
    """Everything random about a scene, fixed for a whole sequence."""

    water: str
    sea_state: str
    waves: dict
    body_rgb: np.ndarray
    reflectance: float
    sky_horizon_rgb: np.ndarray
    sky_zenith_rgb: np.ndarray
    haze_rgb: np.ndarray
    haze: float
    visibility_m: float
    sun_dir: np.ndarray
    sun_glint: float
    cloud_tex: np.ndarray
    cloud_tex_blur: np.ndarray
    cloud_tint: np.ndarray
    cloud_cover: float
    cloud_offset: np.ndarray
    obstacles: list = field(default_factory=list)  # dicts: spec, style, pos0_enu, parts
    noise_sigma: float = 2.0
    blur_sigma: float = 0.6
    vignetting: float = 0.15
    reflections: float = 0.22
    seed: int = 0


def fbm_texture(rng, size=512, base_cells=4, octaves=6, persistence=0.55):
    """Seamless fractal value noise in [0, 1], (size, size) float32."""
    tex = np.zeros((size, size), np.float32)
    amp, total = 1.0, 0.0
    for octave in range(octaves):
        cells = base_cells * 2 ** octave
        grid = rng.random((cells, cells)).astype(np.float32)
        tiled = np.tile(grid, (3, 3))
        up = cv2.resize(tiled, (3 * size, 3 * size), interpolation=cv2.INTER_CUBIC)
        tex += amp * up[size:2 * size, size:2 * size]
        total += amp
        amp *= persistence
    tex /= total
    tex -= tex.min()
    tex /= max(float(tex.max()), 1e-6)
    return tex


def make_world(seed, water='sea', sea_state='calm', sun_glint=0.35, clouds=0.5,
                obstacles=(), heading_deg=0.0, sun_azimuth_deg=None, sun_elevation_deg=None,
                noise_sigma=None, haze=None, reflections=0.22, blur_sigma=0.6,
                vignetting=0.15, camera_height_m=1.5):
    if water not in WATER_KINDS:
        raise ValueError(f'water must be one of {WATER_KINDS}, got {water!r}')
    if sea_state not in SEA_STATES:
        raise ValueError(f'sea_state must be one of {SEA_STATES}, got {sea_state!r}')
    if not 0.0 <= clouds <= 1.0:
        raise ValueError(f'clouds must be in [0, 1], got {clouds}')
    if sun_glint < 0:
        raise ValueError(f'sun_glint must be >= 0, got {sun_glint}')
    rng = np.random.default_rng(seed)
    waves = wave_field(rng, water, sea_state)
    if water == 'lake':
        body = jittered_colour(rng, (38, 62, 52), 6)
    else:
        body = jittered_colour(rng, (18, 52, 78), 6)
    zenith = jittered_colour(rng, (70, 120, 205), 10)
    horizon_rgb = jittered_colour(rng, (185, 205, 228), 6)
    haze_rgb = jittered_colour(rng, (190, 200, 212), 5)
    yaw_bow = heading_deg_to_enu_yaw(heading_deg)
    if sun_azimuth_deg is None:
        # in front when glint is wanted (the glitter path is in view), else beside or behind
        off = rng.uniform(-25, 25) if sun_glint > 0 else rng.uniform(70, 180) * rng.choice(
            [-1, 1])
        sun_yaw = yaw_bow + math.radians(off)
    else:
        sun_yaw = heading_deg_to_enu_yaw(sun_azimuth_deg)
    sun_el = math.radians(rng.uniform(18, 35) if sun_elevation_deg is None
                          else sun_elevation_deg)
    sun_dir = np.array([math.cos(sun_yaw) * math.cos(sun_el),
                        math.sin(sun_yaw) * math.cos(sun_el), math.sin(sun_el)])
    cloud_tex = fbm_texture(rng)
    cloud_tint = fbm_texture(rng, size=128, base_cells=2, octaves=3)
    world = World(
        water=water, sea_state=sea_state, waves=waves, body_rgb=body,
        reflectance=0.55 if sea_state == 'calm' else 0.5,
        sky_horizon_rgb=horizon_rgb, sky_zenith_rgb=zenith, haze_rgb=haze_rgb,
        haze=(0.35 if haze is None else float(haze)), visibility_m=6000.0,
        sun_dir=sun_dir, sun_glint=float(sun_glint),
        cloud_tex=cloud_tex, cloud_tex_blur=cv2.GaussianBlur(cloud_tex, (0, 0), 6.0),
        cloud_tint=cloud_tint, cloud_cover=float(clouds),
        cloud_offset=rng.uniform(0, 8000.0, 2),
        noise_sigma=(1.5 if sea_state == 'calm' else 2.0) if noise_sigma is None
        else float(noise_sigma),
        blur_sigma=float(blur_sigma), vignetting=float(vignetting),
        reflections=float(reflections), seed=int(seed))
    for spec in obstacles:
        if isinstance(spec, dict):
            spec = ObstacleSpec(**spec)
        if spec.kind not in OBSTACLE_KINDS:
            raise ValueError(f'unknown obstacle kind {spec.kind!r}; known: '
                             f'{", ".join(OBSTACLE_KINDS)}')
        if not spec.range_m > 0:
            raise ValueError(f'obstacle range must be positive, got {spec.range_m}')
        style = int(rng.integers(0, 12)) if spec.style is None else int(spec.style)
        parts, width_m, height_m = obstacle_parts(spec.kind, style, spec.scale, rng)
        yaw = enu_yaw_of_target(heading_deg, spec.bearing_rad)
        pos = np.array([spec.range_m * math.cos(yaw), spec.range_m * math.sin(yaw)])
        world.obstacles.append({
            'spec': spec, 'style': style, 'pos0': pos, 'parts': parts,
            'width_m': width_m, 'height_m': height_m,
            'shade': 0.25 + 0.2 * rng.random(),
        })
    return world
