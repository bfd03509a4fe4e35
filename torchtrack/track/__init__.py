"""Tracking one person through a sequence."""
from .locate import PersonLocation, locate_person
from .tracker import (FrameResult, LikelihoodConfig, ObserveConfig, Tracker, TrackerConfig)

__all__ = ["FrameResult", "LikelihoodConfig", "ObserveConfig", "PersonLocation", "Tracker",
           "TrackerConfig", "locate_person"]
