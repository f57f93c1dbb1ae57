"""OpenCV's line segment detector (createLineSegmentDetector) timed and its segments saved.

Gives the OpenCV column of docs/FEATURES.md, "Measurements against OpenCV", "LSD". See
README.md in this folder for the set-up.

    python lsd_opencv.py IMAGE_DIR [--write-segments OUT_DIR] [--calls 30]
    python lsd_opencv.py --write-scenes OUT_DIR [--scenes 20]

IMAGE_DIR: the 640x480 grey PNGs written by `orb_opencv.py --write-images IMAGE_DIR`.
Per image: `cv2.createLineSegmentDetector()` with its defaults (LSD_REFINE_STD, scale 0.8,
sigma 0.6, quant 2, 22.5 degrees, log_eps 0, density 0.7, 1024 bins; the published LSD
settings, which the project's `LsdParams::default()` also uses), one thread
(`cv2.setNumThreads(1)`); the fastest and the median of `--calls` `detect` calls, the
segment count and the count of segments at least 40 px long. `--write-segments OUT_DIR`
saves NAME.lsd.json (`segments`: [x0, y0, x1, y1] each) for the project's side:

    cargo run -p geotask-features --profile test --example lsd_compare -- IMAGE_DIR OUT_DIR

Prints one JSON line per image.

`--write-scenes OUT_DIR`: seeded synthetic scenes with known segments, for recall. Each
640x480 scene holds six non-overlapping quadrilaterals (one per cell of a 3x2 grid: a
rotated rectangle, sides 50-150 px, vertices jittered by up to 8 px) of contrast 6-60 grey
levels against a background ramp, drawn at 4x and area-averaged (antialiased, subpixel
edges), plus Gaussian noise of sigma 3; the 24 edges are the truth. Writes
scene_NN.png, scene_NN.truth.json (`edges`: [x0, y0, x1, y1]) and OpenCV's segments
scene_NN.lsd.json; `lsd_compare -- OUT_DIR OUT_DIR` then scores both detectors against the
truth with one metric (in Rust).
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


def write_scenes(out_dir, count):
    os.makedirs(out_dir, exist_ok=True)
    rng = np.random.default_rng(23)
    lsd = cv2.createLineSegmentDetector()
    w, h, up = 640, 480, 4
    for n in range(count):
        yy, xx = np.mgrid[0:h * up, 0:w * up]
        slope = rng.uniform(-0.02, 0.02, 2) / up
        big = 128.0 + slope[0] * (xx - w * up / 2) + slope[1] * (yy - h * up / 2)
        edges = []
        for cell in range(6):
            cx = (cell % 3 + 0.5) * w / 3 + rng.uniform(-15, 15)
            cy = (cell // 3 + 0.5) * h / 2 + rng.uniform(-15, 15)
            a, b = rng.uniform(50, 150) / 2, rng.uniform(50, 120) / 2
            t = rng.uniform(0, np.pi)
            c, s = np.cos(t), np.sin(t)
            quad = [(cx + c * u - s * v, cy + s * u + c * v)
                     for u, v in [(-a, -b), (a, -b), (a, b), (-a, b)]]
            quad = [(x + rng.uniform(-8, 8), y + rng.uniform(-8, 8)) for x, y in quad]
            contrast = rng.uniform(6, 60) * rng.choice([-1, 1])
            mask = np.zeros((h * up, w * up), np.uint8)
            # Pixel centres at integers: small p maps to big (p + 0.5) * up - 0.5.
            pts = np.array([[(x + 0.5) * up - 0.5, (y + 0.5) * up - 0.5] for x, y in quad])
            cv2.fillConvexPoly(mask, np.round(pts * 16).astype(np.int32), 1, shift=4)
            big += contrast * mask
            for i in range(4):
                edges.append([*quad[i], *quad[(i + 1) % 4]])
        small = cv2.resize(big.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
        small += rng.normal(0.0, 3.0, small.shape)
        img = np.clip(np.round(small), 0, 255).astype(np.uint8)
        stem = "scene_%02d" % n
        cv2.imwrite(os.path.join(out_dir, stem + ".png"), img)
        with open(os.path.join(out_dir, stem + ".truth.json"), "w") as f:
            json.dump({"edges": edges}, f)
        lines = lsd.detect(img)[0]
        segs = np.zeros((0, 4)) if lines is None else lines.reshape(-1, 4).astype(float)
        with open(os.path.join(out_dir, stem + ".lsd.json"), "w") as f:
            json.dump({"segments": segs.tolist()}, f)


def main():
    argv = sys.argv[1:]
    if argv and argv[0] == "--write-scenes":
        write_scenes(argv[1], int(option(argv, "--scenes", 20)))
        return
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
