"""`watercraft eval` for box datasets: recall, precision, F1 and false positives per image.

Also recall by the labelled box's height (``SIZE_BINS``: under 16 px, 16 to 64, over 64) and
false positives by where they fall (``where_box_falls``: sky, shore or water, from the
prediction line's own ``horizon`` and ``water_edge``), so that a user sees where it fails.

Pure (json and numpy).  Labels: ``labels.jsonl`` of a box dataset (one object per image with
``image`` and ``boxes`` [{``class``, ``bbox`` [x, y, w, h]}]).  Predictions: the JSONL of
`watercraft detect` (``image`` and ``obstacles`` [{``bbox``}]).

Matching rules:
- a labelled watercraft is *found* when a predicted box has IoU >= 0.15 with it, or the
  predicted box's centre lies inside it grown by 4 px on every side;
- a prediction that matches a labelled person or land vehicle (same rule) and no watercraft
  counts neither way;
- every other prediction that matches no labelled object is a false positive.
Recall = found / labelled watercraft; precision = true predictions / (true + false); a
prediction is true when it matches at least one watercraft.
"""

import json
import os

import numpy as np

IOU_MIN = 0.15
CENTRE_GROW_PX = 4.0
TARGET_CLASSES = ('watercraft',)
NEUTRAL_CLASSES = ('person', 'land_vehicle')
SIZE_BINS = (('under_16px', 0.0, 16.0), ('16_to_64px', 16.0, 64.0),
             ('over_64px', 64.0, float('inf')))
PLACES = ('sky', 'shore', 'water', 'unknown')
PLACE_TOLERANCE_PX = 3.0


class BoxEvalError(ValueError):
    """A labels or predictions file that cannot be evaluated."""


def _read_jsonl(path, what):
    rows = []
    try:
        with open(path, encoding='utf-8') as handle:
            for number, line in enumerate(handle, 1):
                line = line.strip()
                if not line:
                    continue
                try:
                    rows.append(json.loads(line))
                except json.JSONDecodeError as exc:
                    raise BoxEvalError(f'{what} {path}: line {number} is not JSON: {exc}') \
                        from None
    except OSError as exc:
        raise BoxEvalError(f'cannot read {what} {path}: {exc}') from None
    return rows


def _key(image_path):
    """Match images by their path from the dataset's `images/` folder, else the file name."""
    norm = str(image_path).replace('\\', '/')
    at = norm.rfind('images/')
    if at == 0 or (at > 0 and norm[at - 1] == '/'):
        return norm[at:]
    return os.path.basename(norm)


def iou_matrix(a, b):
    """IoU of every box in ``a`` (N, 4) against every box in ``b`` (M, 4), [x, y, w, h]."""
    a = np.asarray(a, dtype=float).reshape(-1, 4)
    b = np.asarray(b, dtype=float).reshape(-1, 4)
    ax0, ay0, ax1, ay1 = a[:, 0:1], a[:, 1:2], a[:, 0:1] + a[:, 2:3], a[:, 1:2] + a[:, 3:4]
    bx0, by0, bx1, by1 = b[:, 0], b[:, 1], b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
    iw = np.clip(np.minimum(ax1, bx1) - np.maximum(ax0, bx0), 0, None)
    ih = np.clip(np.minimum(ay1, by1) - np.maximum(ay0, by0), 0, None)
    inter = iw * ih
    union = a[:, 2:3] * a[:, 3:4] + b[:, 2] * b[:, 3] - inter
    with np.errstate(divide='ignore', invalid='ignore'):
        return np.where(union > 0, inter / union, 0.0)


def match_matrix(pred, truth, iou_min=IOU_MIN, grow_px=CENTRE_GROW_PX):
    """(N, M) bool: prediction i matches labelled box j (IoU rule or centre-inside rule)."""
    pred = np.asarray(pred, dtype=float).reshape(-1, 4)
    truth = np.asarray(truth, dtype=float).reshape(-1, 4)
    if pred.size == 0 or truth.size == 0:
        return np.zeros((len(pred), len(truth)), bool)
    cx = pred[:, 0:1] + pred[:, 2:3] / 2.0
    cy = pred[:, 1:2] + pred[:, 3:4] / 2.0
    inside = ((cx >= truth[:, 0] - grow_px) & (cx <= truth[:, 0] + truth[:, 2] + grow_px)
              & (cy >= truth[:, 1] - grow_px) & (cy <= truth[:, 1] + truth[:, 3] + grow_px))
    return inside | (iou_matrix(pred, truth) >= iou_min)


