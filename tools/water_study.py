"""Development study of the water model on ../shared/data, by halves (halves.json).

Run ``./bootstrap run python tools/water_study.py [--data ../shared/data] [--sets ...]
[--variants hough,faithful,improved] [--limit N] [--json FILE] [--set-param key=value]``.

For every water set (intcatch_lake, usvinland_river, oasis_onboard) and each half: the
water-edge RMSE as ``watercraft eval`` computes it (median % of the height), the share of
columns off by more than 2 % of the height, and the mask IoU, for the Canny + Hough line, the
faithful water model and the improved one.  For the infrared set (horizon/infml_hdd_ir) the
water edge of each variant is scored against the labelled sea horizon (the water meets the
sky there) and the horizon detector's success rate is printed per half.

Parameters are chosen on half ``a`` only; ``b`` is reported as it comes.  Images of a half
are processed in order as one sequence (warm start) unless ``--cold``.
"""

import argparse
import json
import math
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
from watercraft_vision.evaluation.baselines import hough_horizon
from watercraft_vision.evaluation.horizon import edge_rmse
from watercraft_vision.evaluation.horizon import evaluate_horizon
from watercraft_vision.evaluation.horizon import OUTLINE_RUN_PX
from watercraft_vision.evaluation.horizon import read_jsonl
from watercraft_vision.evaluation.horizon import read_mask
from watercraft_vision.evaluation.horizon import row_at
from watercraft_vision.evaluation.horizon import water_top_rows

WATER_SETS = ('water/intcatch_lake', 'water/usvinland_river', 'water/oasis_onboard')
IR_SET = 'horizon/infml_hdd_ir'
OFF_SHARE = 0.02


def parse_value(text):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    if text.lower() in ('true', 'false'):
        return text.lower() == 'true'
    if ',' in text or text.endswith(','):
        return tuple(parse_value(t) for t in text.split(',') if t)
    return text


def setting(text):
    """``NAME=VALUE`` of a --set-param option as (name, value) (an argparse ``type``)."""
    name, sep, value = text.partition('=')
    if not sep or not name:
        raise argparse.ArgumentTypeError(f'{text!r} is not NAME=VALUE')
    return name, parse_value(value)


def image_and_grey(path):
    bgr = cv2.imread(path, cv2.IMREAD_COLOR)
    if bgr is None:
        raise ValueError(f'cannot read {path}')
    b, g, r = cv2.split(bgr)
    if np.array_equal(b, g) and np.array_equal(g, r):
        return b, 'mono8', b
    return bgr, 'bgr8', grey_for_vision(bgr, 'bgr8')


def edge_scores(top, predicted_rows, height):
    """RMSE px (as ``watercraft eval``), share of columns off by > 2 % of the height."""
    width = len(top)
    edge = [[c, float(predicted_rows[c])] for c in range(width)]
    rmse = edge_rmse(top, edge, width, height)
    cols = np.flatnonzero(top >= 0)
    off = np.abs(predicted_rows[cols] - top[cols]) > OFF_SHARE * height
    return rmse, float(off.mean()) if cols.size else math.nan


def over_share(top, predicted_rows, height):
    """Share of the columns with water whose edge lies more than 2 % of the height above
    the true one: free water claimed where there is shore or an obstacle."""
    cols = np.flatnonzero(top >= 0)
    if not cols.size:
        return math.nan
    return float(np.mean(top[cols] - predicted_rows[cols] > OFF_SHARE * height))


def iou(mask_true, mask_pred):
    t, p = mask_true > 0, mask_pred > 0
    union = (t | p).sum()
    return float((t & p).sum() / union) if union else math.nan


def line_rows(horizon, width, height):
    if not horizon.found:
        return np.zeros(width)
    return np.clip(horizon.row_at(np.arange(width, dtype=float)), 0, height)


