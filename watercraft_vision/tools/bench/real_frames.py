"""The whole vision step on real frames: the pipeline's stage times on the water sets.

Frames of ../shared/data's water sets (evenly spread over each set, resized with area
averaging to 640x480), through ``core.pipeline.Pipeline`` with every stage on, one core
(``cv2.setNumThreads(1)``), each set processed as one sequence.  Synthetic scenes say little
about the water model's cost, which depends on how much shore and texture a frame holds.
"""

import json
from pathlib import Path

import cv2
import numpy as np

from watercraft_msgs_py.paths import shared_data_dir
from watercraft_vision.core.pipeline import Pipeline
from watercraft_vision.tools.bench.stages import median

WATER_SETS = ('intcatch_lake', 'usvinland_river', 'oasis_onboard')


def real_frames(n_frames=12, size=(640, 480), data_dir=None):
    """The frames of the real-frame timing: evenly spread over each water set, resized.

    Parameters
    ----------
    n_frames : int
        Frames in all, shared evenly between the sets found.
    size : (width, height)
    data_dir : path, optional
        The shared data folder (default ``shared_data_dir()``).

    Returns
    -------
    list of (str, list of ndarray)
        Per water set found, its name and its BGR frames in the set's order (area
        averaging); empty without ../shared/data.
    """
    base = Path(data_dir) if data_dir else shared_data_dir()
    folders = [base / 'water' / name for name in WATER_SETS] if base else []
    folders = [f for f in folders if (f / 'labels.jsonl').is_file()]
    out = []
    for folder in folders:
        labels = [json.loads(line) for line in
                  (folder / 'labels.jsonl').read_text().splitlines() if line.strip()]
        per_set = max(1, n_frames // len(folders))
        picks = np.unique(np.linspace(0, len(labels) - 1, per_set).round().astype(int))
        images = []
        for i in picks:
            bgr = cv2.imread(str(folder / labels[i]['image']), cv2.IMREAD_COLOR)
            if bgr is not None:
                images.append(cv2.resize(bgr, size, interpolation=cv2.INTER_AREA))
        out.append((folder.name, images))
    return out


def real_frame_timings(n_frames=12, size=(640, 480), data_dir=None):
    """The pipeline's stage times on ``real_frames`` (same parameters), one core, each set
    processed as one sequence.

    Returns
    -------
    dict
        ``available``; ``frames``, ``size``, ``stages`` ({name: median ms}) and ``total_ms``
        (median of the per-frame sum of PSI, horizon, water and obstacles) when the data
        is there, else ``reason``.
    """
    sets = real_frames(n_frames, size, data_dir)
    if not sets:
        return {'available': False, 'reason': 'no ../shared/data water sets'}
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        per_stage, totals = {}, []
        for _, images in sets:
            pipeline = Pipeline()
            for bgr in images:
                pipeline.process(bgr, 'bgr8')          # untimed: first-call costs
                ms = pipeline.process(bgr, 'bgr8').ms
                for name, value in ms.items():
                    per_stage.setdefault(name, []).append(value)
                totals.append(sum(ms.values()))
        return {'available': True, 'frames': len(totals), 'size': f'{size[0]}x{size[1]}',
                'stages': {k: median(v) for k, v in per_stage.items()},
                'total_ms': median(totals)}
    finally:
        cv2.setNumThreads(threads)
