"""Matchers by name. Factories import lazily so that ``orb`` never pays for torch or the baselines."""
from __future__ import annotations

from typing import Callable

from marvo.errors import MarvoError
from marvo.matching.base import Matcher

DEFAULT_MATCHER = "marvo"


def _orb(**kw) -> Matcher:
    from marvo.matching.classical import ORBMatcher

    return ORBMatcher(**kw)


def _sift(**kw) -> Matcher:
    from marvo.matching.classical import SIFTMatcher

    return SIFTMatcher(**kw)


def _learned(model: str) -> Callable[..., Matcher]:
    def make(**kw) -> Matcher:
        from marvo.matching.learned import LearnedMatcher

        return LearnedMatcher.from_shipped(model, **kw)

    return make


def _xfeat(**kw) -> Matcher:
    from marvo.matching.pretrained import XFeatMatcher

    return XFeatMatcher(**kw)


def _xfeat_lg(**kw) -> Matcher:
    from marvo.matching.pretrained import XFeatLightGlueMatcher

    return XFeatLightGlueMatcher(**kw)


MATCHERS: dict[str, Callable[..., Matcher]] = {
    "orb": _orb,
    "sift": _sift,
    "loftr": _learned("loftr"),
    "marvo": _learned("marvo"),
    "marvo-nophys": _learned("marvo-nophys"),
    "xfeat": _xfeat,
    "xfeat-lg": _xfeat_lg,
}


def list_matchers() -> list[str]:
    """Every registered matcher name (``xfeat``, ``xfeat-lg`` need the optional ``baselines`` extra)."""
    return list(MATCHERS)


def get_matcher(name: str | None = None, **options) -> Matcher:
    """The matcher called ``name`` (default ``marvo``); unknown names raise ``MarvoError``."""
    name = DEFAULT_MATCHER if name is None else name.lower()
    if name not in MATCHERS:
        raise MarvoError(f"unknown matcher {name!r}; use one of {', '.join(MATCHERS)}")
    matcher = MATCHERS[name](**options)
    matcher.name = name
    return matcher