class Runner:
    def __init__(self, variants, overrides, cold, halves=('a', 'b')):
        self.halves = halves
        self.variants = variants
        self.models = {}
        for v in variants:
            if v in ('faithful', 'improved', 'improved_hough'):
                v = v.split('_')[0]
                self.models[v] = WaterModel(WaterParams.preset(v, **overrides.get(v, {})))
        self.horizon = HorizonDetector()
        self.cold = cold

    def reset(self):
        self.horizon.reset()
        for m in self.models.values():
            m.reset()

    def frame(self, path):
        image, encoding, grey = image_and_grey(path)
        if self.cold:
            self.reset()
        horizon = self.horizon.detect(grey)
        h, w = grey.shape
        out = {'_horizon_result': horizon}
        for v in self.variants:
            t0 = time.perf_counter()
            if v == 'hough':
                rows = line_rows(hough_horizon(grey), w, h)
                mask = (np.arange(h)[:, None] >= rows[None, :]).astype(np.uint8)
            elif v == 'improved_hough':
                res = self.models['improved'].segment(image, encoding=encoding, psi=grey,
                                                      horizon=hough_horizon(grey))
                rows, mask = res.edge_rows, res.mask
            elif v == 'horizon':
                rows = line_rows(horizon, w, h)
                mask = (np.arange(h)[:, None] >= rows[None, :]).astype(np.uint8)
            else:
                res = self.models[v].segment(image, encoding=encoding, psi=grey,
                                             horizon=horizon)
                rows, mask = res.edge_rows, res.mask
            out[v] = (rows, mask, (time.perf_counter() - t0) * 1e3)
        return out


def study_water(folder, runner, limit=None):
    labels = {r['image']: r for r in read_jsonl(os.path.join(folder, 'labels.jsonl'))}
    halves = json.load(open(os.path.join(folder, 'halves.json'), encoding='utf-8'))
    report = {}
    for half in runner.halves:
        runner.reset()
        names = halves[half][:limit] if limit else halves[half]
        per = {v: {'rmse_pct': [], 'outline_free_pct': [], 'off': [], 'over': [], 'iou': [],
                   'ms': [], 'images': []}
               for v in runner.variants}
        for name in names:
            label = labels[name]
            width, height = label['width'], label['height']
            mask_true = read_mask(os.path.join(folder, label['mask']), width, height)
            top = water_top_rows(mask_true)
            top_solid = water_top_rows(mask_true, OUTLINE_RUN_PX)
            out = runner.frame(os.path.join(folder, name))
            for v in runner.variants:
                rows, mask, ms = out[v]
                rmse, off = edge_scores(top, rows, height)
                if math.isnan(rmse):
                    continue
                per[v]['rmse_pct'].append(100 * rmse / height)
                per[v]['outline_free_pct'].append(
                    100 * edge_scores(top_solid, rows, height)[0] / height)
                per[v]['over'].append(over_share(top_solid, rows, height))
                per[v]['off'].append(off)
                per[v]['iou'].append(iou(mask_true, mask))
                per[v]['ms'].append(ms)
                per[v]['images'].append(name)
        report[half] = per
    return report


def study_ir(folder, runner, limit=None):
    labels = {r['image']: r for r in read_jsonl(os.path.join(folder, 'labels.jsonl'))}
    halves = json.load(open(os.path.join(folder, 'halves.json'), encoding='utf-8'))
    report = {}
    for half in runner.halves:
        runner.reset()
        names = halves[half][:limit] if limit else halves[half]
        per = {v: {'rmse_pct': [], 'off': [], 'iou': [], 'ms': [], 'images': []}
               for v in runner.variants}
        horizon_labels, horizon_preds = [], []
        for name in names:
            label = labels[name]
            width, height = label['width'], label['height']
            truth = np.array([row_at(label['horizon'], x) for x in range(width)])
            top = np.ceil(truth).astype(int)
            mask_true = (np.arange(height)[:, None] >= top[None, :]).astype(np.uint8)
            out = runner.frame(os.path.join(folder, name))
            hz = out['_horizon_result']
            horizon_labels.append(label)
            horizon_preds.append({'horizon': hz.points.tolist() if hz.found else [],
                                  'width': width, 'height': height})
            for v in runner.variants:
                rows, mask, ms = out[v]
                rmse, off = edge_scores(top, rows, height)
                per[v]['rmse_pct'].append(100 * rmse / height)
                per[v]['off'].append(off)
                per[v]['iou'].append(iou(mask_true, mask))
                per[v]['ms'].append(ms)
                per[v]['images'].append(name)
        hz_report = evaluate_horizon(horizon_labels, horizon_preds)
        per['_horizon'] = {'success': hz_report['success_rate'],
                           'position_pct': hz_report['position_pct']['median'],
                           'angle_deg': hz_report['angle_deg']['median']}
        report[half] = per
    return report


