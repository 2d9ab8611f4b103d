"""Synthetic water scenes with exact ground truth, deterministic from a seed (pure numpy/cv2).

A scene is rendered by ray casting through a pinhole camera (``CameraModel``, with optional
radial distortion) standing ``camera_height_m`` above a spherical sea:

- **sky**: a gradient from a hazy horizon to a deeper zenith, a sun halo, and clouds on a
  layer 1 km up (fractal noise seen in perspective, of varying colour: white, grey, warm);
- **water** (``'sea'`` or ``'lake'``): a height field of ~30 travelling gravity waves from
  ripples (8 cm) to swell (tens of metres); each pixel's ray hits the water, the wave normal
  mixes a Fresnel reflection of the sky with the water's body colour, plus sun glint and
  haze. Wave components finer than a pixel's footprint are filtered out analytically, so
  the far field does not alias;
- **horizon**: the set of rays at the geometric dip angle below level
  (``acos(R / (R + h))``), for the camera's roll and pitch; lens distortion bends it gently;
- **obstacles**: buoys, boats and swimmers as flat silhouettes standing on the water at a
  known bearing and range, projected through the same camera (``cv2.projectPoints``), with
  a faint broken reflection;
- camera effects: a slight optical blur, vignetting and sensor noise.

The ground truth is computed from the same geometry, not measured on the picture, in the
conventions of the JSON of ``watercraft detect`` (interfaces.md): horizon points left to
right in pixels (x = column, y = row, pixel centres at integers), obstacle ``bbox``
``[x, y, w, h]`` (the pixels at least half covered by the obstacle), ``bearing_rad``
(REP 103, left of the bow positive), ``range_m`` (horizontal distance from the camera) and
``foot_row`` (the image row of the point where the obstacle's centre meets the water).

Frames: the boat's level frame is x forward (bow), y left, z up; the camera body frame is
that frame turned by ``roll`` about x and ``pitch`` about y (REP 103: positive pitch is nose
down, positive roll is starboard side down), the optical frame is x right, y down, z
forward. The world is ENU, centred where the boat starts; compass heading is degrees
clockwise from north (``watercraft_msgs_py.frames``).
"""

from dataclasses import dataclass
from dataclasses import field
from dataclasses import replace
import math

import cv2
import numpy as np

from watercraft_vision.core.camera import CameraModel
from watercraft_vision.core.camera import EARTH_RADIUS_M
from watercraft_msgs_py.frames import bearing_from_north_deg
from watercraft_msgs_py.frames import enu_yaw_of_target
from watercraft_msgs_py.frames import heading_deg_to_enu_yaw

GRAVITY = 9.81
OBSTACLE_KINDS = ('buoy', 'boat', 'swimmer')
WATER_KINDS = ('sea', 'lake')
SEA_STATES = ('calm', 'rough')
# Columns at which the truth samples the horizon and the water edge (as the pipeline does).
SAMPLE_STEP_PX = 8

# Label image values (Scene.labels)
LABEL_SKY = 0
LABEL_WATER = 1
LABEL_FIRST_OBSTACLE = 2


# --------------------------------------------------------------------------------------
# Public data


@dataclass(frozen=True)
class ObstacleSpec:
    """An obstacle to place in a scene.

    Attributes
    ----------
    kind : str
        ``'buoy'``, ``'boat'`` or ``'swimmer'``.
    bearing_rad : float
        Bearing of the obstacle's centre from the bow at the first frame (REP 103, left
        positive), in the level frame.
    range_m : float
        Horizontal distance from the camera at the first frame, metres.
    velocity_enu : (float, float)
        Velocity over the water (east, north) in m/s; only sequences use it.
    style : int or None
        Shape and colour variant (None: drawn from the scene's seed).
    scale : float
        Size factor on the kind's default size.
    """

    kind: str = 'buoy'
    bearing_rad: float = 0.0
    range_m: float = 30.0
    velocity_enu: tuple = (0.0, 0.0)
    style: int | None = None
    scale: float = 1.0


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


@dataclass
class _World:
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


# --------------------------------------------------------------------------------------
# Geometry


def _rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


# optical (x right, y down, z forward) from camera body (x forward, y left, z up)
_OPTICAL_FROM_BODY = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def camera_rotation(heading_deg, roll_rad, pitch_rad):
    """Rotation world(ENU) <- camera body, for a camera looking along the bow.

    ``R = Rz(yaw) Ry(pitch) Rx(roll)`` with yaw the bow's ENU yaw (REP 103 Euler order).
    """
    yaw = heading_deg_to_enu_yaw(heading_deg)
    return _rot_z(yaw) @ _rot_y(pitch_rad) @ _rot_x(roll_rad)


def horizon_dip_rad(camera_height_m):
    """Depression of the sea horizon below level for an eye at ``camera_height_m``.

    dip = acos(R / (R + h)), about 0.6 mrad for 1.2 m (R = 6371 km).
    """
    h = float(camera_height_m)
    return math.acos(EARTH_RADIUS_M / (EARTH_RADIUS_M + h))


