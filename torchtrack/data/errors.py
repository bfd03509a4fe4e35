"""Errors raised by the sequence readers and writer."""
from __future__ import annotations

__all__ = ["FrameIndexError", "SequenceError"]


class SequenceError(ValueError):
    """A sequence folder, file or request is not what the reader expects.

    The message names the file (or folder) and says what was expected and what was found.
    """


class FrameIndexError(SequenceError, IndexError):
    """A frame index outside the sequence (also an IndexError, so ``for`` loops and ``except
    IndexError`` see it as such)."""
