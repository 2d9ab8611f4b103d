"""Obstacles of the synthetic scenes: buoys, boats and swimmers as flat silhouettes.

Each obstacle stands on the water at a known bearing and range, is projected through the
scene's camera (``cv2.projectPoints``), shaded across its width and hazed with distance,
and leaves a faint broken reflection.
"""

from dataclasses import dataclass
import math

import cv2
import numpy as np

from watercraft_msgs_py.frames import bearing_from_north_deg
from watercraft_msgs_py.frames import heading_deg_to_enu_yaw
from watercraft_vision.core.camera import EARTH_RADIUS_M

OBSTACLE_KINDS = ('buoy', 'boat', 'swimmer')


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


def jittered_colour(rng, base, jitter):
    return np.clip(np.asarray(base, float) + rng.normal(0.0, jitter, 3), 0, 255)


BUOY_COLOURS = {
    'red': (200, 35, 30), 'green': (30, 140, 60), 'yellow': (235, 200, 30),
    'orange': (245, 110, 20),
}
HULL_COLOURS = ((235, 235, 232), (30, 32, 40), (150, 30, 30), (40, 60, 120))
CAP_COLOURS = ((250, 120, 20), (240, 220, 20), (220, 30, 40), (25, 20, 18))


def obstacle_parts(kind, style, scale, rng):
    """Silhouette of an obstacle as coloured polygons in (s, z) metres.

    s is lateral (left positive, as seen from the camera), z up from the waterline; every
    part starts at z >= 0.  Returns (parts, width_m, height_m) where parts is a list of
    (polygon (N, 2), rgb).
    """
    parts = []
    if kind == 'buoy':
        name = ('red', 'green', 'yellow', 'orange')[style % 4]
        colour = jittered_colour(rng, BUOY_COLOURS[name], 8)
        w = 0.7 * scale
        h = 1.0 * scale
        shape = style % 3
        if shape == 0:      # can: a cylinder, flat top, a white band
            body = [(-w / 2, 0), (w / 2, 0), (w / 2, h), (-w / 2, h)]
            parts.append((body, colour))
            parts.append(([(-w / 2, 0.55 * h), (w / 2, 0.55 * h), (w / 2, 0.7 * h),
                           (-w / 2, 0.7 * h)], jittered_colour(rng, (235, 235, 230), 6)))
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
                          jittered_colour(rng, (40, 40, 40), 5)))
            h = 1.1 * h
        return parts, w, h
    if kind == 'boat':
        hull = jittered_colour(rng, HULL_COLOURS[style % len(HULL_COLOURS)], 6)
        length = (4.5 + 1.5 * (style % 3)) * scale
        hull_h = 0.9 * scale
        gun = length / 2
        parts.append(([(-0.42 * length, 0), (0.45 * length, 0), (gun, hull_h),
                       (-gun, hull_h)], hull))
        stripe = jittered_colour(rng, (25, 25, 30) if hull.mean() > 128 else (220, 220, 215), 6)
        parts.append(([(-0.48 * length, 0.75 * hull_h), (0.49 * length, 0.75 * hull_h),
                       (gun, hull_h), (-gun, hull_h)], stripe))
        cabin_w = 0.35 * length
        cabin_h = 0.8 * scale
        c0 = -0.05 * length
        parts.append(([(c0 - cabin_w / 2, hull_h), (c0 + cabin_w / 2, hull_h),
                       (c0 + 0.4 * cabin_w, hull_h + cabin_h),
                       (c0 - cabin_w / 2, hull_h + cabin_h)],
                      jittered_colour(rng, (225, 225, 220), 8)))
        parts.append(([(c0 - 0.4 * cabin_w, hull_h + 0.35 * cabin_h),
                       (c0 + 0.35 * cabin_w, hull_h + 0.35 * cabin_h),
                       (c0 + 0.3 * cabin_w, hull_h + 0.75 * cabin_h),
                       (c0 - 0.4 * cabin_w, hull_h + 0.75 * cabin_h)],
                      jittered_colour(rng, (35, 45, 55), 5)))
        height = hull_h + cabin_h
        if style % 2 == 1:  # a sailing boat: mast and a furled white sail
            mast_h = 2.2 * length
            parts.append(([(c0 - 0.02, hull_h), (c0 + 0.02, hull_h),
                           (c0 + 0.02, hull_h + mast_h), (c0 - 0.02, hull_h + mast_h)],
                          jittered_colour(rng, (200, 200, 200), 5)))
            parts.append(([(c0 + 0.03, hull_h + 0.1 * mast_h), (c0 + 0.35 * length,
                           hull_h + 0.1 * mast_h), (c0 + 0.03, hull_h + 0.95 * mast_h)],
                          jittered_colour(rng, (245, 245, 240), 4)))
            height = hull_h + mast_h
        return parts, length, height
    if kind == 'swimmer':
        cap = jittered_colour(rng, CAP_COLOURS[style % len(CAP_COLOURS)], 6)
        skin = jittered_colour(rng, (200, 150, 120), 10)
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


def obstacle_position(obs, time_s):
    """ENU position (east, north) of an obstacle of the world at ``time_s``, metres."""
    return obs['pos0'] + np.asarray(obs['spec'].velocity_enu, dtype=float) * time_s


def subdivide(poly, step):
    poly = np.asarray(poly, dtype=float)
    out = []
    for i in range(len(poly)):
        a, b = poly[i], poly[(i + 1) % len(poly)]
        n = max(1, int(math.ceil(np.linalg.norm(b - a) / step)))
        for j in range(n):
            out.append(a + (b - a) * j / n)
    return np.array(out)


def coverage(uv, width, height):
    """Anti-aliased coverage in [0, 1] of a pixel polygon (N, 2), float32 (H, W)."""
    mask = np.zeros((height, width), np.uint8)
    shift = 4
    pts = np.round(uv * (1 << shift)).astype(np.int32)
    # fillPoly's sub-pixel points address pixel centres at integer coordinates
    cv2.fillPoly(mask, [pts], 255, lineType=cv2.LINE_AA, shift=shift)
    return mask.astype(np.float32) / 255.0


def paint_obstacles(world, image, projector, boat_pos, heading_deg, time_s, width, height):
    """Paint obstacles far to near; return the truth records and coverage maps."""
    records = []
    items = []
    for index, obs in enumerate(world.obstacles):
        pos = obstacle_position(obs, time_s)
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
            pts2 = subdivide(poly, step)
            world_pts = np.stack([pos[0] + pts2[:, 0] * lat[0], pos[1] + pts2[:, 0] * lat[1],
                                  z0 + pts2[:, 1]], axis=1)
            uv, front = projector.project(world_pts)
            if not np.all(front):
                continue
            any_front = True
            cov = coverage(uv, width, height)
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
                pts2 = subdivide(poly, step)
                world_pts = np.stack([pos[0] + pts2[:, 0] * lat[0],
                                      pos[1] + pts2[:, 0] * lat[1],
                                      z0 - 0.7 * pts2[:, 1]], axis=1)
                uv, front = projector.project(world_pts)
                if np.all(front):
                    refl = np.maximum(refl, coverage(uv, width, height))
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
