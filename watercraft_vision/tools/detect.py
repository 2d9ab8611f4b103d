"""``watercraft detect``: the vision pipeline without ROS middleware, one JSON line per image.

Inputs are image files, folders of images or the camera topic of a bag.  Each line holds
``image, width, height, horizon, water_edge, obstacles [{bbox, bearing_rad, range_m}],
scale, threshold, ms`` (``core.pipeline.analysis_to_record``); ``watercraft eval`` scores
the file against a dataset.
"""

import json
import os
import sys

from watercraft_msgs_py.cli import CommandError

IMAGE_EXTENSIONS = ('.png', '.jpg', '.jpeg', '.bmp', '.tif', '.tiff', '.pgm', '.ppm')
CAMERA_TOPIC_SUFFIX = 'camera/image_raw'
CAMERA_INFO_SUFFIX = 'camera/camera_info'
PROGRESS_MIN_ITEMS = 20
AUTO_INTERVAL_FRAMES = 100     # bag frames between two automatic wavelength choices


def register(subparsers):
    """Add ``detect`` to the ``watercraft`` command."""
    p = subparsers.add_parser(
        'detect', help='run the vision pipeline on images, folders or a bag',
        description='Run PSI, horizon and obstacles on image files, folders of images or '
                    "a bag's camera topic; write one JSON line per image.")
    p.add_argument('paths', nargs='+', metavar='PATH',
                   help='image files, folders of images, or bags (directory or .mcap)')
    p.add_argument('--out', required=True, metavar='FILE',
                   help='predictions file (JSON lines); "-" for standard output')
    p.add_argument('--overlay', metavar='DIR',
                   help='also write a picture per image (horizon, edge, ellipse, boxes)')
    p.add_argument('--topic', default=None,
                   help=f'camera topic in bags (default: the one ending in '
                        f'{CAMERA_TOPIC_SUFFIX})')
    p.add_argument('--wavelength-nm', type=float, default=415.0,
                   help='PSI wavelength (415; 0 = automatic selection)')
    p.add_argument('--horizon-variant', choices=('improved', 'faithful'), default='improved')
    p.add_argument('--blur-sigma', type=float, default=1.0)
    p.add_argument('--candidates', type=int, default=10)
    p.add_argument('--no-obstacles', action='store_true', help='skip the obstacle stage')
    p.add_argument('--water-variant', choices=('improved', 'faithful', 'thesis'),
                   default='improved',
                   help='water edge from the sky/shore/water model (improved, faithful) or '
                   "the thesis's chain (the horizon lowered to obstacle feet)")
    p.add_argument('--obstacles-in-water', action='store_true',
                   help="search obstacles in the water model's mask and its blobs, not "
                   'everything below the horizon (as obstacle_node with use_water_mask)')
    p.add_argument('--camera-height-m', type=float, default=1.0)
    p.add_argument('--horizontal-fov-deg', type=float, default=60.0,
                   help='field of view used without CameraInfo')
    p.add_argument('--no-temporal', action='store_true',
                   help='treat every image alone (no horizon prior from the previous one)')
    p.add_argument('--quiet', action='store_true', help='no progress bar')
    p.set_defaults(handler=run_detect)

# --- inputs -----------------------------------------------------------------------------


def _is_bag(path):
    if os.path.isdir(path):
        return os.path.isfile(os.path.join(path, 'metadata.yaml')) or any(
            name.endswith('.mcap') for name in os.listdir(path))
    return path.endswith('.mcap') or path.endswith('.db3')


def expand_inputs(paths):
    """The work list: ('image', path) and ('bag', path) items in the given order.

    Folders are listed (sorted by name, not recursive) for image files; a folder that is
    a bag is a bag.

    Raises
    ------
    CommandError
        A path that does not exist, or a folder with neither images nor a bag.
    """
    items = []
    for path in paths:
        if not os.path.exists(path):
            raise CommandError(f'{path}: no such file or directory')
        if _is_bag(path):
            items.append(('bag', path))
        elif os.path.isdir(path):
            names = sorted(n for n in os.listdir(path)
                           if n.lower().endswith(IMAGE_EXTENSIONS))
            if not names:
                raise CommandError(f'{path}: a folder with no images and no bag')
            items.extend(('image', os.path.join(path, n)) for n in names)
        else:
            items.append(('image', path))
    return items


def read_image(path):
    """(array, encoding) of an image file: bgr8 for colour, mono8 for grey.

    A colour file whose three channels are equal (a grey camera saved as RGB) is mono8.

    Raises
    ------
    CommandError
        When the file cannot be read as an image.
    """
    import cv2
    import numpy as np

    image = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    if image is None:
        raise CommandError(f'{path}: cannot read as an image')
    if image.dtype != np.uint8:
        image = cv2.convertScaleAbs(image, alpha=255.0 / max(float(image.max()), 1.0))
    if image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, :3]
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 3:
        b, g, r = image[:, :, 0], image[:, :, 1], image[:, :, 2]
        if np.array_equal(b, g) and np.array_equal(g, r):
            return np.ascontiguousarray(b), 'mono8'
        return image, 'bgr8'
    return image, 'mono8'


