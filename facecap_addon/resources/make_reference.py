"""Regenerate ``ibug68_reference.png``: the 68-point iBUG layout, numbered, as a schematic.

The layout is dlib's detection on scikit-image's ``astronaut`` (a NASA public-domain portrait);
only the point positions are used, drawn as lines and numbers on a white card. Development tool,
not run by the add-on: ``.venv/bin/python facecap_addon/resources/make_reference.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

GROUPS = [(0, 17, False), (17, 22, False), (22, 27, False), (27, 31, False), (31, 36, False),
          (36, 42, True), (42, 48, True), (48, 60, True), (60, 68, True)]
COLORS = [(60, 60, 60), (40, 120, 200), (40, 120, 200), (40, 160, 40), (40, 160, 40),
          (200, 90, 30), (200, 90, 30), (60, 40, 200), (120, 40, 160)]


def main(size: int = 512) -> None:
    import skimage.data

    from solver.landmarks.detectors import landmarks_from_image

    photo = cv2.cvtColor(skimage.data.astronaut(), cv2.COLOR_RGB2BGR)
    pts = landmarks_from_image(photo, "dlib")
    lo, hi = pts.min(0), pts.max(0)
    scale = (size - 80) / (hi - lo).max()
    p = (pts - lo) * scale + 40 + ((size - 80) - (hi - lo) * scale) / 2
    img = np.full((size, size, 3), 255, np.uint8)
    for (a, b, closed), col in zip(GROUPS, COLORS):
        poly = np.round(p[a:b] * 4).astype(np.int32)
        cv2.polylines(img, [poly], closed, col, 1, cv2.LINE_AA, shift=2)
        for i in range(a, b):
            c = tuple(int(v) for v in np.round(p[i]))
            cv2.circle(img, c, 3, col, -1, cv2.LINE_AA)
            off = (4, -4) if i % 2 else (-14, 12)
            cv2.putText(img, str(i), (c[0] + off[0], c[1] + off[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.33,
                        (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(img, "iBUG 68 (image left = face's right)", (10, size - 12), cv2.FONT_HERSHEY_SIMPLEX,
                0.45, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.imwrite(str(HERE / "ibug68_reference.png"), img, [cv2.IMWRITE_PNG_COMPRESSION, 9])


if __name__ == "__main__":
    main()
