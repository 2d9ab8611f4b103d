"""One frame of a synthetic scene and its exact ground truth.

Sky and water by ray casting per pixel, obstacles painted far to near, then the camera's
vignetting, optical blur and sensor noise.  The ground truth is computed from the same
geometry, not measured on the picture, in the conventions of the JSON of ``watercraft
detect``: horizon points left to right in pixels (x = column, y = row, pixel centres at
integers), obstacle ``bbox`` ``[x, y, w, h]`` (the pixels at least half covered by the
obstacle), ``bearing_rad`` (REP 103, left of the bow positive), ``range_m`` (horizontal
distance from the camera) and ``foot_row`` (the image row of the point where the
obstacle's centre meets the water).
"""

from dataclasses import dataclass
from dataclasses import replace
import math

import cv2
import numpy as np

from watercraft_vision.core.camera import CameraModel
from watercraft_vision.scenes.geometry import camera_rotation
from watercraft_vision.scenes.geometry import horizon_dip_rad
from watercraft_vision.scenes.geometry import OPTICAL_FROM_BODY
from watercraft_vision.scenes.geometry import pixel_rays
from watercraft_vision.scenes.geometry import Projector
from watercraft_vision.scenes.geometry import sample_columns
from watercraft_vision.scenes.geometry import true_horizon
from watercraft_vision.scenes.objects import paint_obstacles
from watercraft_vision.scenes.objects import random_obstacles
from watercraft_vision.scenes.sea import water_colour
from watercraft_vision.scenes.sky import sky_colour
from watercraft_vision.scenes.world import make_world

# Label image values (Scene.labels)
LABEL_SKY = 0
LABEL_WATER = 1
LABEL_FIRST_OBSTACLE = 2


@dataclass
class Scene:
    """One rendered frame and its ground truth.

    Attributes
    ----------
    image_rgb : (H, W, 3) uint8 ndarray
        The picture, RGB.
    camera : CameraModel
        The camera that took it (write it into a CameraInfo with ``fill_camera_info``).
    truth : dict
        JSON-serialisable ground truth (see ``make_scene``).
    labels : (H, W) uint8 ndarray
        0 = sky, 1 = water, 2 + i = the i-th obstacle of ``truth['obstacles']`` (pixels at
        least half covered, after occlusion by nearer obstacles).
    time_s : float
        Time of the frame since the start of the sequence, seconds.
    """

    image_rgb: np.ndarray
    camera: CameraModel
    truth: dict
    labels: np.ndarray
    time_s: float = 0.0

    @property
    def camera_height_m(self):
        return self.truth['camera_height_m']

    @property
    def heading_deg(self):
        return self.truth['heading_deg']

    def horizon_rows(self, columns=None):
        """True horizon row (float) at the given columns (default: every column)."""
        pts = np.asarray(self.truth['horizon'], dtype=float)
        cols = np.arange(self.truth['width']) if columns is None else np.asarray(columns)
        return np.interp(cols, pts[:, 0], pts[:, 1])


