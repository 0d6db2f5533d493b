"""ORB/SIFT baselines and the shared image conventions: correctness on a known homography, bad inputs."""
import cv2
import numpy as np
import pytest
import skimage.data

from marvo.errors import MarvoError
from marvo.matching import empty_matches, get_matcher, list_matchers
from marvo.matching.base import to_float_rgb, to_gray_uint8

H_TRUE = np.array([[1.0, 0.04, 8.0], [0.02, 0.98, 4.0], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def warped_pair():
    img0 = skimage.data.astronaut()[::2, ::2].copy()  # 256x256 RGB
    img1 = cv2.warpPerspective(img0, H_TRUE, (256, 256))
    return img0, img1


@pytest.mark.parametrize("name", ["orb", "sift"])
def test_matches_follow_the_known_homography(name, warped_pair):
    out = get_matcher(name).match(*warped_pair)
    assert out["keypoints0"].dtype == np.float32 and out["keypoints0"].shape[1] == 2
    assert out["keypoints1"].shape == out["keypoints0"].shape
    assert out["confidence"].shape == (len(out["keypoints0"]),)
    assert len(out["keypoints0"]) > 50
    projected = cv2.perspectiveTransform(out["keypoints0"][None].astype(np.float64), H_TRUE)[0]
    err = np.linalg.norm(projected - out["keypoints1"], axis=1)
    assert np.mean(err < 3.0) > 0.9
    assert np.all((out["confidence"] >= 0) & (out["confidence"] <= 1))


@pytest.mark.parametrize("name", ["orb", "sift"])
def test_gray_colour_and_different_sizes(name, warped_pair):
    img0, img1 = warped_pair
    gray1 = cv2.cvtColor(img1, cv2.COLOR_RGB2GRAY)[:200, :230]  # grayscale, and a different size
    out = get_matcher(name).match(img0, gray1)
    assert len(out["keypoints0"]) > 20
    assert out["keypoints1"][:, 0].max() < 230 and out["keypoints1"][:, 1].max() < 200


@pytest.mark.parametrize("name", ["orb", "sift"])
@pytest.mark.parametrize("bad", ["black", "tiny", "float_gray"])
def test_degenerate_inputs_give_defined_results(name, bad, warped_pair):
    img0 = warped_pair[0]
    other = {
        "black": np.zeros((120, 160, 3), np.uint8),
        "tiny": img0[:8, :8],
        "float_gray": img0[..., 0].astype(np.float64) / 255.0,
    }[bad]
    out = get_matcher(name).match(img0, other)
    if bad in ("black", "tiny"):
        assert all(len(v) == 0 for v in out.values())
    else:
        assert len(out["keypoints0"]) > 20


def test_unknown_matcher_and_bad_arrays_raise_marvo_error():
    with pytest.raises(MarvoError, match="unknown matcher"):
        get_matcher("superglue-please")
    with pytest.raises(MarvoError, match="image0"):
        get_matcher("orb").match(np.zeros((10, 10, 5)), np.zeros((10, 10)))
    assert {"orb", "sift", "loftr", "marvo", "marvo-nophys"} <= set(list_matchers())


def test_conversions_round_trip():
    gray = np.arange(256, dtype=np.uint8).reshape(16, 16)
    rgb = to_float_rgb(gray)
    assert rgb.shape == (16, 16, 3) and rgb.dtype == np.float32
    assert np.array_equal(to_gray_uint8(rgb), gray)
    assert to_float_rgb(np.full((4, 4), 65535, np.uint16)).max() == 1.0
    assert empty_matches()["keypoints0"].shape == (0, 2)


def test_mutual_nearest_neighbour_variant_keeps_the_ratio_matches(warped_pair):
    """``with_ratio(1.0)`` (used for loop verification) drops only the ratio test: every ratio-test match
    is among its matches, the original matcher is unchanged."""
    img0, img1 = warped_pair
    orb = get_matcher("orb")
    loose = orb.with_ratio(1.0)
    assert orb.ratio == 0.8 and loose.ratio == 1.0
    strict, mutual = orb.match(img0, img1), loose.match(img0, img1)
    assert len(mutual["keypoints0"]) > len(strict["keypoints0"])
    pairs = {tuple(np.r_[a, b].round(3)) for a, b in zip(mutual["keypoints0"], mutual["keypoints1"])}
    assert all(tuple(np.r_[a, b].round(3)) in pairs for a, b in zip(strict["keypoints0"], strict["keypoints1"]))


def test_a_keyframe_matched_against_many_frames_is_detected_once(warped_pair):
    """ORB keeps the last two images' detections: the same matches as a fresh matcher, one detection fewer."""
    img0, img1 = warped_pair
    img2 = np.roll(img1, 3, axis=1)
    cached = get_matcher("orb")
    calls = []
    detect = cached.detector.detectAndCompute
    cached.detector = type("Counting", (), {"detectAndCompute": lambda self, *a: calls.append(1) or detect(*a)})()
    a, b = cached.match(img0, img1), cached.match(img0, img2)
    assert len(calls) == 3  # img0 once, img1, img2
    for out, other in ((a, img1), (b, img2)):
        ref = get_matcher("orb").match(img0, other)
        assert len(ref["keypoints0"]) > 50 and all(np.array_equal(out[k], ref[k]) for k in ref)
