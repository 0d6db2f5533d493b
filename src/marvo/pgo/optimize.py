"""``marvo pgo optimize``: every optimisation method on planar and SE(3) graphs, and the default.

Methods (F is g2o's chi2 = 2 x GTSAM error):
- ``gn``, ``lm``: GTSAM Gauss-Newton / Levenberg-Marquardt from the file's initial guess.
- ``lago+lm``: GTSAM LAGO initialisation, then LM.
- ``chordal+lm``: GTSAM's chordal rotation relaxation (``InitializePose3``), LM on the rotations alone,
  translations by linear least squares, then LM.
- ``shonan+lm``: GTSAM Shonan averaging of the rotations from its seeded random start (certifiable),
  translations by linear least squares, then LM.
- ``rl+lm``: the shipped agent refines the rotations of the initial guess (MARVO, Sec. 6), translations
  by linear least squares, then LM.
- ``default`` (docs/pgo.md, "The default"): the chordal rotations, then Shonan's certificate at them: LM
  from them when it passes, Shonan's staircase from them (then LM) only when it fails; LM from the guess
  only when the guess starts below that global start; RL+LM only on graphs of at most ``DEFAULT_RL_MAX_POSES`` poses
  whose guess leaves a rotation to correct (OC over ``RL_MIN_OC``).
  The lowest F wins; ``stages`` says what each stage cost and gave, ``winner`` which stage did the work.
SE(3) graphs: ``gn``, ``lm``, ``chordal+lm``, ``shonan+lm`` (ShonanAveraging3) and ``default`` run on
SE(3); ``lago+lm`` and ``rl+lm`` run on the SE(2) projection (lift.py), are lifted back with each pose's
roll, pitch and z, then LM on SE(3).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from marvo.errors import MarvoError
from marvo.io.posegraph import PoseGraph2D, PoseGraph3D
from marvo.pgo import solvers
from marvo.pgo.lift import lift_to_se3, project_to_se2

METHODS = ("gn", "lm", "lago+lm", "chordal+lm", "shonan+lm", "rl+lm", "default")
DEFAULT_RL_STEPS = 200
#: the default runs the agent on graphs up to this size (the pipeline's keyframe graphs): 200 steps took
#: 1.5 s at 100 poses and 2.3 s at 989 (FR079), 6.3 s at 3500 (M3500), more than the rest of the default
#: together, and RL+LM never ended lowest on a benchmark graph (docs/pgo.md)
DEFAULT_RL_MAX_POSES = 1000
#: the default skips the agent when the guess's orientation cost (OC, Eq. 10; OC_log is zero with it) is below
#: this: it moves only rotations, so on a graph whose rotations already meet every edge it returns its input
#: (the pipeline's graphs until loops measure rotation, issue 12), after 2-3 s of start-up and rollout
RL_MIN_OC = 1e-9


@dataclass
class OptimizeResult:
    """Optimised poses with their cost F, the method, wall time and the F of every candidate tried."""

    poses: np.ndarray
    cost: float
    method: str
    seconds: float
    candidates: dict = field(default_factory=dict)
    #: the RL stage's rollout (``rl_refine_rotations`` without its angles: OC_log at its start and best,
    #: steps), when the method ran one
    rl: dict | None = None
    #: an SE(3) graph's planar stage: the F of each candidate on the SE(2) projection
    planar_candidates: dict = field(default_factory=dict)
    #: the default's stages in the order run: name -> {"seconds": wall time, and what it gave: "F" of a
    #: candidate, "min_eig" and "passed" of the certificate, "skipped": why a stage did not run}
    stages: dict = field(default_factory=dict)
    #: the candidate that won (the default's stage that did the work)
    winner: str | None = None


def _shonan_then_lm(graph: PoseGraph2D, initial_theta=None) -> np.ndarray:
    theta, _ = solvers.shonan_rotations_2d(graph, initial_theta)
    return solvers.lm_2d(graph, solvers.poses_from_rotations_2d(graph, theta))


def _nothing_to_correct(graph: PoseGraph2D) -> str | None:
    """Why the default's RL stage need not run on ``graph``, or None."""
    from marvo.pgo.se2 import orientation_cost

    oc = orientation_cost(graph.poses[:, 2], graph.edges, graph.measurements[:, 2])
    return f"OC {oc:.1e} at the guess: no rotation for the agent to correct" if oc < RL_MIN_OC else None


