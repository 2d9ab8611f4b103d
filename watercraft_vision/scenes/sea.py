"""The water of the synthetic scenes: travelling gravity waves seen through a pinhole.

~30 wave components from ripples (8 cm) to swell (tens of metres); each pixel's ray hits the
spherical sea, the wave normal mixes a Fresnel reflection of the sky with the water's body
colour, plus sun glint and haze.  Wave components finer than a pixel's footprint are
filtered out analytically, so the far field does not alias.
"""

import math

import numpy as np

from watercraft_vision.core.camera import EARTH_RADIUS_M
from watercraft_vision.scenes.geometry import horizon_dip_rad
from watercraft_vision.scenes.sky import sky_colour

GRAVITY = 9.81


def wave_field(rng, water, sea_state):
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


def water_colour(world, dirs, cam_pos, cam_height, fx, time_s):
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
    sky = sky_colour(world, refl, with_clouds=False)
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