def render(world, camera, *, heading_deg=0.0, roll_rad=0.0, pitch_rad=0.0,
           camera_height_m=1.5, boat_position_enu=(0.0, 0.0), time_s=0.0, rng=None):
    """Render one frame of ``world`` (see ``make_scene``); returns a Scene."""
    if camera_height_m <= 0:
        raise ValueError(f'camera_height_m must be positive, got {camera_height_m}')
    width, height = camera.width, camera.height
    R = camera_rotation(heading_deg, roll_rad, pitch_rad)
    cam_pos = np.array([boat_position_enu[0], boat_position_enu[1], camera_height_m])
    rays_opt = pixel_rays(camera).reshape(-1, 3)
    dirs = rays_opt @ (R @ OPTICAL_FROM_BODY.T).T
    dip = horizon_dip_rad(camera_height_m)
    # signed angular distance from the horizon cone, in pixels (positive = below it)
    el = np.arcsin(np.clip(dirs[:, 2], -1, 1))
    below_px = (-el - dip) * camera.fy
    water_alpha = np.clip(0.5 + below_px, 0.0, 1.0)
    img = np.zeros((width * height, 3), np.float64)
    sky_sel = water_alpha < 1.0
    water_sel = water_alpha > 0.0
    img[sky_sel] = sky_colour(world, dirs[sky_sel]) * (1 - water_alpha[sky_sel, None])
    wdirs = dirs[water_sel].copy()
    # rays on the horizon's pixel row but above it take the colour at the horizon
    wcol, _ = water_colour(world, wdirs, cam_pos, camera_height_m, camera.fx, time_s)
    img[water_sel] += wcol * water_alpha[water_sel, None]
    image = img.reshape(height, width, 3)
    projector = Projector(camera, R, cam_pos)
    records, visible = paint_obstacles(
        world, image, projector, np.array([cam_pos[0], cam_pos[1], 0.0]), heading_deg,
        time_s, width, height)
    # camera: vignetting, optics blur, noise; all from the scene's own generator
    if world.vignetting > 0:
        yy, xx = np.mgrid[0:height, 0:width].astype(np.float32)
        r2 = ((xx - camera.cx) / (width / 2)) ** 2 + ((yy - camera.cy) / (width / 2)) ** 2
        image *= (1 - world.vignetting * r2 / 2)[:, :, None]
    if world.blur_sigma > 0:
        image = cv2.GaussianBlur(image.astype(np.float32), (0, 0), world.blur_sigma)
    rng = np.random.default_rng([world.seed, int(round(time_s * 1000))]) if rng is None \
        else rng
    if world.noise_sigma > 0:
        image = image + rng.normal(0.0, world.noise_sigma, image.shape)
    image_rgb = np.clip(np.rint(image), 0, 255).astype(np.uint8)
    truth, labels = scene_truth(camera, R, camera_height_m, heading_deg, roll_rad, pitch_rad,
                           records, visible, water_alpha.reshape(height, width), world)
    truth['time_s'] = float(time_s)
    truth['boat_position_enu'] = [float(boat_position_enu[0]), float(boat_position_enu[1])]
    return Scene(image_rgb=image_rgb, camera=camera, truth=truth, labels=labels,
                 time_s=float(time_s))


def scene_truth(camera, R, cam_h, heading_deg, roll_rad, pitch_rad, records, visible,
           water_alpha, world):
    width, height = camera.width, camera.height
    cols = sample_columns(width)
    rows = true_horizon(camera, R, cam_h, cols)
    labels = np.where(water_alpha >= 0.5, LABEL_WATER, LABEL_SKY).astype(np.uint8)
    a, b = np.polyfit(cols.astype(float), rows, 1)
    obstacles = []
    for rec in sorted(records, key=lambda r: r['bearing_rad'], reverse=True):
        vis = visible[rec['index']]
        inside = vis >= 0.5
        area = int(inside.sum())
        if area == 0:
            continue
        ys, xs = np.nonzero(inside)
        x0, y0, x1, y1 = int(xs.min()), int(ys.min()), int(xs.max()), int(ys.max())
        label = LABEL_FIRST_OBSTACLE + len(obstacles)
        labels[inside] = label
        full = float(rec['coverage_sum'])
        out = dict(rec)
        out.pop('index')
        out['bbox'] = [x0, y0, x1 - x0 + 1, y1 - y0 + 1]
        out['area_px'] = area
        out['truncated'] = bool(x0 == 0 or y0 == 0 or x1 == width - 1 or y1 == height - 1)
        out.pop('coverage_sum')
        out['visible_fraction'] = float(vis.sum() / max(full, 1e-6))
        obstacles.append(out)
    edge = []
    hrows = np.interp(cols, cols, rows)
    for c, r in zip(cols, hrows):
        row = float(r)
        for ob in obstacles:
            x, _, w, _ = ob['bbox']
            if x <= c < x + w:
                row = max(row, ob['foot_row'])
        edge.append([int(c), row])
    truth = {
        'width': width, 'height': height,
        'horizon': [[int(c), float(r)] for c, r in zip(cols, rows)],
        'horizon_angle_rad': float(math.atan(a)),
        'horizon_row_center': float(a * camera.cx + b),
        'horizon_dip_rad': horizon_dip_rad(cam_h),
        'roll_rad': float(roll_rad), 'pitch_rad': float(pitch_rad),
        'heading_deg': float(heading_deg), 'camera_height_m': float(cam_h),
        'water_edge': edge,
        'obstacles': obstacles,
        'scene': {'seed': world.seed, 'water': world.water, 'sea_state': world.sea_state,
                  'sun_glint': world.sun_glint, 'clouds': world.cloud_cover,
                  'noise_sigma': world.noise_sigma},
        'camera': {'K': [float(x) for x in camera.K.ravel()],
                   'D': [float(x) for x in camera.D], 'distortion_model':
                   camera.distortion_model},
    }
    return truth, labels