def bag_frames(path, topic=None):
    """Yield (name, array, encoding, camera) for each camera image of a bag.

    Raises
    ------
    CommandError
        When the bag has no camera topic (or not the one asked for) or cannot be read.
    """
    from watercraft_msgs_py.bag import bag_info
    from watercraft_msgs_py.bag import BagError
    from watercraft_msgs_py.bag import read_messages
    from watercraft_msgs_py.image import image_to_array
    from watercraft_vision.core.camera import CameraModel

    try:
        info = bag_info(path, scan=False)
        topics = {t.name: t.msgtype for t in info.topics}
    except BagError as exc:
        raise CommandError(str(exc)) from None
    if topic is None:
        names = [n for n, t in topics.items()
                 if n.endswith(CAMERA_TOPIC_SUFFIX) and t.endswith('Image')]
        if not names:
            raise CommandError(f'{path}: no {CAMERA_TOPIC_SUFFIX} image topic in the bag '
                               f'(topics: {", ".join(sorted(topics)) or "none"})')
        topic = names[0]
    elif topic not in topics:
        raise CommandError(f'{path}: no topic {topic} in the bag')
    info_topics = [n for n in topics if n.endswith(CAMERA_INFO_SUFFIX)]
    camera = None
    try:
        for name, msgtype, stamp, msg in read_messages(path, [topic] + info_topics[:1],
                                                       deserialize='rosbags'):
            if name != topic:
                try:
                    camera = CameraModel.from_camera_info(msg)
                except ValueError:
                    pass
                continue
            array = image_to_array(msg)
            yield f'{path}#{topic}@{stamp}', array, msg.encoding, camera
    except BagError as exc:
        raise CommandError(str(exc)) from None


# --- detect -----------------------------------------------------------------------------


def run_detect(args):
    """Handler of ``watercraft detect``."""
    import numpy as np

    from watercraft_msgs_py.image import ImageFormatError
    from watercraft_vision.core.pipeline import analysis_to_record
    from watercraft_vision.core.pipeline import Pipeline

    items = expand_inputs(args.paths)
    config = {
        'wavelength_nm': args.wavelength_nm,
        'auto_interval_frames': AUTO_INTERVAL_FRAMES,
        'horizon': {'variant': args.horizon_variant, 'blur_sigma': args.blur_sigma,
                    'candidates': args.candidates, 'temporal': not args.no_temporal},
        'detect_obstacles': not args.no_obstacles,
        'water': {'variant': args.water_variant},
        'obstacles_in_water': args.obstacles_in_water,
        'camera_height_m': args.camera_height_m,
        'horizontal_fov_deg': args.horizontal_fov_deg,
    }
    try:
        pipeline = Pipeline(config)
    except ValueError as exc:
        raise CommandError(str(exc)) from None
    if args.overlay:
        os.makedirs(args.overlay, exist_ok=True)
    n_images = sum(1 for kind, _ in items if kind == 'image')
    show = not args.quiet and (n_images >= PROGRESS_MIN_ITEMS or
                               any(kind == 'bag' for kind, _ in items))
    bar = None
    if show:
        from tqdm import tqdm
        bar = tqdm(total=n_images or None, unit='img', file=sys.stderr,
                   desc='watercraft detect')
    out = sys.stdout if args.out == '-' else open(args.out, 'w', encoding='utf-8')
    written = skipped = horizons = obstacles = 0
    try:
        for kind, path in items:
            if kind == 'image':
                try:
                    frames = [(path,) + read_image(path) + (None,)]
                except CommandError as exc:
                    # one unreadable file in a folder must not lose the rest of the run
                    print(f'watercraft detect: skipping {exc}', file=sys.stderr)
                    skipped += 1
                    if bar is not None:
                        bar.update(1)
                    continue
                # an unrelated picture: with wavelength 0, choose again for it
                pipeline.choose_wavelength_again()
            else:
                pipeline.reset()
                frames = bag_frames(path, args.topic)
            for name, image, encoding, camera in frames:
                try:
                    analysis = pipeline.process(image, encoding, camera)
                except (ValueError, ImageFormatError) as exc:
                    print(f'watercraft detect: skipping {name}: {exc}', file=sys.stderr)
                    skipped += 1
                    continue
                out.write(json.dumps(analysis_to_record(name, analysis)) + '\n')
                written += 1
                horizons += bool(analysis.horizon.found)
                if analysis.obstacles is not None:
                    obstacles += len(analysis.obstacles.obstacles)
                if args.overlay:
                    _write_overlay(args.overlay, name, image, encoding, analysis, written)
                if bar is not None:
                    bar.update(1)
    finally:
        if bar is not None:
            bar.close()
        if out is not sys.stdout:
            out.close()
    if pipeline.wavelengths_chosen:
        values, counts = np.unique(pipeline.wavelengths_chosen, return_counts=True)
        summary = ', '.join(f'{v:.0f} nm x {c}' for v, c in zip(values, counts))
        print(f'watercraft detect: automatic wavelengths: {summary}', file=sys.stderr)
    if written == 0:
        raise CommandError('no image could be processed')
    where = 'standard output' if args.out == '-' else args.out
    found = 'obstacles not sought' if args.no_obstacles else f'{obstacles} obstacles'
    print(f'watercraft detect: {written} images -> {where}'
          f'{f" ({skipped} skipped)" if skipped else ""}; horizon found in {horizons}; '
          f'{found}', file=sys.stderr)
    return 0


def _write_overlay(folder, name, image, encoding, analysis, index):
    import cv2

    from watercraft_msgs_py.image import to_rgb
    from watercraft_vision.drawing.overlay import draw_overlay

    rgb = to_rgb(image, encoding)
    bgr = rgb[:, :, ::-1] if rgb is not None else image
    in_bag = '#' in name
    picture = draw_overlay(bgr, analysis, frame=index - 1 if in_bag else None)
    base = os.path.splitext(os.path.basename(name.split('#')[0]))[0]
    if in_bag:
        base = f'{base}_{index:06d}'
    cv2.imwrite(os.path.join(folder, base + '.png'), picture)
