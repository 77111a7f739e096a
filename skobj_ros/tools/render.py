"""
``python -m skobj_ros render BAG --out OUT.mp4``: a video of a recording and its labels.

What a recording holds and what the recognizer made of it, for a person to
watch.

One video frame per skeleton message: the skeletons (COCO limbs, left and
right arms and legs in two colours as MMPose draws them, so a person can
tell which hand holds a part) and the object centers (one colour per
class, every one legible on the canvas) of that frame, drawn on a dark
canvas of the camera image's size scaled to ``--width`` (or fitted into
``--frame-size WxH``, centred); the label and
score of the newest window the recognizer had classified by then with what
it expects next (``next: <label> in <s> s``, counted down frame by frame from
that window's ``next_in_s``), and the ground-truth label when the bag has one. The labels come from
:func:`skobj_ros.bags.infer.infer_bag`, the same code path as ``infer-bag``
(same parameters, same windows), run once before drawing; ``--no-recognize``
skips it. So a person sees in a minute what a recording and the recognizer
did.
"""

import bisect
from pathlib import Path
import re
import sys

import cv2
import numpy as np

from skobj_ros.bags.bagio import BagError, open_bag
from skobj_ros.layout import (COCO17_LIMB_SIDES, COCO17_LIMBS, IKEA_OBJECT_CLASSES,
                              OBJECT_CLASS_COLORS_RGB)

#: Codec per container: the ones opencv-python-headless writes here without extra libraries.
FOURCC = {'.mp4': 'mp4v', '.avi': 'MJPG', '.mkv': 'MJPG'}

#: Objects are drawn with a frame when stamped this close to it (seconds).
OBJECT_SLOP_SEC = 0.05

#: Canvas colour (BGR); ``layout.OBJECT_CLASS_COLORS_RGB`` is chosen to stand out on it.
BACKGROUND = (32, 32, 32)

#: Outside the camera image when ``--frame-size`` has another aspect: darker, so its edge shows.
LETTERBOX = (12, 12, 12)

#: Limb colours (BGR) per side, MMPose's COCO palette for the arms and legs: left green,
#: right orange; the head and torso light grey (MMPose's blue would match the leg class).
LIMB_COLORS = {'left': (0, 255, 0), 'right': (0, 128, 255), 'middle': (200, 200, 200)}

#: Joint dot colours (BGR) per person of a frame, so two people stay apart.
_PERSON = ((255, 255, 255), (160, 220, 160), (160, 160, 240), (240, 200, 120))


def class_color_bgr(class_id):
    """Return the picture colour of an object class as an OpenCV BGR triple."""
    r, g, b = OBJECT_CLASS_COLORS_RGB[int(class_id) % len(OBJECT_CLASS_COLORS_RGB)]
    return int(b), int(g), int(r)


