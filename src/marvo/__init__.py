"""MARVO: underwater visual-inertial-barometric odometry.

Rooms (see DESIGN.md): physics, io, geometry (ground) < sim, pgo < matching < odometry < eval < cli.
"""
from marvo.errors import MarvoError

__version__ = "0.1.0"
__all__ = ["MarvoError", "__version__"]