def size_bin(height):
    """Name of the ``SIZE_BINS`` bin of a box height (px): [0, 16), [16, 64], (64, inf)."""
    if height < 16.0:
        return SIZE_BINS[0][0]
    return SIZE_BINS[1][0] if height <= 64.0 else SIZE_BINS[2][0]


def _row_at(points, x):
    """Row of a polyline [[x, y], ...] at column x (linear, held flat beyond its ends)."""
    pts = [(float(p[0]), float(p[1])) for p in points or []
           if p[0] is not None and p[1] is not None]
    if len(pts) < 2:
        return None
    pts.sort()
    xs, ys = zip(*pts)
    return float(np.interp(x, xs, ys))


def where_box_falls(bbox, horizon=None, water_edge=None, tolerance_px=PLACE_TOLERANCE_PX):
    """'sky', 'shore', 'water' or 'unknown': where a (false) box lies in its image.

    Parameters
    ----------
    bbox : [x, y, w, h]
    horizon : list of [x, y], optional
        The prediction's horizon polyline.
    water_edge : list of [x, y], optional
        The prediction's water edge (top of the free water per column).
    tolerance_px : float

    Returns
    -------
    str
        'sky' when the box's foot lies above the horizon by more than ``tolerance_px``;
        'shore' when it lies above the water edge by more than that (below the horizon,
        not on the free water); 'water' otherwise; 'unknown' without either line.

    Notes
    -----
    The box's foot (bottom row) at its centre column decides: an object stands where its
    foot is.  With a water edge that is only the horizon lowered to the obstacles' own feet,
    no box is ever 'shore'; a water model's edge makes the distinction.
    """
    x, y, w, h = (float(v) for v in bbox)
    cx, foot = x + w / 2.0, y + h
    h_row = _row_at(horizon, cx)
    e_row = _row_at(water_edge, cx)
    if h_row is None and e_row is None:
        return 'unknown'
    if h_row is not None and foot < h_row - tolerance_px:
        return 'sky'
    if e_row is not None and foot < e_row - tolerance_px:
        return 'shore'
    return 'water'


def evaluate_image(pred_boxes, label_boxes):
    """Counts for one image.

    Parameters
    ----------
    pred_boxes : list of [x, y, w, h]
    label_boxes : list of dict with ``class`` and ``bbox``

    Returns
    -------
    dict
        ``targets``, ``found``, ``predictions``, ``true_predictions``, ``false_positives``,
        ``neutral`` (predictions on people/vehicles only), ``found_by_size`` ({bin: [found,
        labelled]} by ``SIZE_BINS``), ``false_boxes`` (the false predictions' boxes).
    """
    targets = [b['bbox'] for b in label_boxes if b.get('class') in TARGET_CLASSES]
    neutral = [b['bbox'] for b in label_boxes if b.get('class') in NEUTRAL_CLASSES]
    match_t = match_matrix(pred_boxes, targets)
    match_n = match_matrix(pred_boxes, neutral)
    on_target = match_t.any(axis=1) if len(targets) else np.zeros(len(pred_boxes), bool)
    on_neutral = match_n.any(axis=1) if len(neutral) else np.zeros(len(pred_boxes), bool)
    found_each = match_t.any(axis=0) if len(pred_boxes) else np.zeros(len(targets), bool)
    found = int(found_each.sum())
    by_size = {name: [0, 0] for name, _, _ in SIZE_BINS}
    for box, hit in zip(targets, found_each):
        by_size[size_bin(float(box[3]))][0] += int(hit)
        by_size[size_bin(float(box[3]))][1] += 1
    false_boxes = [list(b) for b, t, n in zip(pred_boxes, on_target, on_neutral)
                   if not t and not n]
    return {
        'targets': len(targets),
        'found': found,
        'predictions': len(pred_boxes),
        'true_predictions': int(on_target.sum()),
        'neutral': int((~on_target & on_neutral).sum()),
        'false_positives': int((~on_target & ~on_neutral).sum()),
        'found_by_size': by_size,
        'false_boxes': false_boxes,
    }


