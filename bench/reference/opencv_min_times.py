"""Fastest single-thread times of OpenCV's ORB and FAST-9 per image.

Gives the OpenCV columns of docs/FEATURES.md, "Speed" (the table of minimum times): on a
loaded machine the fastest of many calls estimates unloaded speed better than a median.

    python opencv_min_times.py IMAGE_DIR [--orb-calls 60] [--fast-calls 300]

IMAGE_DIR: the 640x480 grey PNGs written by `orb_opencv.py --write-images IMAGE_DIR`.
Per image: the fastest of `--orb-calls` `ORB_create(500).detectAndCompute` calls and of
`--fast-calls` `FastFeatureDetector_create(20, True).detect` calls (threshold 20, non-maximum
suppression on), with `cv2.setNumThreads(1)`. The project's side of the table is the same
loop over `Orb::detect_and_describe` and `fast9(img, 20, true)` in a release build. Prints
one JSON line per image: image, orb_min_ms, fast9_min_ms.
"""
import json
import os
import sys
import time

import cv2

cv2.setNumThreads(1)


def option(argv, name, default):
    if name in argv:
        return int(argv[argv.index(name) + 1])
    return default


def fastest(call, n):
    best = float("inf")
    for _ in range(n):
        start = time.perf_counter()
        call()
        best = min(best, time.perf_counter() - start)
    return 1e3 * best


def main():
    argv = sys.argv[1:]
    if not argv or argv[0].startswith("--"):
        sys.exit("usage: opencv_min_times.py IMAGE_DIR [--orb-calls N] [--fast-calls N]")
    image_dir = argv[0]
    orb_calls = option(argv, "--orb-calls", 60)
    fast_calls = option(argv, "--fast-calls", 300)
    for name in sorted(os.listdir(image_dir)):
        img = cv2.imread(os.path.join(image_dir, name), cv2.IMREAD_GRAYSCALE)
        if img is None:
            continue
        print(
            json.dumps(
                {
                    "image": name,
                    "orb_min_ms": fastest(
                        lambda: cv2.ORB_create(nfeatures=500).detectAndCompute(img, None),
                        orb_calls,
                    ),
                    "fast9_min_ms": fastest(
                        lambda: cv2.FastFeatureDetector_create(20, True).detect(img, None),
                        fast_calls,
                    ),
                }
            )
        )


if __name__ == "__main__":
    main()
