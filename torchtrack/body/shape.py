"""Body shape: the 10 truncated cones and 18 lengths of the Brown/HumanEva model."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

NUM_CONES = 10
NUM_LENGTHS = 18

#: Cone order of the framework.
CONE_NAMES: tuple[str, ...] = (
    "torso", "l_thigh", "l_calf", "r_thigh", "r_calf",
    "l_upper_arm", "l_lower_arm", "r_upper_arm", "r_lower_arm", "head",
)

#: Meaning of each of the 18 lengths (mm); 4, 8, 12 and 16 are unused by the framework.
LENGTH_NAMES: tuple[str, ...] = (
    "torso", "l_hip_offset", "l_thigh", "l_calf", "unused_4",
    "r_hip_offset", "r_thigh", "r_calf", "unused_8",
    "l_clavicle", "l_upper_arm", "l_lower_arm", "unused_12",
    "r_clavicle", "r_upper_arm", "r_lower_arm", "unused_16", "head",
)
_USED_LENGTHS = tuple(i for i, n in enumerate(LENGTH_NAMES) if not n.startswith("unused"))

#: What a human body can be, in the model's terms (the tallest person measured stood 2.72 m;
#: Drillis & Contini proportions give a thigh of 0.245 H = 0.67 m and a torso cone of 0.288 H =
#: 0.78 m there): every used length in (0, 1200] mm, every cone radius in (0, 500] mm (a torso
#: of 1 m across), the cross-section scales in (0, 3].
MAX_LENGTH_MM = 1200.0
MAX_RADIUS_MM = 500.0
MAX_SCALE = 3.0


@dataclass(frozen=True)
class BodyShape:
    """Shape of the cone body model (the framework's ``BodyShapeParameters.txt``).

    Bounded to what a human body can be (:data:`MAX_LENGTH_MM`, :data:`MAX_RADIUS_MM`,
    :data:`MAX_SCALE`); values outside raise ValueError naming the part.

    Attributes:
        limbs: [10, 4] per cone (cone order :data:`CONE_NAMES`): radius at the cone's own origin
            (its proximal end, local z = 0) in mm, radius at its far end in mm, x-scale and
            y-scale of the elliptical cross-section (dimensionless).
        lengths: [18] mm, see :data:`LENGTH_NAMES` (hip offsets, segment and clavicle lengths).
    """

    limbs: torch.Tensor
    lengths: torch.Tensor

    def __post_init__(self):
        limbs = torch.as_tensor(self.limbs, dtype=torch.float64)
        lengths = torch.as_tensor(self.lengths, dtype=torch.float64)
        if limbs.shape != (NUM_CONES, 4):
            raise ValueError(f"BodyShape.limbs: expected [10, 4], got {list(limbs.shape)}")
        if lengths.shape != (NUM_LENGTHS,):
            raise ValueError(f"BodyShape.lengths: expected [18], got {list(lengths.shape)}")
        if not (torch.isfinite(limbs).all() and torch.isfinite(lengths).all()):
            raise ValueError("BodyShape: limbs and lengths must be finite")
        bad = [CONE_NAMES[i] for i in range(NUM_CONES) if (limbs[i, :2] <= 0).any()]
        if bad:
            raise ValueError(f"BodyShape.limbs: radii must be > 0 mm, not for {bad}")
        bad = [CONE_NAMES[i] for i in range(NUM_CONES) if (limbs[i, 2:] <= 0).any()]
        if bad:
            raise ValueError(f"BodyShape.limbs: x/y scales must be > 0, not for {bad}")
        bad = [LENGTH_NAMES[i] for i in _USED_LENGTHS if lengths[i] <= 0]
        if bad:
            raise ValueError(f"BodyShape.lengths: lengths must be > 0 mm, not for {bad}")
        bad = {LENGTH_NAMES[i]: float(lengths[i]) for i in _USED_LENGTHS if lengths[i] > MAX_LENGTH_MM}
        if bad:
            raise ValueError(f"BodyShape.lengths: expected at most {MAX_LENGTH_MM:g} mm (a human body), got {bad}")
        bad = {CONE_NAMES[i]: limbs[i, :2].tolist() for i in range(NUM_CONES) if (limbs[i, :2] > MAX_RADIUS_MM).any()}
        if bad:
            raise ValueError(f"BodyShape.limbs: expected radii of at most {MAX_RADIUS_MM:g} mm (a human body), got {bad}")
        bad = {CONE_NAMES[i]: limbs[i, 2:].tolist() for i in range(NUM_CONES) if (limbs[i, 2:] > MAX_SCALE).any()}
        if bad:
            raise ValueError(f"BodyShape.limbs: expected x/y scales of at most {MAX_SCALE:g}, got {bad}")
        object.__setattr__(self, "limbs", limbs)
        object.__setattr__(self, "lengths", lengths)

    # ------------------------------------------------------------------ io
    @classmethod
    def from_file(cls, path: str | Path) -> "BodyShape":
        """Read a ``BodyShapeParameters.txt``: 40 limb values row by row, then 18 lengths."""
        path = Path(path)
        try:
            values = np.array(path.read_text().split(), dtype=np.float64)
        except FileNotFoundError:
            raise FileNotFoundError(f"body shape file not found: {path}") from None
        except ValueError as err:
            raise ValueError(f"{path}: expected 58 numbers, could not parse: {err}") from None
        if values.size != NUM_CONES * 4 + NUM_LENGTHS:
            raise ValueError(f"{path}: expected 58 numbers (10x4 limbs + 18 lengths), got {values.size}")
        return cls(torch.from_numpy(values[:40].reshape(10, 4).copy()),
                   torch.from_numpy(values[40:].copy()))

    def to_file(self, path: str | Path) -> None:
        """Write in the framework's layout (one number per line, CRLF, 12 decimals)."""
        values = list(self.limbs.reshape(-1).tolist()) + list(self.lengths.tolist())
        Path(path).write_bytes("".join(f"{v:.12f}\r\n" for v in values).encode())

    # ------------------------------------------------------------- defaults
    @classmethod
    def default(cls, stature_mm: float = 1750.0) -> "BodyShape":
        """A typical adult of the given stature.

        Segment lengths are the Drillis & Contini proportions of stature H as tabulated in
        D. A. Winter, *Biomechanics and Motor Control of Human Movement* (4th ed., Fig. 4.1):
        thigh 0.245 H, shank 0.246 H (knee to ankle), upper arm 0.186 H, forearm 0.146 H
        (elbow to wrist), hip-to-shoulder height 0.288 H (the model's torso cone, pelvis to
        neck base), neck base to head top 0.182 H, shoulder width 0.259 H (clavicle = half of it)
        and hip-joint spacing 0.100 H (half of it each side). Radii are typical adult limb
        girths (circumference / 2 pi) and the torso's elliptical section (depth/width 0.72) is
        that of the Brown/HumanEva subject models.
        """
        h = float(stature_mm)
        lengths = torch.zeros(NUM_LENGTHS, dtype=torch.float64)
        lengths[0] = 0.288 * h
        lengths[1] = lengths[5] = 0.050 * h
        lengths[2] = lengths[6] = 0.245 * h
        lengths[3] = lengths[7] = 0.246 * h
        lengths[9] = lengths[13] = 0.1295 * h
        lengths[10] = lengths[14] = 0.186 * h
        lengths[11] = lengths[15] = 0.146 * h
        lengths[17] = 0.182 * h
        s = h / 1750.0
        limbs = torch.tensor([
            [150.0, 140.0, 0.72, 1.0],   # torso: hip width ~ 300 mm, chest ~ 280 mm
            [85.0, 60.0, 1.0, 1.0],      # thigh: girth ~ 530 mm at the top, ~ 380 above the knee
            [58.0, 40.0, 1.0, 1.0],      # calf
            [85.0, 60.0, 1.0, 1.0],
            [58.0, 40.0, 1.0, 1.0],
            [50.0, 40.0, 1.0, 1.0],      # upper arm
            [40.0, 30.0, 1.0, 1.0],      # forearm
            [50.0, 40.0, 1.0, 1.0],
            [40.0, 30.0, 1.0, 1.0],
            [85.0, 90.0, 0.9, 0.8],      # head and neck
        ], dtype=torch.float64)
        limbs[:, :2] *= s
        return cls(limbs, lengths)

    # ------------------------------------------------------------ accessors
    @property
    def cone_lengths(self) -> torch.Tensor:
        """[10] signed cone lengths in mm (negative for the 4 arm cones, which extend along -z)."""
        L = self.lengths
        return torch.stack([L[0], L[2], L[3], L[6], L[7], -L[10], -L[11], -L[14], -L[15], L[17]])

    @property
    def leg_mm(self) -> float:
        """Length of the longer leg, thigh plus calf (hip to ankle, straight), in mm."""
        L = self.lengths
        return float(max(L[2] + L[3], L[6] + L[7]))

    @property
    def radii(self) -> torch.Tensor:
        """[10, 2] (radius at the cone origin, radius at its far end) in mm."""
        return self.limbs[:, :2]

    @property
    def scales(self) -> torch.Tensor:
        """[10, 2] (x-scale, y-scale) of each cone's cross-section."""
        return self.limbs[:, 2:]

    def __eq__(self, other) -> bool:
        return (isinstance(other, BodyShape) and torch.equal(self.limbs, other.limbs)
                and torch.equal(self.lengths, other.lengths))

    __hash__ = None
