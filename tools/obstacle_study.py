"""The issue note's figures for the obstacle step, on ../shared/data.

Run ``python tools/obstacle_study.py [--limit N] [--json FILE] [--synthetic N]``.
For each image of ``obstacles/shore_livecams``: PSI (``grey_for_vision``), reduced to 1280 px wide,
horizon by ``detect_horizon`` (improved), then the obstacle step in three forms (plain Otsu
at zero scale, the faithful Algorithm 3, the improved variant), scored with the box rules of
`watercraft eval` and with the thesis's figure of merit: false-positive boundary pixels
(mask pixels outside every labelled box) as a share of the image, and how many of them a
variant removes against plain Otsu.  Then the infrared sea (``horizon/infml_hdd_ir``, no
obstacles, ground-truth horizon): frames with an alarm, single frame and 2 of 3 frames.
With ``--synthetic N``: N rendered sequences of seeds the bags were not made from, scored
as the graph tests score a bag (``study_synthetic``).
"""

import argparse
import json
import sys
import time

import cv2
import numpy as np

from watercraft_vision.evaluation.boxes import evaluate_image


def fp_pixel_share(mask, label_boxes, scale=1.0):
    """Share of the image's pixels that are boundary pixels outside every labelled box.

    Parameters
    ----------
    mask : (H, W) array
        Boundary mask (non-zero = edge) at the working resolution.
    label_boxes : list of dict
        The image's labelled boxes (any class), [x, y, w, h] at full resolution.
    scale : float
        Working / full resolution.
    """
    on = np.asarray(mask) > 0
    inside = np.zeros(on.shape, bool)
    for b in label_boxes:
        x, y, w, h = (float(v) * scale for v in b['bbox'])
        inside[int(y):int(np.ceil(y + h)) + 1, int(x):int(np.ceil(x + w)) + 1] = True
    return float((on & ~inside).sum()) / on.size


def _score(totals):
    rec = totals['found'] / totals['targets'] if totals['targets'] else 0.0
    judged = totals['true'] + totals['fp']
    prec = totals['true'] / judged if judged else 0.0
    f1 = 2 * rec * prec / (rec + prec) if rec + prec > 0 else 0.0
    return rec, prec, f1


def study_shore(folder, limit=None, max_width=1280):
    """Box scores and pixel figures of merit per variant (dict of dicts)."""
    from watercraft_vision.core.horizon import detect_horizon
    from watercraft_vision.evaluation.baselines import plain_otsu_obstacles
    from watercraft_vision.core.obstacles import ObstacleDetector
    from watercraft_vision.core.psi import grey_for_vision
    rows = [json.loads(line) for line in open(folder / 'labels.jsonl', encoding='utf-8')
            if line.strip()]
    rows = rows[:limit] if limit else rows
    detectors = {'improved': ObstacleDetector('improved'),
                 'faithful': ObstacleDetector('faithful', max_width=max_width)}
    names = ('plain_otsu', 'faithful', 'improved')
    totals = {n: dict(found=0, targets=0, fp=0, true=0, rose=0, fp_px=[], ms=[])
              for n in names}
    for row in rows:
        bgr = cv2.imread(str(folder / row['image']))
        grey = grey_for_vision(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), 'rgb8')
        f = min(1.0, max_width / grey.shape[1])
        if f < 1.0:
            grey = cv2.resize(grey, None, fx=f, fy=f, interpolation=cv2.INTER_AREA)
        horizon = detect_horizon(grey)
        for name in names:
            t0 = time.perf_counter()
            if name == 'plain_otsu':
                result = plain_otsu_obstacles(grey, horizon)
            else:
                result = detectors[name].detect(grey, horizon)
            t = totals[name]
            t['ms'].append((time.perf_counter() - t0) * 1e3)
            t['rose'] += result.scale is not None
            boxes = [[v / f for v in o.bbox] for o in result.obstacles]
            c = evaluate_image(boxes, row['boxes'])
            t['found'] += c['found']
            t['targets'] += c['targets']
            t['fp'] += c['false_positives']
            t['true'] += c['true_predictions']
            t['fp_px'].append(fp_pixel_share(result.mask, row['boxes'], f))
    n = len(rows)
    out = {}
    plain_px = np.array(totals['plain_otsu']['fp_px'])
    for name in names:
        t = totals[name]
        rec, prec, f1 = _score(t)
        px = np.array(t['fp_px'])
        out[name] = dict(images=n, recall=rec, precision=prec, f1=f1,
                         fp_per_image=t['fp'] / n, rose=t['rose'],
                         fp_pixel_share=float(px.mean()),
                         fp_pixels_removed_vs_plain=float((plain_px - px).mean()),
                         ms_median=float(np.median(t['ms'])))
    return out


def study_infrared(folder, step=1):
    """Frames of the infrared sea (no obstacles) with an alarm, per variant."""
    from watercraft_vision.core.horizon import horizon_from_points
    from watercraft_vision.core.obstacles import ObstacleDetector
    rows = [json.loads(line) for line in open(folder / 'labels.jsonl', encoding='utf-8')
            if line.strip()][::step]
    dets = {'faithful': ObstacleDetector('faithful'), 'improved': ObstacleDetector(),
            'improved_2of3': ObstacleDetector(persistence_k=2, persistence_n=3)}
    alarms = {name: 0 for name in dets}
    rose = {name: 0 for name in dets}
    for row in rows:
        grey = cv2.imread(str(folder / row['image']), cv2.IMREAD_GRAYSCALE)
        h, w = grey.shape
        horizon = horizon_from_points(row['horizon'], w, h)
        for name, det in dets.items():
            r = det.detect(grey, horizon)
            alarms[name] += bool(r.obstacles)
            rose[name] += r.scale is not None
    return {name: dict(frames=len(rows), frames_with_obstacles=alarms[name],
                       trace_rose=rose[name]) for name in dets}


