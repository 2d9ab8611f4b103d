"""CPU time of the water model per 640x480 real frame, with the horizon stage as a reference.

Run ``taskset -c 0 ./bootstrap run python tools/water_speed.py [--repeats N]``: four frames
of each water set of ../shared/data, resized to 640x480 with area averaging, PSI computed
once; per frame and repeat (the first pass untimed), the CPU time (``time.process_time``,
less disturbed by other processes than wall time on a loaded machine) of the horizon
detector and of each water preset, in the same run, one OpenCV thread.
"""

import argparse
import os
import sys
import time

import cv2
import numpy as np

from watercraft_msgs_py.paths import shared_data_dir
from watercraft_vision.core.horizon import HorizonDetector
from watercraft_vision.core.psi import grey_for_vision
from watercraft_vision.core.water import WaterModel
from watercraft_vision.core.water import WaterParams
from watercraft_vision.tools.bench.real_frames import real_frames

PRESETS = (('improved', {}), ('improved', {'line_start': False, 'line_weight': 0.0}),
           ('faithful', {}))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--data', default=None)
    parser.add_argument('--repeats', type=int, default=4)
    args = parser.parse_args(argv)
    data = args.data or str(shared_data_dir() or '../shared/data')
    if not os.path.isdir(os.path.join(data, 'water')):
        print(f'water_speed: no water sets under {data}', file=sys.stderr)
        return 1
    cv2.setNumThreads(1)
    images = [(f, grey_for_vision(f, 'bgr8')) for _, frames in real_frames(data_dir=data)
              for f in frames]
    for preset, overrides in PRESETS:
        model = WaterModel(WaterParams.preset(preset, **overrides))
        horizon_detector = HorizonDetector()
        times = {'horizon': [], 'water': []}
        for repeat in range(args.repeats + 1):
            for image, grey in images:
                t0 = time.process_time()
                horizon = horizon_detector.detect(grey)
                t1 = time.process_time()
                model.segment(image, encoding='bgr8', psi=grey, horizon=horizon)
                t2 = time.process_time()
                if repeat:
                    times['horizon'].append((t1 - t0) * 1e3)
                    times['water'].append((t2 - t1) * 1e3)
        label = preset + ''.join(f' {k}={v}' for k, v in overrides.items())
        water, horizon = np.median(times['water']), np.median(times['horizon'])
        print(f'{label:45s} water {water:6.2f} ms CPU (median of {len(times["water"])}), '
              f'horizon in the same run {horizon:6.2f} ms')
    return 0


if __name__ == '__main__':
    sys.exit(main())
