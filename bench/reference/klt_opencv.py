"""OpenCV's pyramidal Lucas-Kanade (calcOpticalFlowPyrLK) on frame pairs with known motion.

Gives the OpenCV column of docs/FEATURES.md, "Measurements against OpenCV", "KLT". See
README.md in this folder for the set-up.

    python klt_opencv.py IMAGE_DIR [--write-pairs OUT_DIR] [--calls 200]

IMAGE_DIR: the 640x480 grey PNGs written by `orb_opencv.py --write-images IMAGE_DIR`.
Per image, as a camera would see a small motion: the image is warped by a known affine map
(rotation 1 degree about its centre, then translation (3.3, -2.2) px; `cv2.warpAffine`,
bilinear), and both frames are the central 608x448 crops (16 px margins) of the image and
of its warp, so what enters the second frame at its borders is real image content, not a
border rule; the points are the 100 strongest `goodFeaturesToTrack` corners (quality 0.01,
minimum distance 8 px) of the first frame.
`--write-pairs OUT_DIR` saves NAME.a.png, NAME.b.png and NAME.json (the points, the 2x3
motion, and OpenCV's status and tracked points), which the project's side reads:

    cargo run -p geotask-features --profile test --example klt_compare -- OUT_DIR
    GEOTASK_KLT_PAIRS=OUT_DIR cargo bench -p geotask-features --bench klt --profile test

Timed: `calcOpticalFlowPyrLK(a, b, points, None, winSize=(21, 21), maxLevel=3)` with the
default criteria (30 iterations, epsilon 0.01) and minEigThreshold (1e-4): the pyramids of
both frames are built inside the call, forward only, one thread (`cv2.setNumThreads(1)`).
Reports the fastest and the median of `--calls` calls, the kept count (status 1) and the
error of the kept points against the known motion. Prints one JSON line per image.
"""
import json
import os
import sys
import time

import cv2
import numpy as np

cv2.setNumThreads(1)

N_POINTS = 100
MARGIN = 16
ANGLE_DEG = 1.0
SHIFT = (3.3, -2.2)


def option(argv, name, default):
    if name in argv:
        return argv[argv.index(name) + 1]
    return default


def motion(width, height):
    m = cv2.getRotationMatrix2D((width / 2.0, height / 2.0), ANGLE_DEG, 1.0)
    m[0, 2] += SHIFT[0]
    m[1, 2] += SHIFT[1]
    return m


def main():
    argv = sys.argv[1:]
    if not argv or argv[0].startswith("--"):
        sys.exit("usage: klt_opencv.py IMAGE_DIR [--write-pairs OUT_DIR] [--calls N]")
    image_dir = argv[0]
    out_dir = option(argv, "--write-pairs", None)
    calls = int(option(argv, "--calls", 200))
    if out_dir:
        os.makedirs(out_dir, exist_ok=True)
    for name in sorted(os.listdir(image_dir)):
        a = cv2.imread(os.path.join(image_dir, name), cv2.IMREAD_GRAYSCALE)
        if a is None:
            continue
        stem = os.path.splitext(name)[0]
        h, w = a.shape
        full = motion(w, h)
        b = cv2.warpAffine(a, full, (w, h), flags=cv2.INTER_LINEAR)
        a = np.ascontiguousarray(a[MARGIN:h - MARGIN, MARGIN:w - MARGIN])
        b = np.ascontiguousarray(b[MARGIN:h - MARGIN, MARGIN:w - MARGIN])
        # The same motion in crop coordinates: q = A (p + margin) + t - margin.
        m = full.copy()
        m[:, 2] += full[:, :2] @ np.array([MARGIN, MARGIN]) - MARGIN
        pts = cv2.goodFeaturesToTrack(a, N_POINTS, 0.01, 8).reshape(-1, 1, 2)
        pts = pts.astype(np.float32)

        def call():
            return cv2.calcOpticalFlowPyrLK(a, b, pts, None, winSize=(21, 21), maxLevel=3)

        if out_dir:
            nxt, status, _err = call()
            cv2.imwrite(os.path.join(out_dir, stem + ".a.png"), a)
            cv2.imwrite(os.path.join(out_dir, stem + ".b.png"), b)
            with open(os.path.join(out_dir, stem + ".json"), "w") as f:
                json.dump({
                    "points": pts.reshape(-1, 2).tolist(),
                    "affine": m.tolist(),
                    "opencv_status": status.reshape(-1).tolist(),
                    "opencv_points": nxt.reshape(-1, 2).tolist(),
                }, f)

        times = []
        for _ in range(calls):
            start = time.perf_counter()
            nxt, status, _err = call()
            times.append(time.perf_counter() - start)
        p = pts.reshape(-1, 2).astype(np.float64)
        truth = p @ m[:, :2].T + m[:, 2]
        kept = status.reshape(-1) == 1
        err = np.hypot(*(nxt.reshape(-1, 2)[kept] - truth[kept]).T)
        print(json.dumps({
            "image": stem,
            "points": int(len(p)),
            "kept": int(kept.sum()),
            "median_error_px": float(np.median(err)) if len(err) else None,
            "mean_error_px": float(np.mean(err)) if len(err) else None,
            "within_0_5px": int((err < 0.5).sum()),
            "min_ms": 1e3 * min(times),
            "median_ms": 1e3 * float(np.median(times)),
        }))


if __name__ == "__main__":
    main()
