"""Tracking one person through a sequence."""
from .init import InitSearches
from .locate import PersonLocation, locate_person
from .optimisers import HPSO_PAPER, HPSO_TRACKING, make_optimiser, optimiser_defaults
from .tracker import (FrameResult, LikelihoodConfig, ObserveConfig, Tracker, TrackerConfig)

__all__ = ["FrameResult", "HPSO_PAPER", "HPSO_TRACKING", "InitSearches", "LikelihoodConfig", "ObserveConfig", "PersonLocation",
           "Tracker", "TrackerConfig", "locate_person", "make_optimiser", "optimiser_defaults"]
