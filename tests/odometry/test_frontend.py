"""Front-end geometry on exact synthetic correspondences: known-rotation translation, pure rotation,
scale ratio between consecutive pairs, coverage, adaptive covariance."""
import numpy as np
import pytest

from marvo.geometry.two_view import rotation_from_matches, sampson_px, translation_given_rotation, unit_baseline_depths
from marvo.odometry.frontend import coverage, rotation_compensated_parallax, scale_log_ratio
from marvo.odometry.keyframes import adaptive_variance_scale
from marvo.odometry.lie import so3_exp

K = np.array([[120.0, 0, 80], [0, 120.0, 60], [0, 0, 1.0]])


def _project(X):
    x = X / X[:, 2:]
    return (x @ K.T)[:, :2]


@pytest.fixture
def scene():
    rng = np.random.default_rng(1)
    X = np.c_[rng.uniform(-2, 2, (150, 2)), rng.uniform(3, 5, 150)]
    R = so3_exp(np.array([0.02, -0.01, 0.05]))
    t = np.array([0.3, -0.1, 0.05])
    return X, R, t


def test_translation_given_rotation_recovers_direction_and_sign(scene):
    X, R, t = scene
    k0, k1 = _project(X), _project(X @ R.T + t)
    k1[:20] += 15.0  # outliers
    t_est, inl = translation_given_rotation(k0, k1, R, K, 1.0)
    np.testing.assert_allclose(t_est, t / np.linalg.norm(t), atol=1e-6)
    assert inl[20:].all() and not inl[:20].any()
    assert sampson_px(k0[20:], k1[20:], R, t_est, K).max() < 1e-6


def test_rotation_from_matches_and_parallax(scene):
    X, R, _ = scene
    k0, k1 = _project(X), _project(X @ R.T)  # no translation: all parallax is rotation
    R_est, inl = rotation_from_matches(k0, k1, K, 1.0)
    np.testing.assert_allclose(R_est, R, atol=1e-6)
    assert inl.all()
    assert rotation_compensated_parallax(k0, k1, R_est, K) < 1e-6
    assert rotation_compensated_parallax(k0, k1, np.eye(3), K) > 1.0


def test_scale_ratio_from_two_pairs(scene):
    """Pair (i, j) then pair (j, k) with a 2.5x longer baseline: the log-ratio is log 2.5."""
    X_i, R, t = scene
    X_j = X_i @ R.T + t
    R2, t2 = so3_exp(np.array([0.0, 0.01, -0.02])), 2.5 * np.array([0.25, 0.1, 0.0])
    X_k = X_j @ R2.T + t2
    ki, kj, kk = _project(X_i), _project(X_j), _project(X_k)
    u1 = t / np.linalg.norm(t)
    _, d_j_first, ok1 = unit_baseline_depths(ki, kj, R, u1, K)
    u2 = t2 / np.linalg.norm(t2)
    d_j_second, _, ok2 = unit_baseline_depths(kj, kk, R2, u2, K)
    got = scale_log_ratio(kj[ok1], d_j_first[ok1], kj[ok2], d_j_second[ok2], 1.0, 8)
    assert got is not None
    ratio, sigma = got
    expected = np.log(np.linalg.norm(t2) / np.linalg.norm(t))
    assert ratio == pytest.approx(expected, abs=1e-6)
    assert 0 < sigma <= 0.011


def test_coverage_and_adaptive_covariance():
    pts = np.array([[1.0, 1.0], [159.0, 119.0]])
    assert coverage(pts, 160, 120, (8, 6)) == pytest.approx(2 / 48)
    assert coverage(np.zeros((0, 2)), 160, 120, (8, 6)) == 0.0
    # inversely proportional to the inlier count and the coverage, within bounds
    assert adaptive_variance_scale(150.0, 0.5) == pytest.approx(1.0)
    assert adaptive_variance_scale(75.0, 0.5) == pytest.approx(2.0)
    assert adaptive_variance_scale(150.0, 0.25) == pytest.approx(2.0)
    assert adaptive_variance_scale(1.0, 0.0) == 400.0


class _NoMatcher:
    name = "stub"


