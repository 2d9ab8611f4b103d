"""Figures of the obstacle step on ../shared/data, by halves, against the baselines.

Run ``python tools/obstacle_study.py [--sets udlm_sea shore_livecams] [--water] [--json FILE]
[--synthetic N]``.  For both halves of each box set under ``obstacles/`` (``study_boxes``):
the pipeline of ``watercraft detect`` (PSI, horizon), then plain Otsu at zero scale, the
faithful Algorithm 3, the improved variant below the horizon only and the improved variant,
scored with the rules of `watercraft eval`.  Then the infrared sea (``horizon/infml_hdd_ir``,
no obstacles, ground-truth horizon): frames with an alarm, single frame and 2 of 3 frames.
With ``--synthetic N``: N rendered sequences of seeds the bags were not made from, scored
as the graph tests score a bag, with the recall within 30 m (``study_synthetic``).
"""

import argparse
import json
import sys
import time

import cv2
import numpy as np

from watercraft_vision.evaluation.boxes import evaluate_image


def _score(totals):
    rec = totals['found'] / totals['targets'] if totals['targets'] else 0.0
    judged = totals['true'] + totals['fp']
    prec = totals['true'] / judged if judged else 0.0
    f1 = 2 * rec * prec / (rec + prec) if rec + prec > 0 else 0.0
    return rec, prec, f1


def study_boxes(folder, half=None, use_water=False):
    """Box scores per variant on one half of a box set (dict of dicts).

    Every image goes through the pipeline of ``watercraft detect`` (PSI at 415 nm, the
    improved horizon with its temporal prior, images in name order, the water model when
    ``use_water``); then the obstacle step in four forms on the same grey image and horizon:
    plain Otsu at zero scale, the faithful Algorithm 3, the improved variant searching below
    the horizon only, and the improved variant (also along the horizon; with the water mask
    and blobs when ``use_water``).  Scored with the rules of `watercraft eval`.
    """
    from watercraft_vision.core.obstacles import ObstacleDetector
    from watercraft_vision.core.pipeline import obstacle_water_inputs
    from watercraft_vision.core.pipeline import Pipeline
    from watercraft_vision.evaluation.baselines import plain_otsu_obstacles
    rows = [json.loads(line) for line in open(folder / 'labels.jsonl', encoding='utf-8')
            if line.strip()]
    if half:
        wanted = set(json.load(open(folder / 'halves.json', encoding='utf-8'))[half])
        rows = [r for r in rows if r['image'] in wanted]
    rows.sort(key=lambda r: r['image'])
    pipe = Pipeline({'detect_obstacles': False,
                     'water': {'variant': 'improved' if use_water else 'thesis'}})
    detectors = {'faithful': ObstacleDetector('faithful', max_width=1280),
                 'below_horizon': ObstacleDetector(horizon_objects=False),
                 'improved': ObstacleDetector()}
    names = ('plain_otsu', 'faithful', 'below_horizon', 'improved')
    totals = {n: dict(found=0, targets=0, fp=0, true=0, ms=[]) for n in names}
    for row in rows:
        bgr = cv2.imread(str(folder / row['image']))
        analysis = pipe.process(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), 'rgb8')
        grey, horizon = analysis.grey, analysis.horizon
        for name in names:
            t0 = time.perf_counter()
            if name == 'plain_otsu':
                result = plain_otsu_obstacles(grey, horizon)
            elif name == 'improved':
                result = detectors[name].detect(grey, horizon,
                                                **obstacle_water_inputs(analysis.water))
            else:
                result = detectors[name].detect(grey, horizon)
            t = totals[name]
            t['ms'].append((time.perf_counter() - t0) * 1e3)
            c = evaluate_image([list(o.bbox) for o in result.obstacles], row['boxes'])
            t['found'] += c['found']
            t['targets'] += c['targets']
            t['fp'] += c['false_positives']
            t['true'] += c['true_predictions']
    n = max(len(rows), 1)
    out = {}
    for name in names:
        t = totals[name]
        rec, prec, f1 = _score(t)
        out[name] = dict(images=len(rows), recall=rec, precision=prec, f1=f1,
                         fp_per_image=t['fp'] / n, ms_median=float(np.median(t['ms'])))
    return out


