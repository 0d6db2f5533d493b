"""Baselines: the DBoW2 vocabulary file, frame-to-frame ORB VO, and ORB-SLAM3 (when its wheel is there)."""
import numpy as np
import pytest
import torch

from marvo.cli import main
from marvo.errors import MarvoError
from marvo.eval.orb_vo import run_orb_vo
from marvo.eval.trajectory import evaluate_files
from marvo.eval.vocabulary import build_vocabulary, kmedians_binary, read_vocabulary
from marvo.io.trajectory import read_tum

from odometry.planar_dive import write_dive

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def dive(tmp_path_factory):
    return write_dive(tmp_path_factory.mktemp("dive") / "seq", seconds=6.0)


def test_binary_kmedians_separates_two_clusters():
    rng = np.random.default_rng(0)
    a = rng.random(256) < 0.5
    b = ~a
    flips = lambda c, n: c ^ (rng.random((n, 256)) < 0.05)  # noqa: E731
    bits = np.vstack([flips(a, 50), flips(b, 50)])
    centres, labels = kmedians_binary(bits, 2, rng)
    assert len(set(labels[:50])) == 1 and len(set(labels[50:])) == 1 and labels[0] != labels[50]
    assert {tuple(c) for c in centres} == {tuple(a), tuple(b)}


@pytest.fixture(scope="module")
def vocabulary(dive, tmp_path_factory):
    out = tmp_path_factory.mktemp("voc") / "ORBvoc.txt"
    assert main(["vocab", str(dive), "--out", str(out), "--k", "5", "--levels", "3"]) == 0
    return out


def test_vocab_command_writes_a_dbow2_tree(vocabulary):
    (k, L, scoring, weighting), nodes = read_vocabulary(vocabulary)
    assert (k, L, scoring, weighting) == (5, 3, 0, 0)
    parents = [p for p, *_ in nodes]
    assert parents == sorted(parents)  # breadth-first: parents never decrease
    children = np.bincount(parents, minlength=len(nodes) + 1)
    assert children.max() <= 5 and children[0] >= 2
    leaves = [n for n in nodes if n[1]]
    assert leaves and all(w >= 0 for *_, w in leaves) and all(w == 0 for _, leaf, _, w in nodes if not leaf)


def test_vocabulary_rejects_bad_files_and_arguments(tmp_path):
    (tmp_path / "v.txt").write_text("10 4 0 0\n0 1 1 2 3\n")
    with pytest.raises(MarvoError, match="v.txt:2"):
        read_vocabulary(tmp_path / "v.txt")
    with pytest.raises(MarvoError, match="--k"):
        build_vocabulary(np.zeros((4, 32), np.uint8), np.zeros(4, int), k=1)


def test_orb_vo_gives_a_pose_per_frame_up_to_scale(dive, tmp_path):
    info = run_orb_vo(dive, tmp_path / "orbvo.tum")
    t, xyz, _ = read_tum(tmp_path / "orbvo.tum")
    assert len(t) == info["frames"] == 60 and np.all(np.isfinite(xyz))
    m = evaluate_files(tmp_path / "orbvo.tum", dive, "sim3")
    assert m["ate_sim3_m"] < 0.3 * m["path_length_m"]


def test_orbslam3_runs_with_a_built_vocabulary(dive, vocabulary, tmp_path):
    pytest.importorskip("pyorbslam3")
    from marvo.eval.orbslam import run_orbslam3

    info = run_orbslam3(dive, tmp_path / "orbslam.tum", vocabulary)
    t, xyz, _ = read_tum(tmp_path / "orbslam.tum")
    assert len(t) == 60 and np.all(np.isfinite(xyz))
    assert info["tracked_frames"] > 20
    with pytest.raises(MarvoError, match="vocabulary"):
        run_orbslam3(dive, tmp_path / "x.tum", tmp_path / "missing.txt")
