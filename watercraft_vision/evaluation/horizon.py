"""Horizon and water-edge metrics for the labels.jsonl datasets (``watercraft eval``).

Datasets: a folder with ``labels.jsonl``, one object per image:
``{"image": ..., "width": ..., "height": ..., "horizon": [[x, y], ...]}`` (horizon
datasets) or ``{"image": ..., "mask": ..., ...}`` (water masks, 1 = water).  Predictions
are the JSON lines of ``watercraft detect``.

Metrics
-------
Horizon: the position error at the centre column (px and % of the image height), the
angle error in degrees (between the least-squares lines through the labelled and the
predicted points), median / mean / p90 over the images with a detection, the detection
rate, and the success rate (detected, position <= 1 % of the height and angle <= 1 degree)
over all labelled images.

Water edge: per image, the RMSE between the predicted water edge (interpolated to every
column) and the top-most water row of each column of the mask (columns without water are
left out), in px and % of the height.  A missing prediction, or one without a water edge,
counts as an edge at row 0 (the whole column claimed free): the worst honest guess.
Also, per image (median / mean / p90 over images):

- the share of columns whose edge is off by more than 2 % of the height;
- the RMSE over the contact columns only, where the water meets an obstacle or the shore
  rather than the sky (``sky_columns``: the labelled edge has a smooth band above it that
  is brighter than the water below; judged on the dataset's image);
- the mask IoU of the free water the edge claims (every row below it) against the
  labelled water;
- the RMSE against the labels with runs of water thinner than ``OUTLINE_RUN_PX`` ignored
  (some annotations trace obstacles with a 1 px line of water above them, which makes the
  top-most water row jump to the obstacle's top).

Pure: json, numpy and OpenCV (to read masks).
"""

import json
import math
import os

import numpy as np

SUCCESS_POSITION_FRACTION = 0.01
SUCCESS_ANGLE_DEG = 1.0
OFF_FRACTION = 0.02          # a column's edge is off when further than this share of height
OUTLINE_RUN_PX = 3           # thinner vertical water runs are annotation outlines
SKY_BAND_FRACTION = 0.02     # band above the labelled edge judged for sky, share of height
SKY_TEXTURE = 8.0            # grey-level standard deviation of a smooth (sky) band


def read_jsonl(path):
    """The objects of a JSON-lines file (blank lines skipped).

    Raises
    ------
    ValueError
        On a line that is not JSON (the message names the file and line).
    """
    out = []
    with open(path, encoding='utf-8') as f:
        for number, line in enumerate(f, 1):
            line = line.strip()
            if not line:
                continue
            try:
                out.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise ValueError(f'{path}:{number}: not a JSON line ({exc.msg})') from None
    return out


def labels_path_of(dataset):
    """``dataset/labels.jsonl`` for a folder, or the file itself."""
    return os.path.join(dataset, 'labels.jsonl') if os.path.isdir(dataset) else dataset


def dataset_kind(labels):
    """``'horizon'``, ``'water'`` or ``'boxes'`` from the first label carrying one of them."""
    for label in labels:
        if 'horizon' in label:
            return 'horizon'
        if 'mask' in label:
            return 'water'
        if 'boxes' in label:
            return 'boxes'
    raise ValueError('labels carry neither horizon, mask nor boxes')


def _norm(path):
    return os.path.normpath(path).replace('\\', '/')


def match_predictions(labels, predictions, dataset_dir):
    """Map each label index to its prediction (or None).

    A prediction matches a label when its ``image`` is the label's path (relative to the
    dataset folder, or absolute), or else ends with the label's relative path, or else has
    the same file name (for bags and copied folders).
    """
    by_abs, by_name = {}, {}
    preds = []
    for p in predictions:
        image = str(p.get('image', ''))
        preds.append(image)
        by_abs[_norm(os.path.abspath(image))] = p
        by_name.setdefault(os.path.basename(image), []).append(p)
    out = []
    for label in labels:
        rel = _norm(label['image'])
        full = _norm(os.path.abspath(os.path.join(dataset_dir, label['image'])))
        pred = by_abs.get(full)
        if pred is None:
            for p in predictions:
                if _norm(str(p.get('image', ''))).endswith('/' + rel) or \
                        _norm(str(p.get('image', ''))) == rel:
                    pred = p
                    break
        if pred is None:
            candidates = by_name.get(os.path.basename(rel), [])
            pred = candidates[0] if len(candidates) == 1 else None
        out.append(pred)
    return out


