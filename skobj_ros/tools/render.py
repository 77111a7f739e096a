"""
``python -m skobj_ros render BAG --out OUT.mp4``: a video of a recording and its labels.

What a recording holds and what the recognizer made of it, for a person to
watch.

One video frame per skeleton message: the skeletons (COCO limbs) and the
object centers (the paper's colour per class) of that frame, drawn on a
dark canvas of the camera image's size scaled to ``--width``; the label and
score of the newest window the recognizer had classified by then, and the
ground-truth label when the bag has one. The labels come from
:func:`skobj_ros.bags.infer.infer_bag`, the same code path as ``infer-bag``
(same parameters, same windows), run once before drawing; ``--no-recognize``
skips it. So a person sees in a minute what a recording and the recognizer
did.
"""

import bisect
from pathlib import Path
import sys

import cv2
import numpy as np

from skobj_ros.bags.bagio import BagError, open_bag
from skobj_ros.layout import COCO17_LIMBS, IKEA_OBJECT_CLASSES, OBJECT_CLASS_COLORS_RGB

#: Codec per container: the ones opencv-python-headless writes here without extra libraries.
FOURCC = {'.mp4': 'mp4v', '.avi': 'MJPG', '.mkv': 'MJPG'}

#: Objects are drawn with a frame when stamped this close to it (seconds).
OBJECT_SLOP_SEC = 0.05

_BG = (32, 32, 32)
_PERSON = ((255, 255, 255), (160, 220, 160), (160, 160, 240), (240, 200, 120))


def class_color_bgr(class_id):
    """Return the paper's colour of an object class as an OpenCV BGR triple."""
    r, g, b = OBJECT_CLASS_COLORS_RGB[int(class_id) % len(OBJECT_CLASS_COLORS_RGB)]
    return int(b), int(g), int(r)


class Canvas:
    """Draws one frame: skeletons, objects, labels, legend, at ``scale`` of the image size."""

    def __init__(self, image_size, width, class_names=IKEA_OBJECT_CLASSES):
        self.scale = width / float(image_size[0])
        # Even sizes: most codecs need them.
        self.size = (int(round(width)) // 2 * 2,
                     max(2, int(round(image_size[1] * self.scale)) // 2 * 2))
        self.class_names = class_names
        self.font = max(0.35, 0.5 * width / 960)
        self.thick = max(1, int(round(width / 640)))

    def _pt(self, xy):
        return np.round(np.asarray(xy, np.float64) * self.scale).astype(np.int32)

    def draw(self, skeletons=None, objects=None, lines=(), progress=None):
        """Return a BGR frame of the given Skeletons / Objects and text lines."""
        w, h = self.size
        img = np.full((h, w, 3), _BG, np.uint8)
        if objects is not None and len(objects.xy):
            pts = self._pt(objects.xy)
            radius = max(3, int(round(10 * self.scale * 2)))
            for (x, y), c, s in zip(pts, objects.class_ids, objects.scores):
                color = class_color_bgr(c)
                cv2.circle(img, (int(x), int(y)), radius, color, -1, cv2.LINE_AA)
                # A confident detection gets a thicker white rim.
                cv2.circle(img, (int(x), int(y)), radius, (255, 255, 255),
                           2 if s >= 0.5 else 1, cv2.LINE_AA)
        if skeletons is not None:
            for m in range(len(skeletons.persons)):
                kp, sc = self._pt(skeletons.keypoints[m]), skeletons.scores[m]
                color = _PERSON[m % len(_PERSON)]
                seen = sc > 0
                segs = [np.stack([kp[a], kp[b]]) for a, b in COCO17_LIMBS
                        if a < len(kp) and b < len(kp) and seen[a] and seen[b]]
                if segs:
                    cv2.polylines(img, segs, False, color, self.thick, cv2.LINE_AA)
                for (x, y) in kp[seen]:
                    cv2.circle(img, (int(x), int(y)), self.thick + 1, color, -1, cv2.LINE_AA)
        y = int(28 * self.font / 0.5)
        for text, color in lines:
            cv2.putText(img, text, (10, y), cv2.FONT_HERSHEY_SIMPLEX, self.font, (0, 0, 0),
                        self.thick + 2, cv2.LINE_AA)
            cv2.putText(img, text, (10, y), cv2.FONT_HERSHEY_SIMPLEX, self.font, color,
                        self.thick, cv2.LINE_AA)
            y += int(26 * self.font / 0.5)
        self._legend(img)
        if progress is not None:
            cv2.rectangle(img, (0, h - 4), (int(progress * w), h), (200, 200, 200), -1)
        return img

    def _legend(self, img):
        w = img.shape[1]
        size = max(8, int(12 * self.font / 0.5))
        y = size + 6
        for c, name in enumerate(self.class_names):
            x = w - int(150 * self.font / 0.5)
            cv2.rectangle(img, (x, y - size), (x + size, y), class_color_bgr(c), -1)
            cv2.putText(img, name, (x + size + 4, y - 1), cv2.FONT_HERSHEY_SIMPLEX,
                        0.8 * self.font, (230, 230, 230), 1, cv2.LINE_AA)
            y += size + 4


def _writer(out, fps, size):
    suffix = Path(out).suffix.lower()
    if suffix not in FOURCC:
        raise ValueError(f'--out {out}: use one of {", ".join(FOURCC)}')
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*FOURCC[suffix]), fps, size)
    if not writer.isOpened():
        raise ValueError(f'cannot write {out} with codec {FOURCC[suffix]} (OpenCV build)')
    return writer