def evaluate_boxes(labels_path, predictions_path, images=None):
    """Evaluate `watercraft detect` predictions against a box dataset.

    Parameters
    ----------
    labels_path : str or path
        The dataset's ``labels.jsonl`` (or its folder).
    predictions_path : str or path
        JSONL of `watercraft detect`.
    images : collection of str, optional
        Only these labelled images (paths as in labels.jsonl, e.g. one half of
        ``halves.json``); default all.

    Returns
    -------
    dict
        ``images`` (labelled images evaluated), ``missing_predictions`` (labelled images with
        no prediction line: counted with no detection), ``targets``, ``found``,
        ``true_predictions``, ``false_positives``, ``neutral``, ``recall``, ``precision``,
        ``f1``, ``fp_per_image``, ``recall_by_size`` ({bin: {found, labelled, recall}}),
        ``false_by_place`` ({sky, shore, water, unknown: count}), and ``per_image`` (list of
        per-image dicts).

    Raises
    ------
    BoxEvalError
        Unreadable files, or labels without boxes.
    """
    labels_path = str(labels_path)
    if os.path.isdir(labels_path):
        labels_path = os.path.join(labels_path, 'labels.jsonl')
    labels = _read_jsonl(labels_path, 'labels')
    if not labels or not any('boxes' in row for row in labels):
        raise BoxEvalError(f'{labels_path} is not a box dataset (no "boxes" field)')
    if images is not None:
        wanted = {_key(i) for i in images}
        labels = [row for row in labels if _key(row['image']) in wanted]
    predictions, by_name = {}, {}
    for row in _read_jsonl(predictions_path, 'predictions'):
        if 'image' not in row:
            raise BoxEvalError(f'{predictions_path}: a line has no "image" field')
        boxes = [o['bbox'] for o in row.get('obstacles') or [] if 'bbox' in o]
        entry = (boxes, row.get('horizon'), row.get('water_edge'))
        predictions[_key(row['image'])] = entry
        by_name.setdefault(os.path.basename(str(row['image'])), entry)
    totals = dict(targets=0, found=0, predictions=0, true_predictions=0, false_positives=0,
                  neutral=0)
    per_image = []
    missing = 0
    by_size = {name: [0, 0] for name, _, _ in SIZE_BINS}
    by_place = {place: 0 for place in PLACES}
    for row in labels:
        key = _key(row['image'])
        entry = predictions.get(key, by_name.get(os.path.basename(str(row['image']))))
        if entry is None:
            missing += 1
            entry = ([], None, None)
        boxes, horizon, edge = entry
        counts = evaluate_image(boxes, row.get('boxes', []))
        counts['image'] = row['image']
        counts['false_places'] = [where_box_falls(b, horizon, edge)
                                  for b in counts['false_boxes']]
        per_image.append(counts)
        for name in totals:
            totals[name] += counts[name]
        for name, (hit, labelled) in counts['found_by_size'].items():
            by_size[name][0] += hit
            by_size[name][1] += labelled
        for place in counts['false_places']:
            by_place[place] += 1
    n = len(labels)
    recall = totals['found'] / totals['targets'] if totals['targets'] else 0.0
    judged = totals['true_predictions'] + totals['false_positives']
    precision = totals['true_predictions'] / judged if judged else 0.0
    f1 = 2 * recall * precision / (recall + precision) if recall + precision > 0 else 0.0
    recall_by_size = {name: dict(found=hit, labelled=labelled,
                                 recall=hit / labelled if labelled else None)
                      for name, (hit, labelled) in by_size.items()}
    return dict(images=n, missing_predictions=missing, recall=recall, precision=precision,
                f1=f1, fp_per_image=totals['false_positives'] / n if n else 0.0,
                recall_by_size=recall_by_size, false_by_place=by_place,
                per_image=per_image, **totals)


def format_box_report(report):
    """Human-readable summary of ``evaluate_boxes``'s result."""
    lines = [
        f'images: {report["images"]} (without predictions: {report["missing_predictions"]})',
        f'watercraft: {report["targets"]} labelled, {report["found"]} found',
        f'predictions: {report["predictions"]} ({report["true_predictions"]} on watercraft, '
        f'{report["neutral"]} on people/vehicles, {report["false_positives"]} false)',
        f'recall {report["recall"]:.3f}  precision {report["precision"]:.3f}  '
        f'F1 {report["f1"]:.3f}  false positives/image {report["fp_per_image"]:.2f}',
    ]
    if 'recall_by_size' in report:
        parts = []
        for name, r in report['recall_by_size'].items():
            rec = '-' if r['recall'] is None else f'{r["recall"]:.3f}'
            parts.append(f'{name} {rec} ({r["found"]}/{r["labelled"]})')
        lines.append('recall by box height: ' + ', '.join(parts))
    if 'false_by_place' in report:
        lines.append('false positives by place: ' + ', '.join(
            f'{place} {count}' for place, count in report['false_by_place'].items()
            if count or place != 'unknown'))
    return '\n'.join(lines)