class Canvas:
    """
    Draws one frame: skeletons, objects, labels, legend, at ``scale`` of the image size.

    ``width`` scales the camera image to that width (the height follows its
    aspect); ``size`` (width, height) instead gives the frame size exactly,
    the image fitted into it and centred.
    """

    def __init__(self, image_size, width=None, class_names=IKEA_OBJECT_CLASSES, size=None):
        if size is not None:
            self.size = (int(size[0]), int(size[1]))
            self.scale = min(self.size[0] / float(image_size[0]),
                             self.size[1] / float(image_size[1]))
        else:
            self.scale = width / float(image_size[0])
            # Even sizes: most codecs need them.
            self.size = (int(round(width)) // 2 * 2,
                         max(2, int(round(image_size[1] * self.scale)) // 2 * 2))
        self.offset = np.array([(self.size[0] - image_size[0] * self.scale) / 2,
                                (self.size[1] - image_size[1] * self.scale) / 2])
        self._image_box = (*self._pt((0, 0)), *self._pt(image_size))
        self.class_names = class_names
        width = self.size[0]
        self.font = max(0.35, 0.5 * width / 960)
        self.thick = max(1, int(round(width / 640)))

    def _pt(self, xy):
        return np.round(np.asarray(xy, np.float64) * self.scale + self.offset).astype(np.int32)

    def draw(self, skeletons=None, objects=None, lines=(), progress=None):
        """Return a BGR frame of the given Skeletons / Objects and text lines."""
        w, h = self.size
        img = np.full((h, w, 3), BACKGROUND, np.uint8)
        if self.offset.any():
            x0, y0, x1, y1 = self._image_box
            img[:] = LETTERBOX
            img[y0:y1, x0:x1] = BACKGROUND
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
                for side, limb_color in LIMB_COLORS.items():
                    segs = [np.stack([kp[a], kp[b]])
                            for (a, b), s in zip(COCO17_LIMBS, COCO17_LIMB_SIDES)
                            if s == side and a < len(kp) and b < len(kp) and seen[a] and seen[b]]
                    if segs:
                        cv2.polylines(img, segs, False, limb_color, self.thick + 1, cv2.LINE_AA)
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


def next_line(result: dict, stamp: float) -> str:
    """
    Return the picture's ``next: <label> in <s> s`` line for the window in force at ``stamp``.

    The window's ``next_in_s`` less the time since its stamp (floored at 0),
    so the countdown runs between windows; empty before the first window and
    without a next action (no task model).
    """
    upcoming = (result or {}).get('next_actions') or ()
    if not upcoming or result.get('next_in_s') is None:
        return ''
    left = max(0.0, result['next_in_s'] - (stamp - result['stamp']))
    return f'next: {upcoming[0]["label"]} in {left:.1f} s'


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


def render(bag, out, width=960, params=None, roles=None, recognize=True, progress=True,
           size=None):
    """
    Write the video of an open bag; return a summary dict (frames, windows, fps, size).

    ``size`` (width, height) gives the frame size exactly (the image fitted
    and centred); without it the frame is ``width`` wide, at the image's aspect.

    ``params`` are recognizer parameters (see infer-bag); with ``recognize``
    the recognizer runs over the bag first through infer-bag's code path.
    """
    from skobj_ros.bags.infer import (build_recognizer, infer_bag, label_at, resolve_params)
    from skobj_ros.progress import progress as bar
    from skobj_ros.messages.clouds import objects_from_cloud, skeletons_from_cloud
    from skobj_ros.messages.errors import CloudError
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
    canvas = Canvas(image, width, size=size)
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
                upcoming = next_line(r, frame.stamp)
                if upcoming:
                    lines.append((upcoming, (230, 200, 120)))
            if truth[i] is not None:
                lines.append((f'ground truth: {truth[i]}', (230, 230, 230)))
            writer.write(canvas.draw(frame, obj, lines, progress=(i + 1) / len(frames)))
    finally:
        writer.release()
    return {'frames': len(frames), 'windows': len(results), 'fps': round(fps, 3),
            'size': canvas.size}


def parse_size(text):
    """Return ``(width, height)`` of a ``WxH`` frame size; ValueError naming what is wrong."""
    match = re.fullmatch(r'\s*(\d+)\s*[xX]\s*(\d+)\s*', text)
    if match is None:
        raise ValueError(f'--frame-size {text!r}: expected WIDTHxHEIGHT, e.g. 1280x720')
    w, h = int(match.group(1)), int(match.group(2))
    if not (16 <= w <= 7680 and 16 <= h <= 4320):
        raise ValueError(f'--frame-size {text}: width must be in [16, 7680], height in [16, 4320]')
    if w % 2 or h % 2:
        raise ValueError(f'--frame-size {text}: width and height must be even (video codecs '
                         'need it)')
    return w, h


def build_parser():
    """Return the argparse parser of ``python -m skobj_ros render``."""
    from skobj_ros.cli import command_parser, renamed
    parser = command_parser(
        'render',
        description='Render a bag to a video: per skeleton frame the skeletons and object '
                    "centers, the current window's recognized label and score (infer-bag's "
                    'code path) and the ground truth when the bag has one.')
    parser.add_argument('bag', help='rosbag2 folder, or an .mcap / .db3 file')
    parser.add_argument('--out', required=True, help='video file: .mp4 (mp4v) or .avi (MJPG)')
    frame = parser.add_mutually_exclusive_group()
    frame.add_argument('--width', type=int, default=960,
                       help="video width in pixels, the height at the camera image's aspect "
                            '(default %(default)s)')
    frame.add_argument('--frame-size', dest='size', metavar='WxH',
                       help='video frame size, e.g. 1280x720: the camera image fitted and '
                            'centred; both even (video codecs need it)')
    renamed(parser, '--size', '--frame-size', 'size')
    parser.add_argument('--model', help='checkpoint (default: the bundled model)')
    parser.add_argument('--backend', help='inference backend (as the node parameter)')
    parser.add_argument('--skeletons', help='skeleton topic (default: ends in "skeletons")')
    parser.add_argument('--objects', help='object topic (default: ends in "objects")')
    parser.add_argument('--ground-truth', help='label topic (default: ends in "ground_truth")')
    parser.add_argument('-p', dest='params', action='append', default=[], metavar='NAME:=VALUE',
                        help='recognizer parameter (repeatable), as for infer-bag')
    parser.add_argument('--no-recognize', action='store_true',
                        help='draw the recording only (no model needed)')
    parser.add_argument('--no-progress', '--quiet', dest='quiet', action='store_true',
                        help='no progress bar (there is none either when stderr is no terminal)')
    return parser


def main(argv=None):
    """Run ``python -m skobj_ros render``; exit 2 with one line on a bad bag or setting."""
    args = build_parser().parse_args(argv)
    from skobj_ros.core.params import command_overrides
    if not 16 <= args.width <= 7680:
        print(f'render: --width {args.width}: must be in [16, 7680]', file=sys.stderr)
        return 2
    try:
        size = None if args.size is None else parse_size(args.size)
    except ValueError as exc:
        print(f'render: {exc}', file=sys.stderr)
        return 2
    try:
        overrides = command_overrides(assignments=args.params, model_path=args.model,
                                      backend=args.backend)
        with open_bag(args.bag) as bag:
            roles = bag.pick_roles(args.skeletons, args.objects, args.ground_truth)
            summary = render(bag, args.out, width=args.width, params=overrides, roles=roles,
                             recognize=not args.no_recognize, progress=not args.quiet,
                             size=size)
    except (BagError, ValueError) as exc:
        print(f'render: {exc}', file=sys.stderr)
        return 2
    w, h = summary['size']
    print(f'wrote {args.out}: {summary["frames"]} frames at {summary["fps"]:g} fps, {w}x{h}, '
          f'{summary["windows"]} recognized windows')
    return 0