class _Projector:
    """Projects world points (ENU, metres) to distorted pixels for one camera pose."""

    def __init__(self, camera, R_world_cam, position_enu):
        self.camera = camera
        R_opt_world = _OPTICAL_FROM_BODY @ R_world_cam.T
        self.rvec, _ = cv2.Rodrigues(R_opt_world)
        self.tvec = -R_opt_world @ np.asarray(position_enu, dtype=float)
        self.R_opt_world = R_opt_world
        self.position = np.asarray(position_enu, dtype=float)
        self.dist = (np.asarray(camera.D, dtype=float) if len(camera.D)
                     else np.zeros(5))

    def project(self, points_enu):
        """(N, 3) world points -> (N, 2) pixels, and a mask of points in front."""
        pts = np.asarray(points_enu, dtype=np.float64).reshape(-1, 3)
        depth = (pts - self.position) @ self.R_opt_world[2]
        uv, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), self.rvec, self.tvec,
                                  self.camera.K.astype(np.float64), self.dist)
        return uv.reshape(-1, 2), depth > 1e-6


def _pixel_rays(camera):
    """Unit ray directions in the optical frame for every pixel centre, (H, W, 3)."""
    u, v = np.meshgrid(np.arange(camera.width, dtype=np.float64),
                       np.arange(camera.height, dtype=np.float64))
    pts = np.stack([u.ravel(), v.ravel()], axis=1)
    if len(camera.D) and np.any(camera.D):
        norm = cv2.undistortPoints(pts.reshape(-1, 1, 2), camera.K, camera.D).reshape(-1, 2)
    else:
        norm = np.stack([(pts[:, 0] - camera.cx) / camera.fx,
                         (pts[:, 1] - camera.cy) / camera.fy], axis=1)
    rays = np.concatenate([norm, np.ones((len(norm), 1))], axis=1)
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    return rays.reshape(camera.height, camera.width, 3)


def true_horizon(camera, R_world_cam, camera_height_m, columns):
    """Rows of the true sea horizon at ``columns`` (float pixels, distorted image).

    The horizon is the cone of directions at the dip angle below level; it is projected
    densely through the camera (with distortion) and interpolated at the columns.

    Returns
    -------
    rows : ndarray
        Row at each column (may lie outside the image when the horizon does).
    """
    dip = horizon_dip_rad(camera_height_m)
    fwd = R_world_cam[:, 0]
    yaw0 = math.atan2(fwd[1], fwd[0])
    half = 0.5 * camera.horizontal_fov_rad + 0.6
    az = yaw0 + np.linspace(-half, half, 6001)
    dirs = np.stack([np.cos(az) * math.cos(dip), np.sin(az) * math.cos(dip),
                     np.full_like(az, -math.sin(dip))], axis=1)
    proj = _Projector(camera, R_world_cam, np.zeros(3))
    uv, front = proj.project(dirs * 1e7)
    # Only the part of the curve that the distortion model maps monotonically (near the
    # image); far outside, polynomial distortion folds back.
    ideal_x = (dirs @ proj.R_opt_world.T)
    with np.errstate(divide='ignore', invalid='ignore'):
        xn = ideal_x[:, 0] / ideal_x[:, 2]
    limit = 1.3 * (camera.width / 2.0) / camera.fx
    keep = front & (np.abs(xn) < limit)
    u, v = uv[keep, 0], uv[keep, 1]
    order = np.argsort(u)
    u, v = u[order], v[order]
    return np.interp(np.asarray(columns, dtype=float), u, v)


def _sample_columns(width):
    cols = list(range(0, width, SAMPLE_STEP_PX))
    if cols[-1] != width - 1:
        cols.append(width - 1)
    return np.array(cols)


# --------------------------------------------------------------------------------------
# World construction (all randomness here)


def _fbm_texture(rng, size=512, base_cells=4, octaves=6, persistence=0.55):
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


def _wave_field(rng, water, sea_state):
    """Wave components: wavevectors (N, 2), amplitudes, angular frequencies, phases."""
    rough = sea_state == 'rough'
    if water == 'lake':
        lam_max = 8.0 if rough else 3.0
        slope = 0.16 if rough else 0.06
    else:
        lam_max = 30.0 if rough else 12.0
        slope = 0.32 if rough else 0.08
    n = 30
    lam = np.geomspace(0.08, lam_max, n)
    wind = rng.uniform(0, 2 * math.pi)
    spread = math.radians(40 if rough else 28)
    theta = wind + rng.normal(0.0, spread, n)
    k = 2 * math.pi / lam
    kvec = np.stack([k * np.cos(theta), k * np.sin(theta)], axis=1)
    # Equal slope variance per component (a k constant), slightly more in the short waves
    # that give water its texture, and a swell component when the sea is rough.
    steep = slope / math.sqrt(n / 2.0) * (1.0 + 0.4 * rng.random(n))
    amp = steep / k
    if water == 'sea':
        swell_dir = wind + rng.normal(0.0, 0.5)
        ks = 2 * math.pi / (60.0 if rough else 40.0)
        kvec = np.vstack([kvec, [ks * math.cos(swell_dir), ks * math.sin(swell_dir)]])
        amp = np.append(amp, (0.7 if rough else 0.15))
        k = np.append(k, ks)
    omega = np.sqrt(GRAVITY * k)
    phase = rng.uniform(0, 2 * math.pi, len(k))
    return {'k': kvec, 'amp': amp, 'omega': omega, 'phase': phase}