def _fps(stamps):
    """Return the skeleton rate of a recording: the median frame interval's inverse."""
    gaps = np.diff(np.asarray(stamps, np.float64))
    gaps = gaps[gaps > 1e-6]
    return float(np.clip(1.0 / np.median(gaps), 1.0, 120.0)) if gaps.size else 25.0


def render(bag, out, width=960, params=None, roles=None, recognize=True, progress=True):
    """
    Write the video of an open bag; return a summary dict (frames, windows, fps, size).

    ``params`` are recognizer parameters (see infer-bag); with ``recognize``
    the recognizer runs over the bag first through infer-bag's code path.
    """
    from skobj_ros.bags.infer import (build_recognizer, infer_bag, label_at, resolve_params)
    from skobj_ros.cli import progress as bar
    from skobj_ros.clouds import CloudError, objects_from_cloud, skeletons_from_cloud
    params = resolve_params(params or {})
    roles = roles or bag.pick_roles()
    results, timeline = [], []
    if recognize:
        report = infer_bag(bag, build_recognizer(params), roles, wrap=lambda it, n: bar(
            it, total=n, desc='recognize', unit='msg', quiet=not progress))
        results, timeline = report.results, report.ground_truth
    elif roles.ground_truth:
        timeline = [(m.log_ns * 1e-9, str(msg.data)) for m, msg in
                    bag.decoded([roles.ground_truth])]
    image = (params['image_width'], params['image_height'])
    frames, objects = [], []
    for message, msg in bag.decoded([t for t in (roles.skeletons, roles.objects) if t]):
        try:
            if message.topic == roles.skeletons:
                frames.append(skeletons_from_cloud(msg, image_size=image))
            else:
                objects.append(objects_from_cloud(msg, image_size=image))
        except CloudError:
            continue  # rejected as the recognizer rejects it: nothing to draw
    if not frames:
        raise ValueError('the bag has no valid skeleton frames to draw')
    frames.sort(key=lambda f: f.stamp)
    objects.sort(key=lambda o: o.stamp)
    object_stamps = [o.stamp for o in objects]
    result_stamps = [r['stamp'] for r in results]
    fps = _fps([f.stamp for f in frames])
    canvas = Canvas(image, width)
    writer = _writer(out, fps, canvas.size)
    truth = label_at(timeline, [f.stamp for f in frames]) if timeline else [None] * len(frames)
    t0 = frames[0].stamp
    try:
        for i, frame in enumerate(bar(frames, desc='render', unit='frame', quiet=not progress)):
            j = bisect.bisect_right(object_stamps, frame.stamp + OBJECT_SLOP_SEC) - 1
            obj = objects[j] if j >= 0 and abs(objects[j].stamp - frame.stamp) <= \
                OBJECT_SLOP_SEC else None
            k = bisect.bisect_right(result_stamps, frame.stamp + 1e-6) - 1
            lines = [(f't = {frame.stamp - t0:6.2f} s   frame {i + 1}/{len(frames)}',
                      (200, 200, 200))]
            if recognize:
                r = results[k] if k >= 0 else None
                ok = r is not None and truth[i] is not None and r['label'] == truth[i]
                lines.append((f'recognized: {r["label"]} ({r["score"]:.2f})' if r else
                              'recognized: (first window not yet full)',
                              (120, 230, 120) if ok else (120, 200, 255)))
            if truth[i] is not None:
                lines.append((f'ground truth: {truth[i]}', (230, 230, 230)))
            writer.write(canvas.draw(frame, obj, lines, progress=(i + 1) / len(frames)))
    finally:
        writer.release()
    return {'frames': len(frames), 'windows': len(results), 'fps': round(fps, 3),
            'size': canvas.size}