SYNTHETIC_KINDS = (('sea', 'calm', 0.3), ('sea', 'rough', 0.3), ('lake', 'calm', 0.2),
                   ('sea', 'rough', 0.0), ('lake', 'rough', 0.35), ('sea', 'calm', 0.6))


def study_synthetic(first_seed=3000, sequences=18, frames=4, variants=None):
    """Misses and false obstacles on rendered sequences the bags were not made from.

    Sequence j: ``scenes.make_sequence(first_seed + j, frames, 5 fps, 0.5 m/s)`` of water,
    sea state and sun glint ``SYNTHETIC_KINDS[j % 6]`` with ``j % 4`` random obstacles.
    Scored as the graph tests score a bag: each obstacle (visible fraction >= 0.5) must be
    matched by a detection within 2 degrees of bearing, from the second frame on (2 of 3
    frames persistence, as obstacle_node runs); unmatched detections are false.

    ``tiles_only`` is the improved variant without the intensity rules and with the
    persistence of every boundary pixel (the tile sweep as it was before them).

    Returns
    -------
    dict
        Per variant: ``targets``, ``missed``, ``false``, ``frames`` (scored frames).
    """
    from watercraft_vision import scenes
    from watercraft_vision.core.pipeline import Pipeline
    variants = variants or {'improved': {}, 'tiles_only': dict(
        dark_bodies=False, glint_max_share=0.0, persistence_of='mask')}
    sequences_out = []
    for j in range(sequences):
        water, state, glint = SYNTHETIC_KINDS[j % len(SYNTHETIC_KINDS)]
        sequences_out.append(scenes.make_sequence(
            first_seed + j, n_frames=frames, fps=5.0, speed_mps=0.5, water=water,
            sea_state=state, sun_glint=glint, obstacles=j % 4, clouds=0.5))
    out = {}
    for name, params in variants.items():
        tally = dict(targets=0, missed=0, false=0, frames=0)
        for seq in sequences_out:
            pipe = Pipeline({'obstacles': dict(variant='improved', persistence_k=2,
                                               persistence_n=3, **params)})
            for i, scene in enumerate(seq):
                found = pipe.process(scene.image_rgb, 'rgb8', scene.camera).obstacles
                if i == 0:
                    continue
                bearings = [o.bearing_rad for o in found.obstacles]
                used = set()
                for ob in scene.truth['obstacles']:
                    if ob.get('visible_fraction', 1.0) < 0.5:
                        continue
                    tally['targets'] += 1
                    errors = [abs(np.degrees(b - ob['bearing_rad'])) for b in bearings]
                    best = int(np.argmin(errors)) if errors else None
                    if best is not None and errors[best] <= 2.0 and best not in used:
                        used.add(best)
                    else:
                        tally['missed'] += 1
                tally['false'] += len(bearings) - len(used)
                tally['frames'] += 1
        out[name] = tally
    return out


def main(argv=None):
    from watercraft_msgs_py.paths import shared_data_dir
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--limit', type=int, default=None, help='first N shore images only')
    parser.add_argument('--json', default=None, help='also write the figures as JSON')
    parser.add_argument('--synthetic', type=int, default=0, metavar='N',
                        help='also N rendered sequences of unseen seeds (about 2 s each)')
    args = parser.parse_args(argv)
    base = shared_data_dir()
    if base is None or not (base / 'obstacles' / 'shore_livecams').exists():
        print('../shared/data not found', file=sys.stderr)
        return 2
    cv2.setNumThreads(1)
    shore = study_shore(base / 'obstacles' / 'shore_livecams', args.limit)
    print('obstacles/shore_livecams (horizon: detect_horizon, 1280 px wide)')
    print(f'{"variant":12s} {"recall":>7s} {"prec":>7s} {"F1":>6s} {"FP/img":>8s} '
          f'{"rose":>5s} {"FPpx%":>7s} {"removed%":>9s} {"ms":>6s}')
    for name, r in shore.items():
        print(f'{name:12s} {r["recall"]:7.3f} {r["precision"]:7.3f} {r["f1"]:6.3f} '
              f'{r["fp_per_image"]:8.1f} {r["rose"]:5d} {100 * r["fp_pixel_share"]:7.3f} '
              f'{100 * r["fp_pixels_removed_vs_plain"]:9.3f} {r["ms_median"]:6.0f}')
    infrared = study_infrared(base / 'horizon' / 'infml_hdd_ir')
    print('horizon/infml_hdd_ir (no obstacles; ground-truth horizon)')
    for name, r in infrared.items():
        print(f'{name:14s} frames with obstacles {r["frames_with_obstacles"]}/{r["frames"]}'
              f'  trace rose {r["trace_rose"]}/{r["frames"]}')
    figures = {'shore_livecams': shore, 'infml_hdd_ir': infrared}
    if args.synthetic > 0:
        synthetic = study_synthetic(sequences=args.synthetic)
        figures['synthetic'] = synthetic
        print(f'synthetic sequences (seeds 3000..{3000 + args.synthetic - 1}, 2 of 3 frames)')
        for name, r in synthetic.items():
            print(f'{name:14s} missed {r["missed"]}/{r["targets"]}  false {r["false"]} in '
                  f'{r["frames"]} frames')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as handle:
            json.dump(figures, handle, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