def print_report(name, report, variants):
    print(f'\n{name}')
    print(f'  {"variant":10s} {"half":4s} {"n":>4s} {"edge %":>7s} {"p90 %":>7s} '
          f'{">2% cols":>8s} {"IoU":>6s} {"ms":>6s} {"no-outline %":>12s} {"over":>6s}')
    for v in variants:
        for half in report:
            s = report[half][v]
            if not s['rmse_pct']:
                continue
            print(f'  {v:10s} {half:4s} {len(s["rmse_pct"]):4d} '
                  f'{np.median(s["rmse_pct"]):7.2f} {np.percentile(s["rmse_pct"], 90):7.2f} '
                  f'{100 * np.median(s["off"]):7.1f}% {np.median(s["iou"]):6.3f} '
                  f'{np.median(s["ms"]):6.1f} '
                  f'{np.median(s.get("outline_free_pct") or [math.nan]):12.2f} '
                  f'{100 * np.mean(s.get("over") or [math.nan]):5.1f}%')
    for half in report:
        hz = report[half].get('_horizon')
        if hz:
            print(f'  horizon detector, half {half}: success {100 * hz["success"]:.1f} %, '
                  f'median position {hz["position_pct"]:.3f} % of height, median angle '
                  f'{hz["angle_deg"]:.3f} deg')


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--data', default=None,
                        help='the shared data folder (default: shared_data_dir())')
    parser.add_argument('--sets', default=','.join(WATER_SETS + (IR_SET,)))
    parser.add_argument('--variants', default='hough,faithful,improved')
    parser.add_argument('--limit', type=int, default=None)
    parser.add_argument('--cold', action='store_true', help='no warm start between frames')
    parser.add_argument('--set-param', action='append', default=[], metavar='KEY=VALUE',
                        type=setting,
                        help='override an improved-preset option (repeatable)')
    parser.add_argument('--halves', default='a,b', help='halves to run (a to tune on)')
    parser.add_argument('--json', metavar='FILE')
    parser.add_argument('--worst', type=int, default=0, help='list the N worst images')
    args = parser.parse_args(argv)
    args.data = args.data or str(shared_data_dir() or '../shared/data')
    if not os.path.isdir(args.data):
        print(f'water_study: no data folder {args.data}', file=sys.stderr)
        return 1
    overrides = {'improved': dict(args.set_param)}
    variants = args.variants.split(',')
    runner = Runner(variants, overrides, args.cold, tuple(args.halves.split(',')))
    everything = {}
    for name in args.sets.split(','):
        folder = os.path.join(args.data, name)
        report = (study_ir if name.startswith('horizon/') else study_water)(
            folder, runner, args.limit)
        print_report(name, report, variants)
        if args.worst:
            for half in report:
                s = report[half][variants[-1]]
                order = np.argsort(s['rmse_pct'])[::-1][:args.worst]
                print(f'  worst of {variants[-1]}, half {half}: ' + ', '.join(
                    f'{s["images"][i]} {s["rmse_pct"][i]:.1f}' for i in order))
        everything[name] = report
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as f:
            json.dump({k: {h: {v: (s if v == '_horizon' else
                                   {m: s[m] for m in ('rmse_pct', 'outline_free_pct',
                                                      'off', 'over', 'iou', 'ms', 'images')
                                    if m in s})
                               for v, s in r.items()} for h, r in rep.items()}
                       for k, rep in everything.items()}, f)
    return 0


if __name__ == '__main__':
    sys.exit(main())
