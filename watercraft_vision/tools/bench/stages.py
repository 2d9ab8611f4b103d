"""Stage timings on one core against the baselines, on synthetic scenes with truth.

``cv2.setNumThreads(1)``; at each size: the PSI, the horizon (improved and faithful) against
OpenCV Canny + HoughLines (``baselines.hough_horizon``), the water model (improved and
faithful, warm as in a sequence), the obstacle step against plain
Otsu (``baselines.plain_otsu_obstacles``), and the fast scale sweep against the
straightforward one (``scalespace.reference_sweep``).  Each comparison is a ratio
``baseline_ms / ours_ms`` (above 1: ours is faster), measured in the same run on the same
frames; the horizon's error and the obstacles found are shown beside the times, so a fast
wrong answer does not look good.
"""

import math
import statistics
import time

import cv2
import numpy as np

from watercraft_vision.core.horizon import detect_horizon
from watercraft_vision.core.horizon import horizon_from_points
from watercraft_vision.core.horizon import HorizonParams
from watercraft_vision.core.obstacles import ObstacleDetector
from watercraft_vision.core.psi import grey_for_vision
from watercraft_vision.core.scalespace import fast_sweep
from watercraft_vision.core.scalespace import reference_sweep
from watercraft_vision.core.scalespace import sobel_magnitude
from watercraft_vision.core.water import WaterModel
from watercraft_vision.core.water import WaterParams
from watercraft_vision.evaluation.baselines import hough_horizon
from watercraft_vision.evaluation.baselines import plain_otsu_obstacles
from watercraft_vision.scenes import make_scene

SIZES = ((640, 480), (1280, 720))
CAMERA_HEIGHT_M = 1.5


def median(values):
    """Median of a list, None for an empty one."""
    return float(statistics.median(values)) if values else None


def _timed(fn, *args, repeats=3, warmup=True, **kwargs):
    """Wall times of ``fn(*args)`` in ms over ``repeats`` calls, and the last result.

    One untimed call first (``warmup``) keeps first-call costs (imports, caches, page
    faults) out of the figures.
    """
    times = []
    result = fn(*args, **kwargs) if warmup else None
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        result = fn(*args, **kwargs)
        times.append((time.perf_counter() - t0) * 1e3)
    return times, result


def _horizon_function(variant):
    """Horizon detector of a variant as a function of the grey image (no temporal state)."""
    params = HorizonParams.preset(variant)
    return lambda grey: detect_horizon(grey, params)


def _scenes(width, height, count):
    states = ('calm', 'rough')
    return [make_scene(1000 + i, width, height, obstacles=2, sea_state=states[i % 2],
                       camera_height_m=CAMERA_HEIGHT_M) for i in range(count)]


def _horizon_error_px(result, scene):
    if not result.found:
        return None
    cols = np.array([p[0] for p in scene.truth['horizon']], float)
    rows = np.array([p[1] for p in scene.truth['horizon']], float)
    return float(np.max(np.abs(result.row_at(cols) - rows)))


