"""Test helpers: a capture simulator that is not the project's (:mod:`workbench.testing.foreign`).

Needs the test extras (pyroomacoustics): ``pip install 'workbench[test]'``. Nothing here is
imported by the rest of the package.
"""

from .foreign import (
    BoxObstacle,
    ForeignCapture,
    MeshObstacle,
    Rays,
    Resonator,
    World,
    capture_set,
    furnished_office,
    holder_capture,
    mismatched_office,
    person,
    random_axis_in_cone,
    random_positions,
    random_world,
    tilted,
    walk,
)

__all__ = ["BoxObstacle", "ForeignCapture", "MeshObstacle", "Rays", "Resonator", "World", "capture_set",
           "furnished_office", "holder_capture", "mismatched_office", "person",
           "random_axis_in_cone", "random_positions", "random_world", "tilted", "walk"]
