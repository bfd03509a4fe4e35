"""Multi-view sequences: frames, readers of the supported layouts and the writer of our own.

    >>> from torchtrack.data import load_sequence
    >>> seq = load_sequence("../shared/data/golden/brown_layout")   # doctest: +SKIP
    >>> frame = seq[0].to(device)          # images [V, C, H, W] in [0, 1], masks or None
"""
from torchtrack.data.errors import FrameIndexError, SequenceError
from torchtrack.data.frame import Frame
from torchtrack.data.sequence import Sequence, load_sequence
from torchtrack.data.writer import SequenceWriter

__all__ = ["Frame", "FrameIndexError", "Sequence", "SequenceError", "SequenceWriter",
           "load_sequence"]