def save_pictures(folder, out_dir, prefix, count=2, width=400):
    """Small PNGs of the improved step's hits and misses on a box set (half b).

    Drawn on the PSI: labelled watercraft found (green), missed (red), detections on a
    watercraft (cyan), false detections (magenta), the horizon (yellow dots).  The first
    ``count`` images where at least half the watercraft are found and nothing is false
    ('hit') and the first ``count`` others ('miss').
    """
    from watercraft_vision.core.obstacles import ObstacleDetector
    from watercraft_vision.core.pipeline import Pipeline
    from watercraft_vision.evaluation.boxes import match_matrix
    rows = [json.loads(line) for line in open(folder / 'labels.jsonl', encoding='utf-8')
            if line.strip()]
    wanted = set(json.load(open(folder / 'halves.json', encoding='utf-8'))['b'])
    rows = sorted((r for r in rows if r['image'] in wanted), key=lambda r: r['image'])
    pipe = Pipeline({'detect_obstacles': False, 'water': {'variant': 'thesis'}})
    det = ObstacleDetector()
    out_dir.mkdir(parents=True, exist_ok=True)
    kinds = {'hit': 0, 'miss': 0}
    written = []
    for row in rows:
        bgr = cv2.imread(str(folder / row['image']))
        a = pipe.process(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), 'rgb8')
        pred = [list(o.bbox) for o in det.detect(a.grey, a.horizon).obstacles]
        truth = [b['bbox'] for b in row['boxes'] if b['class'] == 'watercraft']
        m = match_matrix(pred, truth)
        on = m.any(axis=1) if truth else np.zeros(len(pred), bool)
        found = m.any(axis=0) if pred else np.zeros(len(truth), bool)
        if not truth:
            continue
        kind = 'hit' if found.mean() >= 0.5 and on.all() else 'miss'
        if kinds[kind] >= count:
            continue
        kinds[kind] += 1
        img = cv2.cvtColor(a.grey, cv2.COLOR_GRAY2BGR)
        t = max(int(round(img.shape[1] / width)), 1)
        if a.horizon.found:
            for x in range(0, img.shape[1], 8 * t):
                cv2.circle(img, (x, int(a.horizon.row_at(np.array([float(x)]))[0])), t,
                           (0, 220, 255), -1)
        for boxes, flags, colours in ((truth, found, ((0, 0, 255), (0, 200, 0))),
                                      (pred, on, ((255, 0, 255), (255, 200, 0)))):
            for b, flag in zip(boxes, flags):
                x, y, w, h = (int(round(v)) for v in b)
                cv2.rectangle(img, (x, y), (x + w, y + h), colours[int(bool(flag))], 2 * t)
        small = cv2.resize(img, (width, int(round(width * img.shape[0] / img.shape[1]))),
                           interpolation=cv2.INTER_AREA)
        path = out_dir / f'{prefix}_{kind}_{kinds[kind]}.png'
        cv2.imwrite(str(path), small, [cv2.IMWRITE_PNG_COMPRESSION, 9])
        written.append(path)
        if all(v >= count for v in kinds.values()):
            break
    return written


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


def study_synthetic(first_seed=3000, sequences=18, frames=4, variants=None,
                    danger_range_m=30.0):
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
        Per variant: ``targets``, ``missed``, ``false``, ``frames`` (scored frames), and
        ``danger_targets``, ``danger_missed``: those within ``danger_range_m`` (exact
        ranges of the rendered world).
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
        tally = dict(targets=0, missed=0, false=0, frames=0, danger_targets=0,
                     danger_missed=0)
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
                    danger = ob['range_m'] <= danger_range_m
                    tally['danger_targets'] += danger
                    errors = [abs(np.degrees(b - ob['bearing_rad'])) for b in bearings]
                    best = int(np.argmin(errors)) if errors else None
                    if best is not None and errors[best] <= 2.0 and best not in used:
                        used.add(best)
                    else:
                        tally['missed'] += 1
                        tally['danger_missed'] += danger
                tally['false'] += len(bearings) - len(used)
                tally['frames'] += 1
        out[name] = tally
    return out


def main(argv=None):
    from watercraft_msgs_py.paths import shared_data_dir
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--sets', nargs='*', default=['udlm_sea', 'shore_livecams'],
                        help='box sets under obstacles/ (both halves of each)')
    parser.add_argument('--water', action='store_true',
                        help='run the water model and give its mask and blobs to the '
                             'improved obstacle step')
    parser.add_argument('--json', default=None, help='also write the figures as JSON')
    parser.add_argument('--synthetic', type=int, default=0, metavar='N',
                        help='also N rendered sequences of unseen seeds (about 2 s each)')
    parser.add_argument('--pictures', default=None, metavar='DIR',
                        help='only write pictures of hits and misses (half b) to DIR')
    args = parser.parse_args(argv)
    base = shared_data_dir()
    if base is None or not (base / 'obstacles').exists():
        print('../shared/data not found', file=sys.stderr)
        return 2
    cv2.setNumThreads(1)
    if args.pictures:
        from pathlib import Path
        for name in args.sets:
            for path in save_pictures(base / 'obstacles' / name, Path(args.pictures), name):
                print(path)
        return 0
    figures = {}
    print(f'{"set":16s} {"half":4s} {"variant":14s} {"recall":>7s} {"prec":>7s} {"F1":>6s} '
          f'{"FP/img":>7s} {"ms":>6s}')
    for name in args.sets:
        folder = base / 'obstacles' / name
        for half in ('a', 'b'):
            result = study_boxes(folder, half, args.water)
            figures[f'{name}/{half}'] = result
            for variant, r in result.items():
                print(f'{name:16s} {half:4s} {variant:14s} {r["recall"]:7.3f} '
                      f'{r["precision"]:7.3f} {r["f1"]:6.3f} {r["fp_per_image"]:7.2f} '
                      f'{r["ms_median"]:6.0f}', flush=True)
    infrared = study_infrared(base / 'horizon' / 'infml_hdd_ir')
    print('horizon/infml_hdd_ir (no obstacles; ground-truth horizon)')
    for name, r in infrared.items():
        print(f'{name:14s} frames with obstacles {r["frames_with_obstacles"]}/{r["frames"]}'
              f'  trace rose {r["trace_rose"]}/{r["frames"]}')
    figures['infml_hdd_ir'] = infrared
    if args.synthetic > 0:
        synthetic = study_synthetic(sequences=args.synthetic)
        figures['synthetic'] = synthetic
        print(f'synthetic sequences (seeds 3000..{3000 + args.synthetic - 1}, 2 of 3 frames)')
        for name, r in synthetic.items():
            print(f'{name:14s} missed {r["missed"]}/{r["targets"]}  false {r["false"]} in '
                  f'{r["frames"]} frames; within 30 m missed '
                  f'{r["danger_missed"]}/{r["danger_targets"]}')
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as handle:
            json.dump(figures, handle, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
