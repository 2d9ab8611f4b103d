"""``watercraft eval``: score the predictions of ``watercraft detect`` against a dataset.

The dataset's labels.jsonl says what it holds: horizons (position, angle and success
figures), water masks (water-edge RMSE) or obstacle boxes.
"""

import json
import os

from watercraft_msgs_py.cli import CommandError
from watercraft_vision.evaluation import horizon as eval_horizon
from watercraft_vision.evaluation.boxes import evaluate_boxes
from watercraft_vision.evaluation.boxes import format_box_report


def register(subparsers):
    """Add ``eval`` to the ``watercraft`` command."""
    e = subparsers.add_parser(
        'eval', help='score predictions against a labelled dataset',
        description='Horizon error (position, angle, success), water-edge RMSE, or boxes.')
    e.add_argument('dataset', metavar='DATASET', help='dataset folder (labels.jsonl) or file')
    e.add_argument('predictions', metavar='PREDICTIONS', help='output of watercraft detect')
    e.add_argument('--json', metavar='FILE', help='also write the full report as JSON')
    e.add_argument('--half', choices=('a', 'b'),
                   help="only the images of this half of the dataset's halves.json")
    e.set_defaults(handler=run_eval)


def _half_images(labels_path, half):
    """Image paths of one half of the dataset's halves.json (None = all images)."""
    if half is None:
        return None
    path = os.path.join(os.path.dirname(os.path.abspath(labels_path)), 'halves.json')
    try:
        with open(path, encoding='utf-8') as f:
            return list(json.load(f)[half])
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CommandError(f'--half {half}: cannot read {path}: {exc}') from None


def run_eval(args):
    """Handler of ``watercraft eval``."""
    labels_path = eval_horizon.labels_path_of(args.dataset)
    if not os.path.isfile(labels_path):
        raise CommandError(f'{args.dataset}: no labels.jsonl')
    if not os.path.isfile(args.predictions):
        raise CommandError(f'{args.predictions}: no such file')
    try:
        labels = eval_horizon.read_jsonl(labels_path)
        kind = eval_horizon.dataset_kind(labels)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    try:
        if kind == 'boxes':
            report = evaluate_boxes(labels_path, args.predictions,
                                    _half_images(labels_path, args.half))
            text = format_box_report(report)
            matched = report['images'] - report['missing_predictions']
        else:
            report = eval_horizon.evaluate(args.dataset, args.predictions, half=args.half)
            text = eval_horizon.format_report(report)
            matched = report['matched']
    except (ValueError, OSError) as exc:
        raise CommandError(str(exc)) from None
    if matched == 0:
        # scores of a dataset against nothing would read as a real (zero) result
        raise CommandError(f'{args.predictions}: no prediction matches an image of '
                           f'{labels_path} (first label: {labels[0].get("image")!r}); '
                           'were they made from this dataset?')
    print(text)
    if args.json:
        with open(args.json, 'w', encoding='utf-8') as f:
            json.dump(report, f, indent=1, default=float)
    return 0
