"""The water line as the axis of a mirror: a calm river or lake reflects its shore.

On calm water the shore (trees, walls, boats moored at a quay) appears a second time, upside
down, under the line where it meets the water.  The reflection has the shore's colours, so
a model of appearance gives it to the shore and the water edge drops to the reflection's
foot.  What gives the reflection away is its symmetry: around the water line, the rows above
and the rows below match when one side is flipped.  The match is measured on the horizontal
gradient, which a vertical flip keeps (the vertical one changes sign) and which is blind to
the reflection being darker than what it reflects, as a normalised correlation of the K rows
above each candidate axis with the K rows below it, summed in bands of columns.  The axis is
the row of best mean correlation across the frame; each band then takes its own best row
near it (the water line follows the banks).
"""

import cv2
import numpy as np

from watercraft_vision.core.water.reduce import reduced_copy

WORK_WIDTH = 160          # columns of the copy the symmetry is measured on
HALF_HEIGHT = 12          # rows compared on each side of a candidate axis (K)
BAND = 8                  # columns per band
NEAR_ROWS = 4             # a band's own axis lies this close to the frame's (work rows)
# Mean squared horizontal gradient (work copy, Sobel units) a band needs on both sides to
# count: a smooth band correlates by chance.  64 on the a halves: at 16 the lake's ripples
# passed for mirrors (its edge 1.58 -> 4.72 %), 128 was as close with more river columns
# claiming shore as water.
MIN_ENERGY = 64.0


PAIRWISE_TERMS = 8       # numpy sums up to this many terms as a fixed tree (below)


def band_sums(values, band):
    """(rows, bands) sums of every ``band`` consecutive columns of (rows, bands * band) values.

    numpy sums along a short last axis several times slower than it adds whole planes.
    For bands of eight columns the planes are added in the order numpy's pairwise
    summation uses for eight terms, ((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7)),
    so the sums are its own to the bit (a test holds them to it); other widths are left
    to numpy.
    """
    grouped = values.reshape(values.shape[0], -1, band)
    if band != PAIRWISE_TERMS:
        return grouped.sum(axis=2)
    a = [grouped[:, :, i] for i in range(band)]
    return ((a[0] + a[1]) + (a[2] + a[3])) + ((a[4] + a[5]) + (a[6] + a[7]))


def reflection_axis(grey, work_width=WORK_WIDTH, half_height=HALF_HEIGHT, band=BAND,
                    halvings=None):
    """The mirror axis of a frame and how clearly it mirrors.

    Parameters
    ----------
    grey : (H, W) ndarray
        Luminance (uint8 or float).
    halvings : Halvings, optional
        The halvings of ``grey``, when another search shares them (``reduce``).

    Returns
    -------
    rows : (W,) float ndarray or None
        The axis row at every column (full resolution), None when the frame is too small.
    score : float
        Mean normalised correlation of the two sides across the bands at the axis (-1 to
        1; calm reflections of a textured shore about 0.5 and more, frames with nothing
        mirrored about 0.35).
    """
    grey = np.asarray(grey)
    h, w = grey.shape[:2]
    k = int(half_height)
    work_width = min(int(work_width), w)      # never enlarged
    small_h = int(round(h * work_width / max(w, 1)))
    bands = work_width // band
    if small_h < 2 * k + 2 or bands < 1:
        return None, 0.0
    small = reduced_copy(grey, work_width, small_h, halvings)
    small = cv2.GaussianBlur(small, (3, 3), 0)
    gx = cv2.Sobel(small, cv2.CV_32F, 1, 0, ksize=3)[:, :bands * band]
    candidates = np.arange(k, small_h - k)
    n = len(candidates)
    # ab(s) = sum over d = 1..k of the band sums of g[s - d] * g[s + d - 1]: one product of
    # two shifted copies per d serves every candidate s at once (summed in bands once)
    ab = np.zeros((n, bands * band), np.float32)
    for d in range(1, k + 1):
        ab += gx[k - d:k - d + n] * gx[k + d - 1:k + d - 1 + n]
    ab = band_sums(ab, band)
    # aa, bb: the energies of the k rows above and below, as differences of running sums
    energy = band_sums(gx * gx, band)
    running = np.vstack([np.zeros((1, bands), np.float64), np.cumsum(energy, axis=0)])
    aa = running[candidates] - running[candidates - k]
    bb = running[candidates + k] - running[candidates]
    floor = k * band * MIN_ENERGY
    scores = np.where(np.minimum(aa, bb) > floor, ab / (np.sqrt(aa * bb) + 1e-6), 0.0)
    mean = scores.mean(axis=1)
    best = int(np.argmax(mean))
    lo, hi = max(0, best - NEAR_ROWS), min(len(candidates), best + NEAR_ROWS + 1)
    own = lo + np.argmax(scores[lo:hi], axis=0)
    band_rows = candidates[own].astype(np.float64)
    if bands >= 5:
        band_rows = np.asarray(cv2.medianBlur(band_rows.astype(np.float32)[None, :], 5)
                               ).ravel().astype(np.float64)
    centres = (np.arange(bands) + 0.5) * band * w / work_width
    rows = np.interp(np.arange(w), centres, band_rows * h / small_h)
    return rows, float(mean[best])