def test_frames_are_skipped_only_while_no_keyframe_can_be_due():
    from marvo.odometry.frontend import FrameTrack, FrontendConfig, KeyframeTracker

    cfg = FrontendConfig(max_skipped_frames=3)  # keyframe bound: 5 % of 320 px = 16 px
    tr = KeyframeTracker(_NoMatcher(), K, 320, 240, cfg)
    tr.set_keyframe(None, 0.0, 0)
    assert tr.wants_match(0.1, "ok")  # no parallax rate yet: match
    tr.set_keyframe(None, 0.4, 1, last_track=FrameTrack(state="ok", parallax_px=16.0))  # 40 px/s
    assert tr.parallax_rate == pytest.approx(40.0)
    # 0.1 s and 0.2 s after the keyframe: 4 and 8 px predicted, under 0.85 x 16 px: skipped
    assert not tr.wants_match(0.5, "ok") and not tr.wants_match(0.6, "ok")
    assert tr.wants_match(0.75, "ok")  # 14 px >= 13.6 px: a keyframe may be due
    assert tr.wants_match(0.5, "degraded")  # never skip after a track that was not ok
    slow = KeyframeTracker(_NoMatcher(), K, 320, 240, cfg)
    slow.set_keyframe(None, 0.0, 0)
    slow.set_keyframe(None, 1.0, 1, last_track=FrameTrack(state="ok", parallax_px=1.0))
    assert [slow.wants_match(1.0 + 0.1 * i, "ok") for i in range(1, 6)] == [False, False, False, True, False]
    every = KeyframeTracker(_NoMatcher(), K, 320, 240, FrontendConfig())
    every.set_keyframe(None, 0.0, 0, last_track=None)
    every.parallax_rate = 1.0
    assert every.wants_match(0.1, "ok")  # max_skipped_frames 0: every frame is matched


def test_detector_free_matchers_widen_the_scale_ratio_association():
    from marvo.odometry.frontend import FrontendConfig, KeyframeTracker

    class _Grid(_NoMatcher):
        def keypoint_grid_px(self, width, height):
            return 8.0 * width / 320

    assert KeyframeTracker(_Grid(), K, 640, 480).cfg.ratio_match_px == 8.0
    assert KeyframeTracker(_NoMatcher(), K, 640, 480).cfg.ratio_match_px == FrontendConfig().ratio_match_px


def test_a_start_over_a_flat_seabed_is_not_read_as_still():
    """3 cm of sideways motion 2.9 m over a plane (about 2.5 px of flow at f = 240 px): a homography of pure
    rotation explains it, so without the gyro's rotation the pair looks still; with it, the parallax stays
    and the pair is low-parallax (rotation only), not stationary."""
    from marvo.odometry.frontend import FrontendConfig, KeyframeTracker

    Kc = np.array([[240.0, 0, 159.5], [0, 240.0, 119.5], [0, 0, 1.0]])
    rng = np.random.default_rng(3)
    X = np.c_[rng.uniform(-1.9, 1.9, (300, 1)), rng.uniform(-1.4, 1.4, (300, 1)), np.full((300, 1), 2.9)]
    t = np.array([0.03, 0.0, 0.0])
    k0, k1 = _project_with(Kc, X), _project_with(Kc, X - t)
    cfg = FrontendConfig()
    tr = KeyframeTracker(_NoMatcher(), Kc, 320, 240, cfg)
    conf = np.ones(len(k0))
    blind = tr.pose(k0, k1, conf)
    assert blind.model == "rotation" and blind.parallax_px < cfg.stationary_parallax_px  # what the gyro fixes
    seen = tr.pose(k0, k1, conf, R_prior=np.eye(3))
    assert seen.model == "rotation" and seen.rotation_from_prior and seen.t is None
    assert seen.parallax_px == pytest.approx(240.0 * 0.03 / 2.9, rel=0.05)
    assert seen.parallax_px > cfg.stationary_parallax_px
    still = tr.pose(k0, k0 + rng.normal(0, 0.05, k0.shape), conf, R_prior=np.eye(3))
    assert still.parallax_px < cfg.stationary_parallax_px  # a camera that did not move still reads as still


def _project_with(Kc, X):
    x = X / X[:, 2:]
    return (x @ Kc.T)[:, :2]
