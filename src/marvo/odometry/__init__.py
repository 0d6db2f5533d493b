"""odometry: the keyframe visual-inertial-barometric estimator (``Odometry``), its settings
(``OdometryConfig``) and ``marvo run`` (``pipeline.run_sequence``)."""
from marvo.odometry.config import OdometryConfig
from marvo.odometry.estimator import Estimate, Odometry, OdometryResult

__all__ = ["Estimate", "Odometry", "OdometryConfig", "OdometryResult"]