def stage_timings(sizes=SIZES, n_scenes=3, repeats=3, include_faithful=True, progress=None):
    """Per-stage times (ms, median) on one core against the baselines, at each size.

    Parameters
    ----------
    sizes : sequence of (width, height)
    n_scenes : int
        Synthetic scenes per size (each with two obstacles, calm and rough in turn).
    repeats : int
        Timed calls per scene and stage.
    include_faithful : bool
        Also time the thesis-faithful variants (the faithful obstacle step sweeps 120
        scales at full resolution: slow).
    progress : callable, optional
        Called with a line of text as each size starts.

    Returns
    -------
    dict
        ``{'WxH': {'stages': {name: {'ms': median, 'n': count}}, 'ratios': {name:
        {'ours', 'baseline', 'ratio'}}, 'accuracy': {...}, 'scenes': n}}``.
    """
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        out = {}
        horizon_fns = {'horizon': _horizon_function('improved')}
        if include_faithful:
            horizon_fns['horizon_faithful'] = _horizon_function('faithful')
        horizon_fns['horizon_hough'] = hough_horizon
        for width, height in sizes:
            key = f'{width}x{height}'
            if progress:
                progress(f'stages {key}: rendering {n_scenes} scene(s)')
            scenes = _scenes(width, height, n_scenes)
            times = {}
            errors = {}
            found = {'obstacles': [0, 0, 0], 'obstacles_plain_otsu': [0, 0, 0]}

            def add(name, ms_list):
                times.setdefault(name, []).extend(ms_list)

            for scene in scenes:
                camera = scene.camera
                ms, grey = _timed(grey_for_vision, scene.image_rgb, 'rgb8', repeats=repeats)
                add('psi', ms)
                horizon = None
                for name, fn in horizon_fns.items():
                    ms, result = _timed(fn, grey, repeats=repeats)
                    add(name, ms)
                    errors.setdefault(name, []).append(_horizon_error_px(result, scene))
                    if name == 'horizon':
                        horizon = result
                if not horizon.found:
                    horizon = horizon_from_points(scene.truth['horizon'], width, height)
                for name, preset in (('water', 'improved'), ('water_faithful', 'faithful')):
                    # Warm (the previous frame's start), as in a sequence.
                    model = WaterModel(WaterParams.preset(preset))
                    ms, _ = _timed(model.segment, scene.image_rgb, encoding='rgb8', psi=grey,
                                   horizon=horizon, repeats=repeats)
                    add(name, ms)
                truth_bearings = [o['bearing_rad'] for o in scene.truth['obstacles']]
                for variant in ['improved'] + (['faithful'] if include_faithful else []):
                    detector = ObstacleDetector(variant)
                    improved = variant == 'improved'
                    ms, result = _timed(detector.detect, grey, horizon, camera,
                                        CAMERA_HEIGHT_M, repeats=repeats if improved else 1,
                                        warmup=improved)
                    name = 'obstacles' if improved else 'obstacles_faithful'
                    add(name, ms)
                    if improved:
                        _count_hits(found[name], result.obstacles, truth_bearings)
                ms, result = _timed(plain_otsu_obstacles, grey, horizon, camera,
                                    CAMERA_HEIGHT_M, repeats=repeats)
                add('obstacles_plain_otsu', ms)
                _count_hits(found['obstacles_plain_otsu'], result.obstacles, truth_bearings)
                grad = sobel_magnitude(grey)
                rows = np.arange(height)[:, None]
                below = rows > horizon.row_at(np.arange(width))[None, :] + 3
                grad = np.where(below, grad, 0).astype(np.float32)
                ms, _ = _timed(fast_sweep, grad, below, repeats=repeats)
                add('sweep_fast', ms)
                ms, _ = _timed(reference_sweep, grad, below, repeats=1, warmup=False)
                add('sweep_reference', ms)
            stages = {name: {'ms': median(v), 'n': len(v)} for name, v in times.items()}
            ratios = {}
            for label, ours, base in (('horizon_vs_hough', 'horizon', 'horizon_hough'),
                                      ('obstacles_vs_plain_otsu', 'obstacles',
                                       'obstacles_plain_otsu'),
                                      ('sweep_fast_vs_reference', 'sweep_fast',
                                       'sweep_reference')):
                a, b = stages[ours]['ms'], stages[base]['ms']
                ratios[label] = {'ours': ours, 'baseline': base,
                                 'ratio': (b / a) if a and b else None}
            accuracy = {f'{name}_max_error_px': median([e for e in errs if e is not None])
                        for name, errs in errors.items()}
            accuracy.update({f'{name}_not_found': sum(e is None for e in errs)
                             for name, errs in errors.items()})
            for name, (hit, total, extra) in found.items():
                if total:
                    accuracy[f'{name}_found'] = f'{hit}/{total}'
                    accuracy[f'{name}_false'] = extra
            out[key] = {'stages': stages, 'ratios': ratios, 'accuracy': accuracy,
                        'scenes': len(scenes)}
        return out
    finally:
        cv2.setNumThreads(threads)


def _count_hits(counter, detected, truth_bearings, tol_rad=math.radians(2.0)):
    """Add to ``[hits, total, extra]`` the truth obstacles matched by a detection within
    2 degrees of bearing, and the detections that match no truth obstacle."""
    for b in truth_bearings:
        counter[1] += 1
        if any(abs(o.bearing_rad - b) <= tol_rad for o in detected):
            counter[0] += 1
    counter[2] += sum(all(abs(o.bearing_rad - b) > tol_rad for b in truth_bearings)
                      for o in detected)