def _colour(rng, base, jitter):
    return np.clip(np.asarray(base, float) + rng.normal(0.0, jitter, 3), 0, 255)


BUOY_COLOURS = {
    'red': (200, 35, 30), 'green': (30, 140, 60), 'yellow': (235, 200, 30),
    'orange': (245, 110, 20),
}
HULL_COLOURS = ((235, 235, 232), (30, 32, 40), (150, 30, 30), (40, 60, 120))
CAP_COLOURS = ((250, 120, 20), (240, 220, 20), (220, 30, 40), (25, 20, 18))


def _obstacle_parts(kind, style, scale, rng):
    """Silhouette of an obstacle as coloured polygons in (s, z) metres.

    s is lateral (left positive, as seen from the camera), z up from the waterline; every
    part starts at z >= 0.  Returns (parts, width_m, height_m) where parts is a list of
    (polygon (N, 2), rgb).
    """
    parts = []
    if kind == 'buoy':
        name = ('red', 'green', 'yellow', 'orange')[style % 4]
        colour = _colour(rng, BUOY_COLOURS[name], 8)
        w = 0.7 * scale
        h = 1.0 * scale
        shape = style % 3
        if shape == 0:      # can: a cylinder, flat top, a white band
            body = [(-w / 2, 0), (w / 2, 0), (w / 2, h), (-w / 2, h)]
            parts.append((body, colour))
            parts.append(([(-w / 2, 0.55 * h), (w / 2, 0.55 * h), (w / 2, 0.7 * h),
                           (-w / 2, 0.7 * h)], _colour(rng, (235, 235, 230), 6)))
        elif shape == 1:    # nun: a cone on a short cylinder
            parts.append(([(-w / 2, 0), (w / 2, 0), (w / 2, 0.35 * h), (0.06 * w, h),
                           (-0.06 * w, h), (-w / 2, 0.35 * h)], colour))
        else:               # spherical mooring buoy with a short pole and a top mark
            ang = np.linspace(0.0, math.pi, 24)
            r = w / 2
            ball = [(r * math.cos(a), 0.05 * h + r * math.sin(a)) for a in ang]
            ball = [(r, 0.0)] + ball + [(-r, 0.0)]
            parts.append((ball, colour))
            parts.append(([(-0.04 * w, 0.05 * h + 0.9 * r), (0.04 * w, 0.05 * h + 0.9 * r),
                           (0.04 * w, 1.1 * h), (-0.04 * w, 1.1 * h)],
                          _colour(rng, (40, 40, 40), 5)))
            h = 1.1 * h
        return parts, w, h
    if kind == 'boat':
        hull = _colour(rng, HULL_COLOURS[style % len(HULL_COLOURS)], 6)
        length = (4.5 + 1.5 * (style % 3)) * scale
        hull_h = 0.9 * scale
        gun = length / 2
        parts.append(([(-0.42 * length, 0), (0.45 * length, 0), (gun, hull_h),
                       (-gun, hull_h)], hull))
        stripe = _colour(rng, (25, 25, 30) if hull.mean() > 128 else (220, 220, 215), 6)
        parts.append(([(-0.48 * length, 0.75 * hull_h), (0.49 * length, 0.75 * hull_h),
                       (gun, hull_h), (-gun, hull_h)], stripe))
        cabin_w = 0.35 * length
        cabin_h = 0.8 * scale
        c0 = -0.05 * length
        parts.append(([(c0 - cabin_w / 2, hull_h), (c0 + cabin_w / 2, hull_h),
                       (c0 + 0.4 * cabin_w, hull_h + cabin_h),
                       (c0 - cabin_w / 2, hull_h + cabin_h)],
                      _colour(rng, (225, 225, 220), 8)))
        parts.append(([(c0 - 0.4 * cabin_w, hull_h + 0.35 * cabin_h),
                       (c0 + 0.35 * cabin_w, hull_h + 0.35 * cabin_h),
                       (c0 + 0.3 * cabin_w, hull_h + 0.75 * cabin_h),
                       (c0 - 0.4 * cabin_w, hull_h + 0.75 * cabin_h)],
                      _colour(rng, (35, 45, 55), 5)))
        height = hull_h + cabin_h
        if style % 2 == 1:  # a sailing boat: mast and a furled white sail
            mast_h = 2.2 * length
            parts.append(([(c0 - 0.02, hull_h), (c0 + 0.02, hull_h),
                           (c0 + 0.02, hull_h + mast_h), (c0 - 0.02, hull_h + mast_h)],
                          _colour(rng, (200, 200, 200), 5)))
            parts.append(([(c0 + 0.03, hull_h + 0.1 * mast_h), (c0 + 0.35 * length,
                           hull_h + 0.1 * mast_h), (c0 + 0.03, hull_h + 0.95 * mast_h)],
                          _colour(rng, (245, 245, 240), 4)))
            height = hull_h + mast_h
        return parts, length, height
    if kind == 'swimmer':
        cap = _colour(rng, CAP_COLOURS[style % len(CAP_COLOURS)], 6)
        skin = _colour(rng, (200, 150, 120), 10)
        r = 0.11 * scale
        ang = np.linspace(0.0, math.pi, 20)
        head = [(r, 0.0)] + [(r * math.cos(a), 0.1 * scale + r * math.sin(a)) for a in ang]
        head += [(-r, 0.0)]
        face = [(r, 0.0), (r, 0.1 * scale), (-r, 0.1 * scale), (-r, 0.0)]
        parts.append((face, skin))
        parts.append((head, cap))
        # shoulders just breaking the surface
        parts.append(([(-2.0 * r, 0), (2.0 * r, 0), (1.4 * r, 0.05 * scale),
                       (-1.4 * r, 0.05 * scale)], skin * 0.8))
        return parts, 4.0 * r, 0.1 * scale + r
    raise ValueError(f'unknown obstacle kind {kind!r}; known: {", ".join(OBSTACLE_KINDS)}')


