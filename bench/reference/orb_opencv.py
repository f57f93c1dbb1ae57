"""OpenCV's ORB under the homography protocol of `cargo xtask features-eval`.

Gives the OpenCV column of docs/FEATURES.md, "Quality" (repeatability, matching score) and
the OpenCV median of "Speed". See README.md in this folder for the set-up.

    python orb_opencv.py [IMAGE_DIR] [--write-images OUT_DIR]

Images: every readable image in IMAGE_DIR, or, without it, five public-domain/CC0
photographs bundled with scikit-image (coffee, chelsea, brick, grass, gravel); each is
resized to 640x480 grey (INTER_AREA). `--write-images OUT_DIR` saves those grey images as
PNG, so `cargo xtask features-eval --images OUT_DIR` runs on exactly the same pixels.

Protocol (the same as features-eval's; the draws come from numpy here and from ChaCha8
there, so the warps are not the same matrices): each image is warped by 4 homographies drawn
with seed 11 (rotation within +-30 deg about the centre, scale 0.75-1.3, translation within
+-30 px, perspective terms within +-2e-4). Repeatability = share of keypoints re-detected
within 2.5 px after mapping, over the smaller count of keypoints inside both views; matching
score = share of cross-checked Hamming matches landing within 2.5 px of the true position
(same denominator). Time = median of 30 single-thread detect+compute calls at 500 features.
Prints one JSON line: repeatability, matching_score, median_ms, per_image_ms (each image's median), images.
"""
import json
import os
import sys
import time

import cv2
import numpy as np

WIDTH, HEIGHT = 640, 480
TOLERANCE_PX = 2.5
SAMPLE_IMAGES = ["coffee", "chelsea", "brick", "grass", "gravel"]

cv2.setNumThreads(1)


def parse_args(argv):
    out_dir = None
    if "--write-images" in argv:
        i = argv.index("--write-images")
        out_dir = argv[i + 1]
        argv = argv[:i] + argv[i + 2:]
    positional = [a for a in argv if not a.startswith("--")]
    return (positional[0] if positional else None), out_dir


def grey(img):
    return cv2.resize(img, (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)


def load(image_dir):
    if image_dir:
        for name in sorted(os.listdir(image_dir)):
            img = cv2.imread(os.path.join(image_dir, name), cv2.IMREAD_GRAYSCALE)
            if img is not None:
                yield name, grey(img)
    else:
        import skimage.data

        for name in SAMPLE_IMAGES:
            img = getattr(skimage.data, name)()
            if img.ndim == 3:
                img = cv2.cvtColor(img[..., :3], cv2.COLOR_RGB2GRAY)
            yield name, grey(img)


def homography(rng):
    angle = np.deg2rad(rng.uniform(-30, 30))
    scale = rng.uniform(0.75, 1.3)
    centre = np.array([WIDTH / 2, HEIGHT / 2])
    rot = scale * np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    h = np.eye(3)
    h[:2, :2] = rot
    h[:2, 2] = centre - rot @ centre + rng.uniform(-30, 30, 2)
    h[2, :2] = rng.uniform(-2e-4, 2e-4, 2)
    return h


def orb(img):
    keypoints, descriptors = cv2.ORB_create(nfeatures=500).detectAndCompute(img, None)
    points = np.array([k.pt for k in keypoints], float).reshape(-1, 2)
    if descriptors is None:
        descriptors = np.zeros((0, 32), np.uint8)
    return points, descriptors


def mapped(h, points):
    q = np.c_[points, np.ones(len(points))] @ h.T
    return q[:, :2] / q[:, 2:3]


def inside(points):
    return (
        (points[:, 0] >= 0) & (points[:, 0] < WIDTH) & (points[:, 1] >= 0) & (points[:, 1] < HEIGHT)
    )


def scores(p1, d1, p2, d2, h):
    m = mapped(h, p1)
    in1 = inside(m)
    in2 = inside(mapped(np.linalg.inv(h), p2))
    n = max(min(in1.sum(), in2.sum()), 1)
    dist = np.linalg.norm(m[in1][:, None] - p2[in2][None], axis=2)
    repeatability = float((dist.min(axis=1) < TOLERANCE_PX).sum() / n) if dist.size else 0.0
    matches = cv2.BFMatcher(cv2.NORM_HAMMING, crossCheck=True).match(d1, d2)
    good = sum(1 for t in matches if np.linalg.norm(m[t.queryIdx] - p2[t.trainIdx]) < TOLERANCE_PX)
    return repeatability, good / n


def main():
    image_dir, out_dir = parse_args(sys.argv[1:])
    rng = np.random.default_rng(11)
    rows = []
    for name, img in load(image_dir):
        if out_dir:
            os.makedirs(out_dir, exist_ok=True)
            cv2.imwrite(os.path.join(out_dir, f"{name}.png"), img)
        p1, d1 = orb(img)
        times = []
        for _ in range(30):
            start = time.perf_counter()
            orb(img)
            times.append(time.perf_counter() - start)
        for _ in range(4):
            h = homography(rng)
            p2, d2 = orb(cv2.warpPerspective(img, h, (WIDTH, HEIGHT)))
            rep, match = scores(p1, d1, p2, d2, h)
            rows.append((name, rep, match, 1e3 * float(np.median(times))))
    print(
        json.dumps(
            {
                "repeatability": float(np.mean([r[1] for r in rows])),
                "matching_score": float(np.mean([r[2] for r in rows])),
                "median_ms": float(np.median([r[3] for r in rows])),
                "per_image_ms": {r[0]: r[3] for r in rows},
                "images": sorted({r[0] for r in rows}),
            }
        )
    )


if __name__ == "__main__":
    main()
