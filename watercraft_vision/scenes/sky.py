"""The sky of the synthetic scenes: a hazy gradient, the sun's halo, clouds in perspective.

Clouds lie on a layer 1 km up (fractal noise of varying colour: white, grey, warm), filtered
towards the horizon where a pixel's footprint on the layer grows.
"""

import cv2
import numpy as np


def smoothstep(x, a, b):
    t = np.clip((x - a) / (b - a), 0.0, 1.0)
    return t * t * (3 - 2 * t)


def sample_texture(tex, mx, my):
    """Bilinear lookup of a wrapping texture at float texel coordinates (N,)."""
    n = len(mx)
    cols = 1024
    rows = -(-n // cols)
    pad = rows * cols - n
    mxp = np.concatenate([mx, np.zeros(pad, np.float32)]).reshape(rows, cols)
    myp = np.concatenate([my, np.zeros(pad, np.float32)]).reshape(rows, cols)
    out = cv2.remap(tex, mxp, myp, cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return out.ravel()[:n]


def sky_colour(world, dirs, with_clouds=True):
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
            fine = sample_texture(world.cloud_tex, mx, my)
            coarse = sample_texture(world.cloud_tex_blur, mx, my)
            # texel footprint grows as 1 / sin^2(el) near the horizon: fade to the blur
            e = el[sel]
            footprint = 1.0 / np.clip(np.sin(e) ** 2, 1e-6, None) * 0.02
            w = np.clip(np.log2(np.clip(footprint, 1.0, None)) / 3.0, 0.0, 1.0)
            dens = fine * (1 - w) + coarse * w
            thresh = 1.0 - world.cloud_cover
            alpha = smoothstep(dens, thresh * 0.85, thresh * 0.85 + 0.25)
            alpha *= smoothstep(e, 0.01, 0.09)
            size_t = world.cloud_tint.shape[0]
            tx = np.mod(X / (3 * tile) * size_t, size_t).astype(np.float32)
            ty = np.mod(Y / (3 * tile) * size_t, size_t).astype(np.float32)
            tint = sample_texture(world.cloud_tint, tx, ty)
            white = np.array([246.0, 246.0, 244.0])
            grey = np.array([150.0, 156.0, 168.0])
            warm = np.array([245.0, 222.0, 200.0])
            g = smoothstep(tint, 0.45, 0.8)[:, None]
            wm = smoothstep(0.35 - tint, 0.0, 0.2)[:, None]
            ccol = white[None, :] * (1 - g) + grey[None, :] * g
            ccol = ccol * (1 - wm) + warm[None, :] * wm
            # thick cloud is darker underneath
            thick = smoothstep(dens, thresh + 0.15, thresh + 0.45)[:, None]
            ccol = ccol * (1.0 - 0.25 * thick)
            # the air between camera and cloud scatters blue as the clear sky does, so a
            # cloud's blue is close to the sky's (why clouds fade in the PSI at 415 nm)
            ccol[:, 2] = 0.45 * col[sel, 2] + 0.55 * ccol[:, 2]
            col[sel] = col[sel] * (1 - alpha[:, None]) + ccol * alpha[:, None]
    return col
