"""CPU time of the obstacle step per 640x480 real frame, against another commit in the same run.

Run ``./bootstrap run python tools/obstacle_speed.py [--against COMMIT] [--repeats N]
[--set-param NAME=VALUE]``: every image of ``obstacles/udlm_sea`` and
``obstacles/shore_livecams`` resized to 640x480 with area averaging, PSI and horizon computed
once (untimed); then per frame the CPU time (``time.process_time``) of
``ObstacleDetector.detect``, one OpenCV thread, the first pass untimed.  With ``--against``,
the obstacle step of that commit (its ``watercraft_vision`` unpacked by ``git archive`` under
another name) runs on the same frames, the two alternating frame by frame, so that a loaded
machine slows both alike; the boxes of both are compared.
"""

import argparse
import json
import sys
import tempfile
import time

from commit_package import package_at
import cv2
import numpy as np
from water_study import setting

from watercraft_msgs_py.paths import shared_data_dir
from watercraft_vision.core.obstacles import ObstacleDetector
from watercraft_vision.core.pipeline import Pipeline

SETS = ('udlm_sea', 'shore_livecams')


def frames(folder, size=(640, 480)):
    """(name, grey, horizon) of every image of a box set, in name order."""
    rows = [json.loads(line) for line in open(folder / 'labels.jsonl', encoding='utf-8')
            if line.strip()]
    pipe = Pipeline({'detect_obstacles': False, 'water': {'variant': 'thesis'}})
    out = []
    for row in sorted(rows, key=lambda r: r['image']):
        bgr = cv2.resize(cv2.imread(str(folder / row['image'])), size,
                         interpolation=cv2.INTER_AREA)
        analysis = pipe.process(bgr, 'bgr8')
        out.append((row['image'], analysis.grey, analysis.horizon))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--against', default=None, metavar='COMMIT',
                        help='also time the obstacle step of this commit (e.g. main)')
    parser.add_argument('--repeats', type=int, default=2)
    parser.add_argument('--set-param', action='append', default=[], metavar='NAME=VALUE',
                        type=setting,
                        help='obstacle parameter of this tree (e.g. min_edge_grey=0)')
    args = parser.parse_args(argv)
    base = shared_data_dir()
    if base is None or not (base / 'obstacles').is_dir():
        print('obstacle_speed: ../shared/data not found', file=sys.stderr)
        return 1
    cv2.setNumThreads(1)
    params = dict(args.set_param)
    with tempfile.TemporaryDirectory(prefix='obstacle_speed_') as tmp:
        other = package_at(args.against, tmp, 'core.obstacles').ObstacleDetector \
            if args.against else None
        for name in SETS:
            data = frames(base / 'obstacles' / name)
            steps = {'this tree': ObstacleDetector(**params)}
            if other is not None:
                steps[args.against] = other()
            times = {k: [] for k in steps}
            boxes = {k: {} for k in steps}
            for repeat in range(args.repeats + 1):
                for image, grey, horizon in data:
                    order = list(steps) if repeat % 2 == 0 else list(steps)[::-1]
                    for key in order:
                        t0 = time.process_time()
                        result = steps[key].detect(grey, horizon)
                        if repeat:
                            times[key].append((time.process_time() - t0) * 1e3)
                        boxes[key][image] = [tuple(o.bbox) for o in result.obstacles]
            line = ', '.join(f'{k} {np.median(v):.2f} ms' for k, v in times.items())
            print(f'{name} ({len(data)} frames, 640x480, median CPU time): {line}')
            if other is not None:
                a, b = (np.array(times[k]) for k in steps)
                same = sum(boxes['this tree'][i] == boxes[args.against][i] for i, *_ in data)
                print(f'  {args.against} / this tree: median ratio {np.median(b / a):.2f}; '
                      f'same boxes on {same} of {len(data)} frames')
    return 0


if __name__ == '__main__':
    sys.exit(main())