def make_camera(width=640, height=480, hfov_deg=60.0, k1=-0.04, k2=0.0):
    """The scenes' default camera: centred, square pixels, gentle barrel distortion.

    Returns
    -------
    CameraModel
        ``plumb_bob`` distortion ``[k1, k2, 0, 0, 0]`` (``''`` model when both are 0).
    """
    cam = CameraModel.from_fov(width, height, hfov_deg)
    if k1 == 0 and k2 == 0:
        return cam
    return replace(cam, D=np.array([k1, k2, 0.0, 0.0, 0.0]), distortion_model='plumb_bob')


def make_scene(seed, width=640, height=480, **kwargs):
    """Render one synthetic water scene with exact ground truth.

    Parameters
    ----------
    seed : int
        Everything random (waves, clouds, colours, sun, noise, obstacle styles) follows
        from it: the same arguments give the same image, bit for bit.
    width, height : int
        Image size in pixels.
    **kwargs
        ``hfov_deg`` (60), ``k1`` (-0.04, radial distortion; 0 = ideal pinhole),
        ``camera_height_m`` (1.5), ``roll_deg`` (0), ``pitch_deg`` (0; REP 103, positive
        = nose down, the horizon moves up), ``heading_deg`` (0), ``water`` ('sea' or
        'lake'), ``sea_state`` ('calm' or 'rough'), ``clouds`` (cover in [0, 1], 0.5),
        ``sun_glint`` (strength >= 0, 0.35; the sun is put in front when > 0),
        ``sun_azimuth_deg``, ``sun_elevation_deg``, ``haze``, ``noise_sigma``,
        ``reflections`` (0.22), ``blur_sigma`` (0.6), ``vignetting`` (0.15), ``time_s``
        (0; the waves move), ``obstacles``: a list of ObstacleSpec (or dicts of its
        fields), or an int for that many random ones (``random_obstacles``).

    Returns
    -------
    Scene
        ``truth`` holds: ``width``, ``height``; ``horizon`` [[x, y], ...] left to right
        (every 8 columns and the last); ``horizon_angle_rad`` (image-line angle,
        atan(drow / dcol) of the least-squares line, rows down); ``horizon_row_center``;
        ``roll_rad``, ``pitch_rad``, ``heading_deg``, ``camera_height_m``,
        ``horizon_dip_rad``; ``water_edge`` (as the pipeline defines it); ``obstacles``
        ordered left to right, each with ``kind``, ``bbox`` [x, y, w, h],
        ``bearing_rad`` (level frame, left positive), ``bearing_camera_rad`` (what
        ``-atan((u - cx) / fx)`` gives at the undistorted foot point), ``range_m``,
        ``foot_row``, ``foot_col``, ``bearing_from_north_deg``, ``area_px``,
        ``truncated``, ``visible_fraction``, sizes; ``scene`` and ``camera`` parameters.

    Raises
    ------
    ValueError
        Unknown water kind, sea state or obstacle kind; a non-positive size or range.

    Notes
    -----
    Horizon rows include the earth's dip (``horizon_dip_rad``) and the lens distortion;
    the horizon of an ideal camera at zero roll and pitch lies ``fy tan(dip)`` below cy.
    """
    kw = dict(kwargs)
    camera = kw.pop('camera', None) or make_camera(
        width, height, kw.pop('hfov_deg', 60.0), kw.pop('k1', -0.04), kw.pop('k2', 0.0))
    for key in ('hfov_deg', 'k1', 'k2'):
        kw.pop(key, None)
    cam_h = float(kw.pop('camera_height_m', 1.5))
    roll = math.radians(kw.pop('roll_deg', 0.0))
    pitch = math.radians(kw.pop('pitch_deg', 0.0))
    heading = float(kw.pop('heading_deg', 0.0))
    time_s = float(kw.pop('time_s', 0.0))
    obstacles = kw.pop('obstacles', ())
    if isinstance(obstacles, (int, np.integer)):
        obstacles = random_obstacles(np.random.default_rng([int(seed), 7]), int(obstacles),
                                     math.degrees(camera.horizontal_fov_rad))
    world = make_world(seed, obstacles=obstacles, heading_deg=heading,
                        camera_height_m=cam_h, **kw)
    return render(world, camera, heading_deg=heading, roll_rad=roll, pitch_rad=pitch,
                  camera_height_m=cam_h, time_s=time_s)
