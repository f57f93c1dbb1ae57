"""OpenCV's line segment detector (createLineSegmentDetector) timed and its segments saved.

Gives the OpenCV column of docs/FEATURES.md, "Measurements against OpenCV", "LSD". See
README.md in this folder for the set-up.

    python lsd_opencv.py IMAGE_DIR [--write-segments OUT_DIR] [--calls 30]

IMAGE_DIR: the 640x480 grey PNGs written by `orb_opencv.py --write-images IMAGE_DIR`.
Per image: `cv2.createLineSegmentDetector()` with its defaults (LSD_REFINE_STD, scale 0.8,
sigma 0.6, quant 2, 22.5 degrees, log_eps 0, density 0.7, 1024 bins; the published LSD
settings, which the project's `LsdParams::default()` also uses), one thread
(`cv2.setNumThreads(1)`); the fastest and the median of `--calls` `detect` calls, the
segment count and the count of segments at least 40 px long. `--write-segments OUT_DIR`
saves NAME.lsd.json (`segments`: [x0, y0, x1, y1] each) for the project's side:

    cargo run -p geotask-features --profile test --example lsd_compare -- IMAGE_DIR OUT_DIR

Prints one JSON line per image.
"""
import json
import os
import sys
import time

import cv2
import numpy as np

cv2.setNumThreads(1)

LONG_PX = 40.0


def option(argv, name, default):
    if name in argv:
        return argv[argv.index(name) + 1]
    return default


def main():
    argv = sys.argv[1:]
    if not argv or argv[0].startswith("--"):
        sys.exit("usage: lsd_opencv.py IMAGE_DIR [--write-segments OUT_DIR] [--calls N]")
    image_dir = argv[0]
    out_dir = option(argv, "--write-segments", None)
    calls = int(option(argv, "--calls", 30))
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
    lsd = cv2.createLineSegmentDetector()
    for name in sorted(os.listdir(image_dir)):
        img = cv2.imread(os.path.join(image_dir, name), cv2.IMREAD_GRAYSCALE)
        if img is None:
            continue
        stem = os.path.splitext(name)[0]
        times = []
        for _ in range(calls):
            start = time.perf_counter()
            lines = lsd.detect(img)[0]
            times.append(time.perf_counter() - start)
        segs = np.zeros((0, 4)) if lines is None else lines.reshape(-1, 4).astype(float)
        lengths = np.hypot(segs[:, 2] - segs[:, 0], segs[:, 3] - segs[:, 1])
        if out_dir:
            with open(os.path.join(out_dir, stem + ".lsd.json"), "w") as f:
                json.dump({"segments": segs.tolist()}, f)
        print(json.dumps({
            "image": stem,
            "segments": int(len(segs)),
            "long": int((lengths >= LONG_PX).sum()),
            "min_ms": 1e3 * min(times),
            "median_ms": 1e3 * float(np.median(times)),
        }))


if __name__ == "__main__":
    main()
