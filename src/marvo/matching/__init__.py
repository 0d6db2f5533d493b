"""Feature matching: the ``Matcher`` interface, classical and pretrained baselines, and the PARA-LoFTR
matcher of the paper's Sec. 4 with its supervision, losses and training.

``get_matcher(name)`` returns a matcher whose ``match(img0, img1)`` gives ``keypoints0 (N, 2)``,
``keypoints1 (N, 2)`` and ``confidence (N,)`` in the input images' pixels.
"""
from marvo.matching.base import Matcher, empty_matches
from marvo.matching.registry import DEFAULT_MATCHER, get_matcher, list_matchers

__all__ = ["DEFAULT_MATCHER", "Matcher", "empty_matches", "get_matcher", "list_matchers"]