def line_fit(points):
    """(intercept, slope) of the least-squares line row = intercept + slope column."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    if len(pts) < 2 or np.ptp(pts[:, 0]) == 0:
        return (float(pts[0, 1]) if len(pts) else math.nan), 0.0
    slope, intercept = np.polyfit(pts[:, 0], pts[:, 1], 1)
    return float(intercept), float(slope)


def row_at(points, x):
    """Row of a polyline (points left to right) at column x, linear inside, line outside."""
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    pts = pts[np.argsort(pts[:, 0], kind='stable')]
    if pts[0, 0] <= x <= pts[-1, 0]:
        return float(np.interp(x, pts[:, 0], pts[:, 1]))
    intercept, slope = line_fit(pts)
    return intercept + slope * x


def horizon_errors(label, pred):
    """(position error px, angle error deg) of one prediction, or None when not detected."""
    if pred is None or not pred.get('horizon'):
        return None
    width, height = label['width'], label['height']
    scale_x = width / float(pred.get('width') or width)
    scale_y = height / float(pred.get('height') or height)
    predicted = np.asarray(pred['horizon'], dtype=float).reshape(-1, 2) * [scale_x, scale_y]
    xc = (width - 1) / 2.0
    position = abs(row_at(predicted, xc) - row_at(label['horizon'], xc))
    angle_true = math.degrees(math.atan(line_fit(label['horizon'])[1]))
    angle_pred = math.degrees(math.atan(line_fit(predicted)[1]))
    return position, abs(angle_pred - angle_true)


def summary(values):
    """Median, mean and 90th percentile of a list (NaN when empty)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return {'median': math.nan, 'mean': math.nan, 'p90': math.nan}
    return {'median': float(np.median(v)), 'mean': float(np.mean(v)),
            'p90': float(np.percentile(v, 90))}


def evaluate_horizon(labels, predictions):
    """Horizon metrics of matched (label, prediction) pairs (see the module docstring).

    Parameters
    ----------
    labels : list of dict
        Horizon labels.
    predictions : list of dict or None
        The matched prediction of each label (``match_predictions``).

    Returns
    -------
    dict
        ``images``, ``detected``, ``detection_rate``, ``success_rate`` (fractions),
        ``position_px``, ``position_pct`` and ``angle_deg`` (each median / mean / p90 over
        detections), and ``per_image`` (image, position_px, position_pct, angle_deg,
        success).
    """
    per_image, pos_px, pos_pct, ang = [], [], [], []
    successes = 0
    for label, pred in zip(labels, predictions):
        errors = horizon_errors(label, pred)
        if errors is None:
            per_image.append({'image': label['image'], 'detected': False, 'success': False})
            continue
        p_px, a_deg = errors
        p_pct = 100.0 * p_px / label['height']
        ok = p_px <= SUCCESS_POSITION_FRACTION * label['height'] and a_deg <= SUCCESS_ANGLE_DEG
        successes += ok
        pos_px.append(p_px)
        pos_pct.append(p_pct)
        ang.append(a_deg)
        per_image.append({'image': label['image'], 'detected': True, 'position_px': p_px,
                          'position_pct': p_pct, 'angle_deg': a_deg, 'success': bool(ok)})
    n = len(labels)
    return {'kind': 'horizon', 'images': n, 'detected': len(pos_px),
            'detection_rate': len(pos_px) / n if n else math.nan,
            'success_rate': successes / n if n else math.nan,
            'position_px': summary(pos_px), 'position_pct': summary(pos_pct),
            'angle_deg': summary(ang), 'per_image': per_image}


def water_top_rows(mask, min_run_px=1):
    """Top-most water row of each column of a mask (1 = water); -1 where a column has none.

    With ``min_run_px`` > 1, vertical runs of water thinner than that are ignored first.
    """
    water = np.asarray(mask) > 0
    if min_run_px > 1:
        import cv2

        kernel = np.ones((int(min_run_px), 1), np.uint8)
        water = cv2.morphologyEx(water.astype(np.uint8), cv2.MORPH_OPEN, kernel) > 0
    has = water.any(axis=0)
    top = np.argmax(water, axis=0)
    return np.where(has, top, -1)


def read_mask(path, width, height):
    """Read a water mask PNG, resized to (width, height) with nearest neighbour if needed."""
    import cv2

    mask = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if mask is None:
        raise ValueError(f'cannot read mask {path}')
    if mask.ndim == 3:
        mask = mask[:, :, 0]
    if mask.shape != (height, width):
        mask = cv2.resize(mask, (width, height), interpolation=cv2.INTER_NEAREST)
    return mask


def edge_rmse(top_rows, edge, width, height, pred_width=None, pred_height=None):
    """RMSE in px between a predicted water edge [[x, row], ...] and the mask's top rows.

    The prediction is scaled to the label's size when it was made at another size, then
    linearly interpolated to every column (held constant beyond its first and last
    samples).  Returns NaN when the mask has no water at all.
    """
    cols = np.flatnonzero(top_rows >= 0)
    if cols.size == 0:
        return math.nan
    predicted = predicted_rows(edge, cols, width, height, pred_width, pred_height)
    return float(np.sqrt(np.mean((predicted - top_rows[cols]) ** 2)))


