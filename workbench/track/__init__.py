"""Tracking a moving receiver: a multi-hypothesis constant-velocity filter over the locator.

``Tracker(measurer, TrackOptions(...)).update(capture, seq=...)`` returns a
:class:`TrackUpdate` per capture; :func:`smooth` gives the forward-backward
smoothed track of a recording; :class:`LocatorMeasurer` measures captures with
the locator's stages (a local search about each prediction, the full search as
the fallback).
"""

from .hypotheses import Hypothesis as Hypothesis
from .motion import MotionModel as MotionModel
from .smooth import smooth as smooth
from .tracker import Evidence as Evidence
from .tracker import Fix as Fix
from .tracker import Measurer as Measurer
from .tracker import Tracker as Tracker
from .tracker import TrackOptions as TrackOptions
from .tracker import TrackUpdate as TrackUpdate

__all__ = ["Evidence", "Fix", "Hypothesis", "Measurer", "MotionModel", "Tracker", "TrackOptions",
           "TrackUpdate", "smooth"]