def _make_world(seed, water='sea', sea_state='calm', sun_glint=0.35, clouds=0.5,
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
    waves = _wave_field(rng, water, sea_state)
    if water == 'lake':
        body = _colour(rng, (38, 62, 52), 6)
    else:
        body = _colour(rng, (18, 52, 78), 6)
    zenith = _colour(rng, (70, 120, 205), 10)
    horizon_rgb = _colour(rng, (185, 205, 228), 6)
    haze_rgb = _colour(rng, (190, 200, 212), 5)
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
    cloud_tex = _fbm_texture(rng)
    cloud_tint = _fbm_texture(rng, size=128, base_cells=2, octaves=3)
    world = _World(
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
        parts, width_m, height_m = _obstacle_parts(spec.kind, style, spec.scale, rng)
        yaw = enu_yaw_of_target(heading_deg, spec.bearing_rad)
        pos = np.array([spec.range_m * math.cos(yaw), spec.range_m * math.sin(yaw)])
        world.obstacles.append({
            'spec': spec, 'style': style, 'pos0': pos, 'parts': parts,
            'width_m': width_m, 'height_m': height_m,
            'shade': 0.25 + 0.2 * rng.random(),
        })
    return world


def random_obstacles(rng, count, camera_hfov_deg=60.0, min_range_m=12.0, max_range_m=70.0):
    """``count`` obstacle specs at separate bearings inside the field of view.

    Parameters
    ----------
    rng : numpy Generator or int
        Random source (a seed is accepted).
    count : int
        Number of obstacles (0 allowed).

    Returns
    -------
    list of ObstacleSpec
        Bearings at least 8 degrees apart, within 80 % of the half field of view.
    """
    rng = np.random.default_rng(rng)
    half = math.radians(camera_hfov_deg) / 2 * 0.8
    specs, bearings = [], []
    for _ in range(int(count)):
        for _attempt in range(100):
            b = rng.uniform(-half, half)
            if all(abs(b - o) > math.radians(8) for o in bearings):
                break
        kind = OBSTACLE_KINDS[int(rng.integers(0, 3))]
        lo = min_range_m if kind != 'swimmer' else min_range_m * 0.8
        hi = max_range_m if kind == 'boat' else (0.6 * max_range_m if kind == 'buoy'
                                                 else 0.35 * max_range_m)
        rng_m = float(rng.uniform(lo, max(hi, lo + 1)))
        bearings.append(b)
        specs.append(ObstacleSpec(kind=kind, bearing_rad=float(b), range_m=rng_m))
    return specs


# --------------------------------------------------------------------------------------
# Rendering


def _smoothstep(x, a, b):
    t = np.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def _sample(tex, mx, my):
    """Bilinear lookup of a wrapping texture at float texel coordinates (N,)."""
    n = len(mx)
    cols = 1024
    rows = -(-n // cols)
    pad = rows * cols - n
    mxp = np.concatenate([mx, np.zeros(pad, np.float32)]).reshape(rows, cols)
    myp = np.concatenate([my, np.zeros(pad, np.float32)]).reshape(rows, cols)
    out = cv2.remap(tex, mxp, myp, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.ravel()[:n]


def _sky_colour(world, dirs, with_clouds=True):
    """Sky radiance (N, 3) float for unit world directions (N, 3)."""
    el = np.arcsin(np.clip(dirs[:, 2], -1.0, 1.0))
    el_pos = np.clip(el, 0.0, None)
    t = 1.0 - np.exp(-el_pos / 0.28)
    col = world.sky_horizon_rgb[None, :] * (1 - t[:, None]) + world.sky_zenith_rgb[None, :] \
        * t[:, None]
    cos_sun = np.clip(dirs @ world.sun_dir, -1.0, 1.0)
    halo = 0.35 * np.exp((cos_sun - 1.0) / 0.02) + 0.12 * np.exp((cos_sun - 1.0) / 0.2)
    col = col + halo[:, None] * np.array([255.0, 240.0, 215.0])[None, :]
    if with_clouds and world.cloud_cover > 0:
        sel = el > 0.004
        if np.any(sel):
            d = dirs[sel]
            layer = 1000.0 / np.clip(d[:, 2], 1e-4, None)
            X = d[:, 0] * layer + world.cloud_offset[0]
            Y = d[:, 1] * layer + world.cloud_offset[1]
            size = world.cloud_tex.shape[0]
            tile = 8000.0
            mx = np.mod(X / tile * size, size).astype(np.float32)
            my = np.mod(Y / tile * size, size).astype(np.float32)
            fine = _sample(world.cloud_tex, mx, my)
            coarse = _sample(world.cloud_tex_blur, mx, my)
            # texel footprint grows as 1 / sin^2(el) near the horizon: fade to the blur
            e = el[sel]
            footprint = 1.0 / np.clip(np.sin(e) ** 2, 1e-6, None) * 0.02
            w = np.clip(np.log2(np.clip(footprint, 1.0, None)) / 3.0, 0.0, 1.0)
            dens = fine * (1 - w) + coarse * w
            thresh = 1.0 - world.cloud_cover
            alpha = _smoothstep(dens, thresh * 0.85, thresh * 0.85 + 0.25)
            alpha *= _smoothstep(e, 0.01, 0.09)
            size_t = world.cloud_tint.shape[0]
            tx = np.mod(X / (3 * tile) * size_t, size_t).astype(np.float32)
            ty = np.mod(Y / (3 * tile) * size_t, size_t).astype(np.float32)
            tint = _sample(world.cloud_tint, tx, ty)
            white = np.array([246.0, 246.0, 244.0])
            grey = np.array([150.0, 156.0, 168.0])
            warm = np.array([245.0, 222.0, 200.0])
            g = _smoothstep(tint, 0.45, 0.8)[:, None]
            wm = _smoothstep(0.35 - tint, 0.0, 0.2)[:, None]
            ccol = white[None, :] * (1 - g) + grey[None, :] * g
            ccol = ccol * (1 - wm) + warm[None, :] * wm
            # thick cloud is darker underneath
            thick = _smoothstep(dens, thresh + 0.15, thresh + 0.45)[:, None]
            ccol = ccol * (1.0 - 0.25 * thick)
            # the air between camera and cloud scatters blue as the clear sky does, so a
            # cloud's blue is close to the sky's (why clouds fade in the PSI at 415 nm)
            ccol[:, 2] = 0.45 * col[sel, 2] + 0.55 * ccol[:, 2]
            col[sel] = col[sel] * (1 - alpha[:, None]) + ccol * alpha[:, None]
    return col


def _water_colour(world, dirs, cam_pos, cam_height, fx, time_s):
    """Water radiance (N, 3) for unit world rays that hit the sea, and distances (N,)."""
    R = EARTH_RADIUS_M
    h = cam_height
    dip = horizon_dip_rad(h)
    sin_dep = np.clip(-dirs[:, 2], math.sin(dip) + 1e-9, None)
    disc = np.clip((R + h) ** 2 * sin_dep ** 2 - (2 * R * h + h * h), 0.0, None)
    dist = (2 * R * h + h * h) / ((R + h) * sin_dep + np.sqrt(disc))
    horiz = dirs[:, :2] / np.clip(np.linalg.norm(dirs[:, :2], axis=1, keepdims=True),
                                  1e-9, None)
    X = cam_pos[0] + dist * dirs[:, 0]
    Y = cam_pos[1] + dist * dirs[:, 1]
    lat = np.stack([-horiz[:, 1], horiz[:, 0]], axis=1)
    # ground footprint of one pixel: across the ray ~ d / f, along it ~ d / (f sin(dep))
    fp_lat = dist / fx
    fp_rad = dist / (fx * np.clip(sin_dep, 1e-4, None))
    wv = world.waves
    gx = np.zeros_like(X)
    gy = np.zeros_like(X)
    lost = np.zeros_like(X)
    for (kx, ky), a, w, p in zip(wv['k'], wv['amp'], wv['omega'], wv['phase']):
        kr = kx * horiz[:, 0] + ky * horiz[:, 1]
        kl = kx * lat[:, 0] + ky * lat[:, 1]
        f_px = np.hypot(kr * fp_rad, kl * fp_lat)
        gain = np.exp(-0.5 * (0.9 * f_px) ** 2)
        s = -a * np.sin(kx * X + ky * Y - w * time_s + p) * gain
        gx += s * kx
        gy += s * ky
        lost += (a * math.hypot(kx, ky)) ** 2 * (1 - gain ** 2)
    n = np.stack([-gx, -gy, np.ones_like(gx)], axis=1)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    cos_i = np.clip(-(dirs * n).sum(axis=1), 0.0, 1.0)
    fresnel = 0.02 + 0.98 * (1 - cos_i) ** 5
    # Roughness finer than a pixel still tilts facets: it lowers the grazing reflection.
    fresnel *= world.reflectance / (1.0 + 3.0 * np.sqrt(lost))
    refl = dirs + 2 * cos_i[:, None] * n
    refl[:, 2] = np.abs(refl[:, 2])
    refl /= np.linalg.norm(refl, axis=1, keepdims=True)
    sky = _sky_colour(world, refl, with_clouds=False)
    # depth-dependent body colour: darker looking down, a little lighter at grazing angles
    body = world.body_rgb[None, :] * (0.75 + 0.5 * (1 - sin_dep[:, None]))
    col = fresnel[:, None] * sky + (1 - fresnel[:, None]) * body
    if world.sun_glint > 0:
        cos_s = np.clip(refl @ world.sun_dir, -1.0, 1.0)
        spec = np.exp((cos_s - 1.0) / 0.0006) + 0.15 * np.exp((cos_s - 1.0) / 0.01)
        col = col + world.sun_glint * 2.0 * spec[:, None] * np.array([255.0, 245.0, 225.0])
    aerial = world.haze * (1.0 - np.exp(-dist / world.visibility_m))
    col = col * (1 - aerial[:, None]) + world.haze_rgb[None, :] * aerial[:, None]
    return col, dist


def _obstacle_state(world, obs, time_s):
    pos = obs['pos0'] + np.asarray(obs['spec'].velocity_enu, dtype=float) * time_s
    return pos


def _subdivide(poly, step):
    poly = np.asarray(poly, dtype=float)
    out = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
        for j in range(n):
            out.append(a + (b - a) * j / n)
    return np.array(out)


def _coverage(uv, width, height):
    """Anti-aliased coverage in [0, 1] of a pixel polygon (N, 2), float32 (H, W)."""
    mask = np.zeros((height, width), np.uint8)
    shift = 4
    pts = np.round(uv * (1 << shift)).astype(np.int32)
    # fillPoly's sub-pixel points address pixel centres at integer coordinates
    cv2.fillPoly(mask, [pts], 255, lineType=cv2.LINE_AA, shift=shift)
    return mask.astype(np.float32) / 255.0


def _render_obstacles(world, image, labels_cover, projector, boat_pos, heading_deg,
                      cam_height, time_s, width, height):
    """Paint obstacles far to near; return the truth records and coverage maps."""
    records = []
    items = []
    for index, obs in enumerate(world.obstacles):
        pos = _obstacle_state(world, obs, time_s)
        rel = pos - boat_pos[:2]
        rng_m = float(np.hypot(*rel))
        items.append((rng_m, index, obs, pos))
    items.sort(key=lambda x: -x[0])
    covers = {}
    for rng_m, index, obs, pos in items:
        rel = pos - boat_pos[:2]
        yaw_target = math.atan2(rel[1], rel[0])
        lat = np.array([-math.sin(yaw_target), math.cos(yaw_target)])
        # the water surface (z = 0 under the boat) drops away with the earth's curvature
        z0 = -rng_m ** 2 / (2 * EARTH_RADIUS_M)
        union = np.zeros((height, width), np.float32)
        step = max(0.02, rng_m / 400.0)
        colour_layer = np.zeros((height, width, 3), np.float32)
        any_front = False
        for poly, rgb in obs['parts']:
            pts2 = _subdivide(poly, step)
            world_pts = np.stack([pos[0] + pts2[:, 0] * lat[0], pos[1] + pts2[:, 0] * lat[1],
                                  z0 + pts2[:, 1]], axis=1)
            uv, front = projector.project(world_pts)
            if not np.all(front):
                continue
            any_front = True
            cov = _coverage(uv, width, height)
            union = np.maximum(union, cov)
            colour_layer = colour_layer * (1 - cov[:, :, None]) + \
                np.asarray(rgb, np.float32)[None, None, :] * cov[:, :, None]
        if not any_front or union.max() <= 0:
            continue
        ys, xs = np.nonzero(union > 0)
        x0, x1 = xs.min(), xs.max()
        # cylinder-like shading across the obstacle, lit from the sun's side
        cols = np.arange(width, dtype=np.float32)
        tcol = (cols - x0) / max(1.0, float(x1 - x0)) * 2 - 1
        sun_side = 1.0 if (world.sun_dir[:2] @ lat) > 0 else -1.0
        shade = 1.0 - obs['shade'] * (0.5 + 0.5 * sun_side * tcol) ** 2
        colour_layer *= shade[None, :, None]
        aerial = world.haze * (1.0 - math.exp(-rng_m / world.visibility_m))
        colour_layer = colour_layer * (1 - aerial) + world.haze_rgb[None, None, :] * aerial
        # broken reflection below the waterline (the mirror image, in stripes)
        if world.reflections > 0:
            refl = np.zeros((height, width), np.float32)
            for poly, _ in obs['parts']:
                pts2 = _subdivide(poly, step)
                world_pts = np.stack([pos[0] + pts2[:, 0] * lat[0],
                                      pos[1] + pts2[:, 0] * lat[1],
                                      z0 - 0.7 * pts2[:, 1]], axis=1)
                uv, front = projector.project(world_pts)
                if np.all(front):
                    refl = np.maximum(refl, _coverage(uv, width, height))
            rows = np.arange(height, dtype=np.float32)[:, None]
            stripes = 0.5 + 0.5 * np.cos(rows * 2.1 + (world.seed + index) * 1.3)
            alpha_r = refl * (1 - union) * world.reflections * stripes
            mean_rgb = (colour_layer * union[:, :, None]).sum(axis=(0, 1)) / max(
                union.sum(), 1e-6)
            image[:] = image * (1 - alpha_r[:, :, None]) + mean_rgb[None, None, :] * 0.7 * \
                alpha_r[:, :, None]
        image[:] = image * (1 - union[:, :, None]) + colour_layer * union[:, :, None]
        covers[index] = union
        spec = obs['spec']
        base = np.array([[pos[0], pos[1], z0]])
        foot_uv, _ = projector.project(base)
        ideal = projector.R_opt_world @ (base[0] - projector.position)
        bearing_cam = -math.atan(ideal[0] / ideal[2])
        yaw_bow = heading_deg_to_enu_yaw(heading_deg)
        rel_bearing = math.atan2(math.sin(yaw_target - yaw_bow), math.cos(yaw_target - yaw_bow))
        records.append({
            'index': index, 'kind': spec.kind, 'style': obs['style'],
            'bearing_rad': rel_bearing, 'bearing_camera_rad': bearing_cam,
            'bearing_from_north_deg': bearing_from_north_deg(heading_deg, rel_bearing),
            'range_m': rng_m, 'foot_row': float(foot_uv[0, 1]),
            'foot_col': float(foot_uv[0, 0]),
            'width_m': float(obs['width_m']), 'height_m': float(obs['height_m']),
            'position_enu': [float(pos[0]), float(pos[1])],
            'coverage_sum': float(union.sum()),
        })
    # visible pixels after occlusion by nearer obstacles (painted later)
    order = [r['index'] for r in records]  # far to near
    visible = {}
    for i, idx in enumerate(order):
        vis = covers[idx].copy()
        for nearer in order[i + 1:]:
            vis *= (1 - covers[nearer])
        visible[idx] = vis
    return records, visible


def render(world, camera, *, heading_deg=0.0, roll_rad=0.0, pitch_rad=0.0,
           camera_height_m=1.5, boat_position_enu=(0.0, 0.0), time_s=0.0, rng=None):
    """Render one frame of ``world`` (see ``make_scene``); returns a Scene."""
    if camera_height_m <= 0:
        raise ValueError(f'camera_height_m must be positive, got {camera_height_m}')
    width, height = camera.width, camera.height
    R = camera_rotation(heading_deg, roll_rad, pitch_rad)
    cam_pos = np.array([boat_position_enu[0], boat_position_enu[1], camera_height_m])
    rays_opt = _pixel_rays(camera).reshape(-1, 3)
    dirs = rays_opt @ (R @ _OPTICAL_FROM_BODY.T).T
    dip = horizon_dip_rad(camera_height_m)
    # signed angular distance from the horizon cone, in pixels (positive = below it)
    el = np.arcsin(np.clip(dirs[:, 2], -1, 1))
    below_px = (-el - dip) * camera.fy
    water_alpha = np.clip(0.5 + below_px, 0.0, 1.0)
    img = np.zeros((width * height, 3), np.float64)
    sky_sel = water_alpha < 1.0
    water_sel = water_alpha > 0.0
    img[sky_sel] = _sky_colour(world, dirs[sky_sel]) * (1 - water_alpha[sky_sel, None])
    wdirs = dirs[water_sel].copy()
    # rays on the horizon's pixel row but above it take the colour at the horizon
    wcol, _ = _water_colour(world, wdirs, cam_pos, camera_height_m, camera.fx, time_s)
    img[water_sel] += wcol * water_alpha[water_sel, None]
    image = img.reshape(height, width, 3)
    projector = _Projector(camera, R, cam_pos)
    records, visible = _render_obstacles(
        world, image, None, projector, np.array([cam_pos[0], cam_pos[1], 0.0]),
        heading_deg, camera_height_m, time_s, width, height)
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
    truth, labels = _truth(camera, R, camera_height_m, heading_deg, roll_rad, pitch_rad,
                           records, visible, water_alpha.reshape(height, width), world)
    truth['time_s'] = float(time_s)
    truth['boat_position_enu'] = [float(boat_position_enu[0]), float(boat_position_enu[1])]
    return Scene(image_rgb=image_rgb, camera=camera, truth=truth, labels=labels,
                 time_s=float(time_s))


def _truth(camera, R, cam_h, heading_deg, roll_rad, pitch_rad, records, visible,
           water_alpha, world):
    width, height = camera.width, camera.height
    cols = _sample_columns(width)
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


# --------------------------------------------------------------------------------------
# Entry points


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
    world = _make_world(seed, obstacles=obstacles, heading_deg=heading,
                        camera_height_m=cam_h, **kw)
    return render(world, camera, heading_deg=heading, roll_rad=roll, pitch_rad=pitch,
                  camera_height_m=cam_h, time_s=time_s)


def turn_profile(start_deg, end_deg, t_start_s, t_end_s):
    """Heading (deg) as a smooth function of time for a turn from start to end.

    A raised-cosine ramp between ``t_start_s`` and ``t_end_s`` (zero yaw rate at both
    ends); the short way round. Returns a callable ``heading_deg(t_s)``.
    """
    delta = (end_deg - start_deg + 180.0) % 360.0 - 180.0

    def heading(t):
        x = np.clip((t - t_start_s) / max(t_end_s - t_start_s, 1e-9), 0.0, 1.0)
        return (start_deg + delta * 0.5 * (1 - math.cos(math.pi * x))) % 360.0

    return heading


def make_sequence(seed, n_frames=10, fps=5.0, width=640, height=480, heading_profile=None,
                  speed_mps=0.0, roll_amp_deg=1.5, pitch_amp_deg=0.8, **kwargs):
    """Frames of one world over time: moving waves and obstacles, a boat that turns.

    Parameters
    ----------
    heading_profile : callable, optional
        ``heading_deg(t_s)``; default a constant ``kwargs['heading_deg']`` (0).
    speed_mps : float
        Boat speed along its heading (the camera moves).
    roll_amp_deg, pitch_amp_deg : float
        Amplitude of the boat's gentle rolling and pitching in the waves (sinusoids of
        periods 3.1 s and 2.3 s with a phase from the seed).
    **kwargs
        As ``make_scene``; obstacles' ``velocity_enu`` moves them.

    Returns
    -------
    list of Scene
        ``truth['time_s']`` = i / fps; each truth is exact for its own frame.
    """
    kw = dict(kwargs)
    camera = kw.pop('camera', None) or make_camera(
        width, height, kw.pop('hfov_deg', 60.0), kw.pop('k1', -0.04), kw.pop('k2', 0.0))
    cam_h = float(kw.pop('camera_height_m', 1.5))
    heading0 = float(kw.pop('heading_deg', 0.0))
    roll0 = float(kw.pop('roll_deg', 0.0))
    pitch0 = float(kw.pop('pitch_deg', 0.0))
    profile = heading_profile or (lambda t: heading0)
    obstacles = kw.pop('obstacles', ())
    if isinstance(obstacles, (int, np.integer)):
        obstacles = random_obstacles(np.random.default_rng([int(seed), 7]), int(obstacles),
                                     math.degrees(camera.horizontal_fov_rad))
    world = _make_world(seed, obstacles=obstacles, heading_deg=profile(0.0),
                        camera_height_m=cam_h, **kw)
    phase = np.random.default_rng([int(seed), 11]).uniform(0, 2 * math.pi, 2)
    scenes = []
    pos = np.zeros(2)
    substeps = 20
    t_prev = 0.0
    for i in range(int(n_frames)):
        t = i / float(fps)
        # integrate the boat's position along its (changing) heading
        for j in range(substeps):
            ts = t_prev + (t - t_prev) * (j + 0.5) / substeps
            yaw = heading_deg_to_enu_yaw(profile(ts))
            pos += speed_mps * (t - t_prev) / substeps * np.array([math.cos(yaw),
                                                                   math.sin(yaw)])
        t_prev = t
        roll = math.radians(roll0 + roll_amp_deg * math.sin(2 * math.pi * t / 3.1 + phase[0]))
        pitch = math.radians(pitch0 + pitch_amp_deg * math.sin(2 * math.pi * t / 2.3
                                                                + phase[1]))
        scenes.append(render(world, camera, heading_deg=profile(t), roll_rad=roll,
                             pitch_rad=pitch, camera_height_m=cam_h,
                             boat_position_enu=(pos[0], pos[1]), time_s=t))
    return scenes


def crossing_turn_sequence(seed, n_frames=12, fps=5.0, width=640, height=480,
                           start_heading_deg=40.0, turn_deg=20.0, **kwargs):
    """The turn while an obstacle crosses: the boat turns to starboard by ``turn_deg``
    while a motor boat crosses its bow from starboard to port, 45 m ahead.

    Returns
    -------
    (scenes, heading_profile)
        The frames (see ``make_sequence``) and the ``heading_deg(t)`` callable, so the
        compass stream of a bag can be sampled from the same profile.
    """
    duration = (n_frames - 1) / fps
    profile = turn_profile(start_heading_deg, start_heading_deg + turn_deg,
                           0.1 * duration, 0.9 * duration)
    # The crossing boat starts 12 degrees to starboard and moves to port across the bow.
    yaw_bow = heading_deg_to_enu_yaw(start_heading_deg)
    port = np.array([-math.sin(yaw_bow), math.cos(yaw_bow)])
    speed = kwargs.pop('crossing_speed_mps', 3.0)
    crossing = ObstacleSpec(kind='boat', bearing_rad=math.radians(-12.0), range_m=45.0,
                            velocity_enu=tuple(speed * port), style=0)
    extra = list(kwargs.pop('obstacles', ()))
    scenes = make_sequence(seed, n_frames=n_frames, fps=fps, width=width, height=height,
                           heading_profile=profile, obstacles=[crossing] + extra, **kwargs)
    return scenes, profile