def _rl_then_lm(graph: PoseGraph2D, rl_options: dict | None = None) -> tuple[np.ndarray, dict]:
    """LM from the agent's rotations; also the rollout's OC_log figures."""
    from marvo.pgo.policy import rl_refine_rotations

    refined = rl_refine_rotations(graph, **(rl_options or {}))
    poses = solvers.lm_2d(graph, solvers.poses_from_rotations_2d(graph, refined["theta"]))
    return poses, {k: v for k, v in refined.items() if k != "theta"}


class _Stages:
    """Times each stage of the default and keeps its candidates."""

    def __init__(self, cost):
        self.cost, self.stages, self.poses = cost, {}, {}
        self._t = time.perf_counter()

    def done(self, name: str, poses=None, **info):
        now = time.perf_counter()
        entry = {"seconds": round(now - self._t, 3), **info}
        if poses is not None:
            self.poses[name] = poses
            entry["F"] = self.cost(poses)
        self.stages[name] = entry
        self._t = time.perf_counter()  # the F above is bookkeeping, not the stage's cost

    def skip(self, name: str, why: str):
        self.stages[name] = {"seconds": 0.0, "skipped": why}

    def candidates(self) -> dict:
        return {k: self.stages[k]["F"] for k in self.poses}

    def winner(self) -> str:
        c = self.candidates()
        return min(c, key=c.get)


def _default(graph, stages: _Stages, chordal, certify, shonan, from_rotations, lm, guess_cost, rl_stage):
    """The default's rule, shared by SE(2) and SE(3) (docs/pgo.md, "The default")."""
    rotations = chordal(graph)
    stages.done("chordal rotations")
    try:
        min_eig, note = certify(graph, rotations), None
    except RuntimeError as e:  # GTSAM's eigensolver on a degenerate graph: treated as not certified
        min_eig, note = None, str(e).splitlines()[0]
    passed = min_eig is not None and min_eig >= -solvers.CERTIFICATE_TOLERANCE
    stages.done("certificate", min_eig=min_eig, passed=passed, **({"error": note} if note else {}))
    start = None
    if passed:
        stages.skip("shonan(chordal)+lm", "certificate passed")
    else:
        try:
            certified, eig = shonan(graph, rotations)
            start = from_rotations(graph, certified)
            stages.done("shonan(chordal)+lm", lm(graph, start), min_eig=eig)
            stages.skip("chordal+lm", "certificate failed: Shonan's rotations replace the chordal ones")
        except MarvoError as e:
            stages.done("shonan(chordal)+lm", error=str(e))
    if start is None:
        start = from_rotations(graph, rotations)
        stages.done("chordal+lm", lm(graph, start))
    start_cost, g0 = stages.cost(start), guess_cost()
    if g0 < start_cost:
        stages.done("lm", lm(graph, None))
    else:
        stages.skip("lm", f"the guess starts higher (F {g0:.6g}) than the global start ({start_cost:.6g})")
    if graph.num_poses <= DEFAULT_RL_MAX_POSES:
        return rl_stage()
    stages.skip("rl+lm", f"{graph.num_poses} poses > {DEFAULT_RL_MAX_POSES}")
    return None


def optimize_pose_graph_2d(graph: PoseGraph2D, method: str = "default", rl_options: dict | None = None) -> OptimizeResult:
    """Optimise a planar graph with one of ``METHODS``; ``rl_options`` go to ``rl_refine_rotations``."""
    if method not in METHODS:
        raise MarvoError(f"--method {method!r}: choose one of {', '.join(METHODS)}")
    t0 = time.perf_counter()
    cost = lambda p: solvers.chi2_2d(graph, p)  # noqa: E731
    rl, candidates, stage_log, winner = None, {}, {}, None
    if method == "gn":
        poses = solvers.gn_2d(graph)
    elif method == "lm":
        poses = solvers.lm_2d(graph)
    elif method == "lago+lm":
        poses = solvers.lm_2d(graph, solvers.lago_2d(graph))
    elif method == "chordal+lm":
        poses = solvers.lm_2d(graph, solvers.poses_from_rotations_2d(graph, _chordal_2d(graph)))
    elif method == "shonan+lm":
        poses = _shonan_then_lm(graph)
    elif method == "rl+lm":
        poses, rl = _rl_then_lm(graph, rl_options)
    else:
        stages = _Stages(cost)

        def rl_stage():
            why = _nothing_to_correct(graph)
            if why:
                return stages.skip("rl+lm", why)
            poses_rl, info = _rl_then_lm(graph, {"steps": DEFAULT_RL_STEPS, **(rl_options or {})})
            stages.done("rl+lm", poses_rl)
            return info

        rl = _default(graph, stages, _chordal_2d, solvers.rotation_certificate_2d, solvers.shonan_rotations_2d,
                      solvers.poses_from_rotations_2d, solvers.lm_2d, lambda: solvers.chi2_2d(graph), rl_stage)
        candidates, stage_log, winner = stages.candidates(), stages.stages, stages.winner()
        poses = stages.poses[winner]
    return OptimizeResult(poses, cost(poses), method, time.perf_counter() - t0, candidates, rl,
                          stages=stage_log, winner=winner)