def predicted_rows(edge, cols, width, height, pred_width=None, pred_height=None):
    """Rows of a predicted edge [[x, row], ...] at columns ``cols`` of the label's size.

    Scaled from the prediction's size, interpolated linearly (constant beyond the ends);
    row 0 everywhere when there is no edge.
    """
    cols = np.asarray(cols, dtype=float)
    if not edge:
        return np.zeros(cols.size)
    pts = np.asarray(edge, dtype=float).reshape(-1, 2)
    pts = pts[np.argsort(pts[:, 0], kind='stable')]
    sx = width / float(pred_width or width)
    sy = height / float(pred_height or height)
    return np.interp(cols, pts[:, 0] * sx, pts[:, 1] * sy)


def sky_columns(grey, top_rows, band_fraction=SKY_BAND_FRACTION, texture=SKY_TEXTURE):
    """Columns where the labelled water edge meets the sky (True) rather than a shore or an
    obstacle.

    The band of ``band_fraction`` of the height just above the edge (at least 3 px),
    averaged over 9 columns, is sky when it is smooth (standard deviation below
    ``texture`` grey levels) and at least as bright as the same band just below the edge.

    Parameters
    ----------
    grey : (H, W) uint8 ndarray
        The dataset's image in grey.
    top_rows : (W,) int ndarray
        ``water_top_rows`` of the label (-1 where a column has no water: False).
    """
    import cv2

    grey = np.asarray(grey, dtype=np.float32)
    height, width = grey.shape
    band = max(3, int(round(band_fraction * height)))
    mean = cv2.blur(grey, (9, band), borderType=cv2.BORDER_REPLICATE)
    sq = cv2.blur(grey * grey, (9, band), borderType=cv2.BORDER_REPLICATE)
    std = np.sqrt(np.maximum(sq - mean * mean, 0.0))
    cols = np.arange(width)
    above = np.clip(top_rows - band // 2 - 1, 0, height - 1)
    below = np.clip(top_rows + band // 2 + 1, 0, height - 1)
    sky = (std[above, cols] < texture) & (mean[above, cols] >= mean[below, cols])
    return sky & (top_rows > band)


def edge_iou(mask, edge, width, height, pred_width=None, pred_height=None):
    """IoU of the free water a predicted edge claims (rows below it) and the labelled water."""
    rows = predicted_rows(edge, np.arange(width), width, height, pred_width, pred_height)
    claimed = np.arange(height)[:, None] >= np.ceil(rows - 1e-6)[None, :]
    water = np.asarray(mask) > 0
    union = (claimed | water).sum()
    return float((claimed & water).sum() / union) if union else math.nan


def _read_grey(path):
    import cv2

    return cv2.imread(path, cv2.IMREAD_GRAYSCALE)


def evaluate_water(labels, predictions, dataset_dir):
    """Water-edge figures per image (see the module docstring).

    Returns
    -------
    dict
        ``images``, ``predicted`` (with a water edge); median / mean / p90 over images whose
        mask has water of ``rmse_px``, ``rmse_pct``, ``off_share`` (share of columns off by
        more than 2 % of the height), ``contact_rmse_pct`` (contact columns only, over
        images that have some), ``iou``, ``outline_free_rmse_pct``; ``per_image``.
    """
    per_image = []
    figures = {k: [] for k in ('rmse_px', 'rmse_pct', 'off_share', 'contact_rmse_pct', 'iou',
                               'outline_free_rmse_pct')}
    predicted = 0
    for label, pred in zip(labels, predictions):
        width, height = label['width'], label['height']
        mask = read_mask(os.path.join(dataset_dir, label['mask']), width, height)
        top = water_top_rows(mask)
        edge = pred.get('water_edge') if pred else None
        size = (pred and pred.get('width'), pred and pred.get('height'))
        predicted += bool(edge)
        rmse = edge_rmse(top, edge, width, height, *size)
        if math.isnan(rmse):
            per_image.append({'image': label['image'], 'rmse_px': None})
            continue
        cols = np.flatnonzero(top >= 0)
        errors = np.abs(predicted_rows(edge, cols, width, height, *size) - top[cols])
        row = {'image': label['image'], 'rmse_px': rmse, 'rmse_pct': 100.0 * rmse / height,
               'off_share': float(np.mean(errors > OFF_FRACTION * height)),
               'iou': edge_iou(mask, edge, width, height, *size),
               'outline_free_rmse_pct': 100.0 * edge_rmse(
                   water_top_rows(mask, OUTLINE_RUN_PX), edge, width, height, *size) / height}
        grey = _read_grey(os.path.join(dataset_dir, label['image']))
        if grey is not None and grey.shape == (height, width):
            contact = ~sky_columns(grey, top)[cols]
            row['contact_share'] = float(contact.mean())
            if contact.any():
                row['contact_rmse_pct'] = 100.0 * float(
                    np.sqrt(np.mean(errors[contact] ** 2))) / height
        for key in figures:
            if row.get(key) is not None and not math.isnan(row[key]):
                figures[key].append(row[key])
        per_image.append(row)
    report = {'kind': 'water', 'images': len(labels), 'predicted': predicted,
              'per_image': per_image}
    report.update({key: summary(values) for key, values in figures.items()})
    return report


def labels_of_half(labels, dataset_dir, half):
    """The labels of one half (``a`` or ``b``) of the dataset's ``halves.json``.

    Raises
    ------
    ValueError
        When the dataset has no halves.json or it lacks that half.
    """
    path = os.path.join(dataset_dir, 'halves.json')
    if not os.path.isfile(path):
        raise ValueError(f'{dataset_dir}: no halves.json')
    with open(path, encoding='utf-8') as f:
        halves = json.load(f)
    if half not in halves:
        raise ValueError(f'{path}: no half {half!r}')
    keep = {_norm(name) for name in halves[half]}
    return [label for label in labels if _norm(label['image']) in keep]


def evaluate(dataset, predictions_path, half=None):
    """Evaluate the predictions of ``watercraft detect`` against a horizon or water dataset.

    Parameters
    ----------
    dataset : str
        Dataset folder (with ``labels.jsonl``) or the labels file itself.
    predictions_path : str
        JSON lines of ``watercraft detect``.
    half : {'a', 'b'}, optional
        Only the images of that half of the dataset's ``halves.json``.

    Returns
    -------
    dict
        ``evaluate_horizon`` or ``evaluate_water`` output, with ``dataset``.

    Raises
    ------
    ValueError
        For a box dataset (see ``watercraft_vision.evaluation.boxes``) or unreadable files.
    """
    labels_path = labels_path_of(dataset)
    dataset_dir = os.path.dirname(os.path.abspath(labels_path))
    labels = read_jsonl(labels_path)
    kind = dataset_kind(labels)
    if half is not None:
        labels = labels_of_half(labels, dataset_dir, half)
    predictions = read_jsonl(predictions_path)
    matched = match_predictions(labels, predictions, dataset_dir)
    if kind == 'horizon':
        report = evaluate_horizon(labels, matched)
    elif kind == 'water':
        report = evaluate_water(labels, matched, dataset_dir)
    else:
        raise ValueError('a box dataset: use watercraft_vision.evaluation.boxes')
    report['dataset'] = dataset if half is None else f'{dataset} (half {half})'
    report['matched'] = sum(p is not None for p in matched)
    return report


def _fmt(stats, unit, digits=2):
    return (f'median {stats["median"]:.{digits}f}{unit}, mean {stats["mean"]:.{digits}f}'
            f'{unit}, p90 {stats["p90"]:.{digits}f}{unit}')


def format_report(report):
    """Human-readable lines of an ``evaluate`` report."""
    lines = [f'dataset: {report.get("dataset", "?")}  ({report["images"]} images, '
             f'{report.get("matched", report["images"])} with a prediction)']
    if report['kind'] == 'horizon':
        lines += [
            f'detection rate: {100 * report["detection_rate"]:.1f} %   '
            f'success rate (<= 1 % of height and <= 1 deg): '
            f'{100 * report["success_rate"]:.1f} %',
            f'position error at the centre column: {_fmt(report["position_px"], " px")}',
            f'                               as % of height: '
            f'{_fmt(report["position_pct"], " %")}',
            f'angle error: {_fmt(report["angle_deg"], " deg")}',
        ]
    else:
        lines += [
            f'water edge predicted in {report["predicted"]} images',
            f'water-edge RMSE: {_fmt(report["rmse_px"], " px", 1)}',
            f'          as % of height: {_fmt(report["rmse_pct"], " %")}',
            f'  where water meets obstacles or shore: '
            f'{_fmt(report["contact_rmse_pct"], " %")}',
            f'  labels without 1-2 px outline runs: '
            f'{_fmt(report["outline_free_rmse_pct"], " %")}',
            f'columns off by > 2 % of height: '
            f'{_fmt({k: 100 * v for k, v in report["off_share"].items()}, " %", 1)}',
            f'mask IoU (water below the edge): {_fmt(report["iou"], "", 3)}',
        ]
    return '\n'.join(lines)