def build_parser():
    """Return the argparse parser of ``python -m skobj_ros render``."""
    from skobj_ros.cli import command_parser
    parser = command_parser(
        'render',
        description='Render a bag to a video: per skeleton frame the skeletons and object '
                    "centers, the current window's recognized label and score (infer-bag's "
                    'code path) and the ground truth when the bag has one.')
    parser.add_argument('bag', help='rosbag2 folder, or an .mcap / .db3 file')
    parser.add_argument('--out', required=True, help='video file: .mp4 (mp4v) or .avi (MJPG)')
    parser.add_argument('--width', type=int, default=960, help='video width in pixels')
    parser.add_argument('--model', help='checkpoint (default: the bundled model)')
    parser.add_argument('--backend', help='inference backend (as the node parameter)')
    parser.add_argument('--skeletons', help='skeleton topic (default: ends in "skeletons")')
    parser.add_argument('--objects', help='object topic (default: ends in "objects")')
    parser.add_argument('--ground-truth', help='label topic (default: ends in "ground_truth")')
    parser.add_argument('-p', dest='params', action='append', default=[], metavar='NAME:=VALUE',
                        help='recognizer parameter (repeatable), as for infer-bag')
    parser.add_argument('--no-recognize', action='store_true',
                        help='draw the recording only (no model needed)')
    parser.add_argument('--quiet', action='store_true', help='no progress bar')
    return parser


def main(argv=None):
    """Run ``python -m skobj_ros render``; exit 2 with one line on a bad bag or setting."""
    args = build_parser().parse_args(argv)
    from skobj_ros.bags.infer import parse_assignments
    if not 16 <= args.width <= 7680:
        print(f'render: --width {args.width}: must be in [16, 7680]', file=sys.stderr)
        return 2
    try:
        overrides = parse_assignments(args.params)
        if args.model:
            overrides['model_path'] = args.model
        if args.backend:
            overrides['backend'] = args.backend
        with open_bag(args.bag) as bag:
            roles = bag.pick_roles(args.skeletons, args.objects, args.ground_truth)
            summary = render(bag, args.out, width=args.width, params=overrides, roles=roles,
                             recognize=not args.no_recognize, progress=not args.quiet)
    except (BagError, ValueError) as exc:
        print(f'render: {exc}', file=sys.stderr)
        return 2
    w, h = summary['size']
    print(f'wrote {args.out}: {summary["frames"]} frames at {summary["fps"]:g} fps, {w}x{h}, '
          f'{summary["windows"]} recognized windows')
    return 0
