"""Translations by linear least squares given the rotations."""
import numpy as np

from marvo.pgo.translations import translations_given_rotations


def test_recovers_the_true_translations_when_rotations_are_right(square_graph):
    graph, truth = square_graph
    start = truth.copy()
    start[:, :2] = np.random.default_rng(0).normal(size=(len(truth), 2)) * 5
    start[0, :2] = truth[0, :2]
    out = translations_given_rotations(start, graph.edges, graph.measurements, graph.information)
    np.testing.assert_allclose(out, truth, atol=1e-9)
