"""The signature-matching locator (paper section 4). This file is the public API."""

from .locate import METRICS as METRICS
from .locate import LocateOptions as LocateOptions
from .locate import LocateResult as LocateResult
from .locate import Locator as Locator
from .locate import MatchContext as MatchContext
from .locate import locate as locate
from .schedule import RefineSchedule as RefineSchedule
