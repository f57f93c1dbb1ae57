"""Smoke test of the installed ``geotask`` module (crates/python/ci.sh runs it in a fresh venv).

Every call goes through the wheel: features on synthetic NumPy images, each constraint error on
values worked out by hand, the checked-in insertion run ranking frames given as NumPy arrays
(a simulator frame and a synthetic one), and the UVS controller servoing a toy linear plant.

The simulator frame is the PNG named by ``GEOTASK_FRAME`` (ci.sh renders it with
``cargo xtask render --task insertion``); without it the test renders one itself when cargo
is on PATH, and is skipped otherwise.
"""

import math
import os
import pathlib
import shutil
import subprocess

import numpy as np
import pytest

import geotask

ROOT = pathlib.Path(__file__).resolve().parents[3]
RUN = ROOT / "crates" / "system" / "fixtures" / "runs" / "insertion-pp-deep"


def textured(width=320, height=240, seed=0):
    """A grey image with blobs of texture and a few bright rectangles (edges for LSD)."""
    rng = np.random.default_rng(seed)
    small = rng.integers(0, 256, size=(height // 8 + 1, width // 8 + 1))
    img = np.kron(small, np.ones((8, 8)))[:height, :width]
    img = 0.5 * img + 40
    img[40:120, 60:200] = 230
    img[150:210, 220:300] = 20
    return img.clip(0, 255).astype(np.uint8)


# --- the module ---------------------------------------------------------------------------


def test_imports_and_exports():
    assert isinstance(geotask.__version__, str)
    for name in [
        "orb",
        "lsd",
        "klt",
        "to_gray",
        "load_image",
        "pp_error",
        "pl_error",
        "ll_error",
        "normalise",
        "to_pixels",
        "default_params",
        "TaskFunction",
        "UvsController",
        "GeotaskError",
    ]:
        assert hasattr(geotask, name), name
    assert issubclass(geotask.GeotaskError, Exception)
    for name in ["orb", "lsd", "klt", "uvs"]:
        assert isinstance(geotask.default_params(name), dict)
    with pytest.raises(ValueError):
        geotask.default_params("sift")


# --- features -----------------------------------------------------------------------------


def test_orb_keypoints_and_descriptors():
    img = textured()
    out = geotask.orb(img)
    n = out["xy"].shape[0]
    assert n > 20
    assert out["xy"].shape == (n, 2) and out["xy"].dtype == np.float32
    assert out["descriptors"].shape == (n, 32) and out["descriptors"].dtype == np.uint8
    for key in ["angle_rad", "response", "size_px", "octave"]:
        assert out[key].shape == (n,), key
    assert (out["xy"][:, 0] >= 0).all() and (out["xy"][:, 0] < 320).all()
    assert (out["xy"][:, 1] >= 0).all() and (out["xy"][:, 1] < 240).all()
    # Deterministic, and RGB goes through the training grey conversion.
    again = geotask.orb(np.repeat(img[:, :, None], 3, axis=2))
    np.testing.assert_array_equal(out["xy"], again["xy"])
    np.testing.assert_array_equal(out["descriptors"], again["descriptors"])
    # Parameters by name.
    few = geotask.orb(img, {"max_features": 10})
    assert few["xy"].shape[0] <= 10
    with pytest.raises(ValueError, match="unknown parameter"):
        geotask.orb(img, {"max_feature": 10})
    with pytest.raises(geotask.GeotaskError, match="max_features"):
        geotask.orb(img, {"max_features": 0})
    with pytest.raises(TypeError, match="uint8"):
        geotask.orb(img.astype(np.float32))
    with pytest.raises(ValueError, match="shape"):
        geotask.orb(img[:, :, None].repeat(2, axis=2))


def test_lsd_segments():
    out = geotask.lsd(textured())
    n = out["segments"].shape[0]
    assert n >= 4, "the two rectangles' sides"
    assert out["segments"].shape == (n, 4) and out["segments"].dtype == np.float32
    lengths = np.hypot(
        out["segments"][:, 2] - out["segments"][:, 0],
        out["segments"][:, 3] - out["segments"][:, 1],
    )
    assert (np.diff(lengths) <= 1e-3).all(), "longest first"
    # The bright rectangle's top edge (y = 40, x 60..200) is found.
    horizontal = [
        s for s in out["segments"] if abs(s[1] - s[3]) < 2 and abs(s[1] - 39.5) < 2
    ]
    assert horizontal, out["segments"]


def test_klt_tracks_a_known_shift():
    img = textured(seed=1)
    shifted = np.roll(img, shift=(2, 3), axis=(0, 1))  # 3 px right, 2 px down
    points = geotask.orb(img, {"max_features": 60})["xy"]
    inner = points[
        (points[:, 0] > 20) & (points[:, 0] < 300) & (points[:, 1] > 20) & (points[:, 1] < 220)
    ]
    out = geotask.klt(img, shifted, inner)
    assert out["xy"].shape == inner.shape
    assert len(out["status"]) == len(inner)
    tracked = out["tracked"]
    assert tracked.mean() > 0.8
    assert all(s == "tracked" for s, t in zip(out["status"], tracked) if t)
    moved = out["xy"][tracked] - inner[tracked]
    np.testing.assert_allclose(np.median(moved, axis=0), [3.0, 2.0], atol=0.1)
    with pytest.raises(geotask.GeotaskError):
        geotask.klt(img, img[:100], inner)
    with pytest.raises(ValueError, match=r"\(n, 2\)"):
        geotask.klt(img, shifted, np.zeros((4, 3)))


def test_to_gray_is_the_training_conversion():
    rgb = np.zeros((2, 2, 3), np.uint8)
    rgb[0, 0] = [255, 0, 0]
    rgb[0, 1] = [0, 255, 0]
    rgb[1, 0] = [0, 0, 255]
    rgb[1, 1] = [255, 255, 255]
    gray = geotask.to_gray(rgb)
    # Rec. 601 luma, rounded: 0.299, 0.587, 0.114 of 255.
    np.testing.assert_array_equal(gray, [[76, 150], [29, 255]])


# --- constraint errors ---------------------------------------------------------------------


def test_point_to_point():
    assert geotask.pp_error((0.1, 0.2), (0.4, -0.2)) == pytest.approx((0.3, -0.4))
    assert geotask.pp_error((0.4, -0.2), (0.1, 0.2)) == pytest.approx((-0.3, 0.4))
    with pytest.raises(geotask.GeotaskError, match="not finite"):
        geotask.pp_error((math.nan, 0.0), (0.0, 0.0))


def test_point_to_line():
    # The x axis through (-1, 0) and (1, 0); the point half a unit below it (y grows down).
    assert geotask.pl_error((0.0, 0.5), (-1.0, 0.0), (1.0, 0.0)) == pytest.approx(0.5)
    assert geotask.pl_error((0.0, 0.5), (1.0, 0.0), (-1.0, 0.0)) == pytest.approx(-0.5)
    assert geotask.pl_error((0.3, 0.0), (-1.0, 0.0), (1.0, 0.0)) == pytest.approx(0.0)
    # Eq. 7.3 as printed scales with the segment: |y2 x y3| = 2 here.
    assert geotask.pl_error(
        (0.0, 0.5), (-1.0, 0.0), (1.0, 0.0), form="unnormalised"
    ) == pytest.approx(1.0)
    with pytest.raises(geotask.GeotaskError, match="coincide|zero"):
        geotask.pl_error((0.0, 0.5), (0.2, 0.2), (0.2, 0.2))
    with pytest.raises(ValueError, match="form"):
        geotask.pl_error((0.0, 0.5), (-1.0, 0.0), (1.0, 0.0), form="thesis")


def test_line_to_line():
    assert geotask.ll_error((0, 0), (1, 0), (0, 1), (2, 1)) == pytest.approx(0.0)
    assert geotask.ll_error((0, 0), (1, 0), (0, 0), (0, 1)) == pytest.approx(1.0)
    assert geotask.ll_error((0, 0), (1, 0), (0, 0), (1, 1)) == pytest.approx(math.sqrt(0.5))
    assert geotask.ll_error((0, 0), (1, 0), (0, 0), (1, -1)) == pytest.approx(-math.sqrt(0.5))
    with pytest.raises(geotask.GeotaskError, match="first line"):
        geotask.ll_error((0, 0), (0, 0), (0, 0), (0, 1))


def test_normalised_coordinates():
    assert geotask.normalise((320, 240), 640, 480) == pytest.approx((0.0, 0.0))
    assert geotask.normalise((0, 0), 640, 480) == pytest.approx((-1.0, -1.0))
    assert geotask.to_pixels((0.5, -0.5), 640, 480) == pytest.approx((480.0, 120.0))
    with pytest.raises(geotask.GeotaskError):
        geotask.normalise((1, 1), 0, 480)


# --- a trained task function -----------------------------------------------------------------


@pytest.fixture(scope="module")
def task_function():
    return geotask.TaskFunction(RUN)


@pytest.fixture(scope="module")
def sim_frame(tmp_path_factory):
    path = os.environ.get("GEOTASK_FRAME")
    if not path:
        if shutil.which("cargo") is None:
            pytest.skip("no GEOTASK_FRAME and no cargo to render one")
        path = tmp_path_factory.mktemp("frame") / "insertion.png"
        subprocess.run(
            ["cargo", "xtask", "render", "--task", "insertion", "--out", str(path)],
            cwd=ROOT,
            check=True,
        )
    return geotask.load_image(path)


def check_ranking(tf, frame, ranking):
    assert ranking, "a 640x480 frame has candidate instances"
    bs = [r["b"] for r in ranking]
    assert bs == sorted(bs, reverse=True), "best first"
    assert [r["rank"] for r in ranking] == list(range(len(ranking)))
    selected = sum(r["selected"] for r in ranking)
    assert ranking[0]["selected"] and selected == 1, "the run's top-p is 1"
    candidates = tf.candidates(frame)
    m = candidates["keypoints"].shape[0]
    assert m > 2
    for r in ranking[:20]:
        a, b = r["pair"]
        assert a != b and a < m and b < m
        assert r["nodes"] == [a, b]
        assert len(r["points"]) == 2
        np.testing.assert_allclose(r["points"][0], candidates["keypoints"][a], atol=1e-4)
        np.testing.assert_allclose(r["points"][1], candidates["keypoints"][b], atol=1e-4)
        assert math.isfinite(r["error_norm"]) and r["error_norm"] >= 0
        assert 0.0 <= r["g"] <= 1.0


def test_task_function_loads_the_run(task_function):
    assert task_function.kind == "pp"
    assert pathlib.Path(task_function.run) == RUN
    settings = task_function.settings
    assert settings["max_keypoints"] == 60 and settings["encoder"] == "deep"
    with pytest.raises(geotask.GeotaskError, match="nope"):
        geotask.TaskFunction(RUN / "nope")


def test_ranks_a_simulator_frame_from_numpy(task_function, sim_frame):
    assert sim_frame.shape == (480, 640, 3) and sim_frame.dtype == np.uint8
    ranking = task_function.rank(sim_frame)
    check_ranking(task_function, sim_frame, ranking)
    # The first `limit` of the same ranking, and the same ranking from the grey frame.
    assert task_function.rank(sim_frame, limit=5) == ranking[:5]
    assert task_function.rank(geotask.to_gray(sim_frame), limit=5) == ranking[:5]
    # The best instance's points lie in the frame.
    for x, y in ranking[0]["points"]:
        assert 0 <= x < 640 and 0 <= y < 480


def test_ranks_a_synthetic_frame(task_function):
    frame = textured(640, 480, seed=3)
    ranking = task_function.rank(frame)
    check_ranking(task_function, frame, ranking)


def test_a_frame_of_another_size_is_refused(task_function):
    with pytest.raises(geotask.GeotaskError):
        task_function.rank(textured(320, 240))


# --- UVS ---------------------------------------------------------------------------------------


def test_uvs_step_servos_a_linear_plant():
    a = np.array([[0.8, 0.1], [-0.2, 0.6]])
    ctl = geotask.UvsController([0, 1], [None, (-2.0, 2.0)], [0.87, 0.87])
    assert ctl.mode == "exploring" and ctl.jacobian is None
    q = np.array([0.3, -0.2])
    first = ctl.step(q, a @ q)
    assert first["q_dot"].shape == (2,) and first["mode"] == "exploring"
    assert first["telemetry"]["events"] == [{"event": "explore", "joint": 0}]
    dt = ctl.params["dt_secs"]
    for _ in range(400):
        q = q + first["q_dot"] * dt
        first = ctl.step(q, a @ q)
    assert ctl.mode == "servoing"
    assert np.abs(q).max() < 1e-3
    # The exploratory estimate of a linear plant is the plant.
    np.testing.assert_allclose(ctl.jacobian, a, atol=1e-6)
    # Lost features: zero velocity.
    lost = ctl.step(q, None)
    np.testing.assert_array_equal(lost["q_dot"], [0.0, 0.0])
    assert {"event": "features_lost"} in lost["telemetry"]["events"]
    # A non-finite error stops the controller with the crate's message.
    with pytest.raises(geotask.GeotaskError, match="not finite"):
        ctl.step(q, [math.nan, 0.0])
    assert ctl.mode == "stopped" and ctl.stop_reason == "non_finite"


def test_uvs_parameters():
    ctl = geotask.UvsController([1], [None, None], [1.0, 1.0], {"dt_secs": 0.05})
    assert ctl.params["dt_secs"] == 0.05 and ctl.params["joints"] == [1]
    ctl.set_jacobian([[0.5]])
    assert ctl.mode == "servoing"
    cmd = ctl.step([0.0, 0.2], [0.1])
    assert cmd["q_dot"][0] == 0.0, "joint 0 is not controlled"
    assert cmd["q_dot"][1] < 0.0, "drives the error to zero"
    with pytest.raises(ValueError, match="unknown parameter"):
        geotask.UvsController([0], [None], [1.0], {"gains": 1})
    with pytest.raises(geotask.GeotaskError):
        geotask.UvsController([3], [None], [1.0])