def _chordal_2d(graph: PoseGraph2D) -> np.ndarray:
    """Chordal angles, then LM on the rotations alone (a stationary point for the certificate)."""
    return solvers.refine_rotations_2d(graph, solvers.chordal_rotations_2d(graph))


def _chordal_3d(graph: PoseGraph3D) -> np.ndarray:
    return solvers.refine_rotations_3d(graph, solvers.chordal_rotations_3d(graph))


def optimize_pose_graph_3d(graph: PoseGraph3D, method: str = "default", rl_options: dict | None = None,
                           extra=None) -> PoseGraph3D:
    """The SE(3) graph with optimised poses (for the odometry back end); see ``optimize_3d``."""
    return graph.with_poses(optimize_3d(graph, method, rl_options, extra).poses)


def optimize_3d(graph: PoseGraph3D, method: str = "default", rl_options: dict | None = None,
                extra=None) -> OptimizeResult:
    """Optimise an SE(3) graph (module docstring: which methods run on SE(3) and which on its projection).

    ``extra`` (a ``gtsam.NonlinearFactorGraph`` on the same keys, e.g. depth factors) joins every SE(3)
    LM and the cost that picks the candidate; the rotation stages and the planar stage see only the edges.
    """
    if method not in METHODS:
        raise MarvoError(f"--method {method!r}: choose one of {', '.join(METHODS)}")
    t0 = time.perf_counter()
    cost = lambda p: solvers.chi2_3d(graph, p, extra)  # noqa: E731
    lm = lambda g, p: solvers.lm_3d(g, p, extra=extra)  # noqa: E731

    def planar(name: str, options=None, projected: PoseGraph2D | None = None):
        result = optimize_pose_graph_2d(project_to_se2(graph) if projected is None else projected, name, options)
        return lm(graph, lift_to_se3(graph, result.poses)), result

    if method in ("lm", "gn"):
        poses = lm(graph, None) if method == "lm" else solvers.gn_3d(graph, extra=extra)
        return OptimizeResult(poses, cost(poses), method, time.perf_counter() - t0)
    if method == "chordal+lm":
        poses = lm(graph, solvers.poses_from_rotations_3d(graph, _chordal_3d(graph)))
        return OptimizeResult(poses, cost(poses), method, time.perf_counter() - t0)
    if method == "shonan+lm":
        rotations, _ = solvers.shonan_rotations_3d(graph)
        poses = lm(graph, solvers.poses_from_rotations_3d(graph, rotations))
        return OptimizeResult(poses, cost(poses), method, time.perf_counter() - t0)
    if method != "default":
        poses, result = planar(method, rl_options)
        name = f"{method} (SE(2)) + lift + lm"
        return OptimizeResult(poses, cost(poses), method, time.perf_counter() - t0, {name: cost(poses)},
                              result.rl, result.candidates)
    stages = _Stages(cost)
    planar_candidates = {}

    def rl_stage():
        projected = project_to_se2(graph)
        why = _nothing_to_correct(projected)
        if why:
            return stages.skip("rl+lm", why)
        poses_rl, result = planar("rl+lm", {"steps": DEFAULT_RL_STEPS, **(rl_options or {})}, projected)
        stages.done("rl+lm", poses_rl)
        planar_candidates["rl+lm"] = result.cost
        return result.rl

    rl = _default(graph, stages, _chordal_3d, solvers.rotation_certificate_3d, solvers.shonan_rotations_3d,
                  solvers.poses_from_rotations_3d, lm, lambda: cost(graph.poses), rl_stage)
    winner = stages.winner()
    poses = stages.poses[winner]
    return OptimizeResult(poses, cost(poses), method, time.perf_counter() - t0, stages.candidates(), rl,
                          planar_candidates, stages.stages, winner)
