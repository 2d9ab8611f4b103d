"""CPU time of the whole vision step per 640x480 real frame, against another commit in one run.

Run ``taskset -c 0 ./bootstrap run python tools/vision_speed.py [--against COMMIT]
[--repeats N]``: the frames of ``watercraft bench``'s real-frame timing (four of each water
set of ../shared/data, resized to 640x480 with area averaging), through
``core.pipeline.Pipeline`` with every stage on, one OpenCV thread, the first pass untimed.
Per frame, the CPU time (``time.process_time``) of the whole step and the pipeline's own
stage times.  With ``--against``, the pipeline of that commit (``commit_package``) runs on
the same frames, the two alternating frame by frame (the order swapped every repeat), so
that a loaded or throttled machine slows both alike; the median of the per-frame ratios
is printed.
"""

import argparse
import sys
import tempfile
import time

from commit_package import package_at
import cv2
import numpy as np

from watercraft_vision.core.pipeline import Pipeline
from watercraft_vision.tools.bench.real_frames import real_frames


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--against', default=None, metavar='COMMIT',
                        help='also time the pipeline of this commit (e.g. main)')
    parser.add_argument('--repeats', type=int, default=6)
    args = parser.parse_args(argv)
    images = [bgr for _, frames in real_frames() for bgr in frames]
    if not images:
        print('vision_speed: no water sets under ../shared/data', file=sys.stderr)
        return 1
    cv2.setNumThreads(1)
    with tempfile.TemporaryDirectory(prefix='vision_speed_') as tmp:
        pipelines = {'this tree': Pipeline()}
        if args.against:
            pipelines[args.against] = package_at(args.against, tmp, 'core.pipeline').Pipeline()
        times = {k: {'step': []} for k in pipelines}
        for repeat in range(args.repeats + 1):
            order = list(pipelines) if repeat % 2 == 0 else list(pipelines)[::-1]
            for image in images:
                for key in order:
                    t0 = time.process_time()
                    ms = pipelines[key].process(image, 'bgr8').ms
                    if repeat:
                        times[key]['step'].append((time.process_time() - t0) * 1e3)
                        for stage, value in ms.items():
                            times[key].setdefault(stage, []).append(value)
    for key, values in times.items():
        stages = ', '.join(f'{s} {np.median(v):.2f}' for s, v in values.items() if s != 'step')
        print(f'{key}: whole step {np.median(values["step"]):.2f} ms CPU (median of '
              f'{len(values["step"])}); stages (wall) {stages}')
    if args.against:
        ratio = np.array(times['this tree']['step']) / np.array(times[args.against]['step'])
        print(f'this tree / {args.against}: median ratio {np.median(ratio):.3f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
