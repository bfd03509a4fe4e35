"""Mapping a source skeleton's joints to torchtrack's 15 evaluation joints.

Names are matched case-insensitively after stripping a namespace (`mixamorig:`, anything up
to the last ':'), a `Bip01`-style prefix, and a side marker. Sides are recognised as a prefix
(`Left`, `Right`, `Left_`, `L_`, `l_`, `L.`, `Bip01 L `, or a single `l`/`r` followed by an
upper-case letter as in `lShldr`) or a suffix (`_L`, `.L`, `_l`, ` L`, `_Left`), or, in lower-case CMU ASF names (`lhumerus`,
`rfemur`, `lhand`), a bare `l`/`r` before a known part name. The remaining
"core" name (lower case, separators removed) is looked up per evaluation joint, best first:

- shoulder (upper-arm origin): upperarm, arm, uparm, shldr, humerus; then `shoulder`, but
  `shoulder` only where none of the former exists (CMU cgspeed and Mixamo call the clavicle
  LeftShoulder and the upper arm LeftArm; the CMU 3ds Max release and DeepMimic call the upper
  arm's origin LeftShoulder and the clavicle LeftCollar);
- elbow: forearm, lowerarm, lowarm, elbow, radius;   wrist: wrist, hand;
- hip: upleg, upperleg, thigh, hip, femur (never `hipjoint`, the zero-length CMU root link);
- knee: leg, lowerleg, lowleg, knee, shin, calf, tibia;   ankle: ankle, foot;
- pelvis (no side): pelvis, hips, hip, root, then the nearest common ancestor of both hips;
- head: head;  head top: headtop, headtopend, headend, headnub, headsite, top.

Derived joints (where `joint_map` does not name them):
- thorax is the neck base between the shoulders: of the head's ancestors (the head included,
  the pelvis excluded) the point whose median distance over the motion to the midpoint of
  the two shoulders is least. This picks `Neck1` in CMU cgspeed files, `Neck` in the CMU
  3ds Max release and in Mixamo, `neck` in DeepMimic and `head` in the AMP humanoid (whose
  `head` body starts at the neck base), all at shoulder height. In the Brown model the thorax
  is the base of the head cone, which sits there.
- head top is a head-top point found by name, else the head's only child (a BVH End Site),
  else the head's child named *end*/*top*/*nub*; where none exists or it lies less than 1 mm
  from the head, it is extrapolated as head + `head_top_factor` * (head - thorax) with
  `head_top_factor` = 1.0 by default (in the CMU skeleton the head joint lies about midway
  between the neck base and the head's End Site).
"""
from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Mapping, Sequence

import torch

from .motion import EVAL_JOINTS

_SIDED = {
    "shoulder": (("upperarm", "arm", "uparm", "shldr", "humerus"), ("shoulder",)),
    "elbow": (("forearm", "lowerarm", "lowarm", "elbow", "radius"),),
    "wrist": (("wrist", "hand"),),
    "hip": (("upleg", "upperleg", "thigh", "hip", "femur"),),
    "knee": (("leg", "lowerleg", "lowleg", "knee", "shin", "calf", "tibia"),),
    "ankle": (("ankle", "foot"),),
}
_KNOWN_SIDED_CORES = frozenset(
    [c for tiers in _SIDED.values() for tier in tiers for c in tier]
    + ["collar", "clavicle", "clav", "hipjoint", "toe", "toes", "toebase", "fingers", "thumb"]
)
_PELVIS = ("pelvis", "hips", "hip", "root")
_HEAD = ("head",)
_HEAD_TOP = ("headtop", "headtopend", "headend", "headnub", "headsite", "headendsite", "top")

_PREFIX_SIDE = re.compile(r"^(left|right|l|r)(?:[_\.\s-]+|(?=[A-Z]))(.+)$", re.IGNORECASE)
_PREFIX_WORD = re.compile(r"^(left|right)(.+)$", re.IGNORECASE)
_SUFFIX_SIDE = re.compile(r"^(.+?)[_\.\s-]+(left|right|l|r)$", re.IGNORECASE)
_SUFFIX_WORD = re.compile(r"^(.+?)(left|right)$", re.IGNORECASE)


def split_side(name: str) -> tuple[str | None, str]:
    """(side, core) of a joint name: side "l", "r" or None; core lower case, no separators.

    >>> split_side("mixamorig:LeftForeArm")
    ('l', 'forearm')
    >>> split_side("UpperArm_R")
    ('r', 'upperarm')
    >>> split_side("Bip01 L Thigh")
    ('l', 'thigh')
    """
    n = name.strip()
    n = n.rsplit(":", 1)[-1]
    n = re.sub(r"^bip\d*[\s_]+", "", n, flags=re.IGNORECASE)
    side = None
    m = _PREFIX_SIDE.match(n)
    # a bare l/r prefix needs an upper-case letter or a separator after it ("lShldr", "l_knee")
    if m and not (len(m.group(1)) == 1 and m.group(2)[:1].islower() and n[1:2].isalpha()):
        side, n = m.group(1), m.group(2)
    elif (m := _PREFIX_WORD.match(n)) is not None:
        side, n = m.group(1), m.group(2)
    elif (m := _SUFFIX_SIDE.match(n)) is not None:
        n, side = m.group(1), m.group(2)
    elif (m := _SUFFIX_WORD.match(n)) is not None and len(m.group(1)) > 1:
        n, side = m.group(1), m.group(2)
    core = re.sub(r"[\s_\.\-]+", "", n).lower()
    if side is None and core[:1] in ("l", "r") and core[1:] in _KNOWN_SIDED_CORES:
        side, core = core[0], core[1:]  # CMU ASF style: lhumerus, rfemur, lhand
    return (None if side is None else side[0].lower()), core


@dataclass(frozen=True)
class JointMatch:
    """Which source joints give the evaluation joints, found by name.

    Attributes:
        sources: 15 indices into the source names (EVAL_JOINTS order), None where the joint is
            derived from others (thorax, head top) or was not found.
        head: index of the head joint, or None.
    """

    sources: tuple[int | None, ...]
    head: int | None

    def source(self, joint: str) -> int | None:
        return self.sources[EVAL_JOINTS.index(joint)]


def match_joints(names: Sequence[str], parents: Sequence[int] | None = None,
                 joint_map: Mapping[str, str] | None = None) -> JointMatch:
    """Find the evaluation joints among `names` (see the module docstring for the rules).

    Args:
        names: K source joint names.
        parents: K parent indices (-1 for a root); needed for the pelvis fallback (the
            nearest common ancestor of both hips) and the head's End Site; may be None.
        joint_map: explicit {evaluation joint (or "head"): source name} overrides.

    Returns:
        A JointMatch. Joints not found stay None; `map_to_eval_joints` raises for those.
    """
    names = list(names)
    joint_map = dict(joint_map or {})
    for key, value in joint_map.items():
        if key not in EVAL_JOINTS and key != "head":
            raise ValueError(f"joint_map key {key!r} is not an evaluation joint; "
                             f"expected one of {EVAL_JOINTS + ('head',)}")
        if value not in names:
            raise ValueError(f"joint_map[{key!r}] = {value!r} is not a joint of this skeleton; "
                             f"available names: {names}")
    split = [split_side(n) for n in names]

    def find(side: str | None, tiers: Sequence[Sequence[str]]) -> int | None:
        for tier in tiers:
            for core in tier:
                for i, (s, c) in enumerate(split):
                    if s == side and c == core:
                        return i
        return None

    found: dict[str, int | None] = {}
    for side in ("l", "r"):
        for part, tiers in _SIDED.items():
            found[f"{side}_{part}"] = find(side, tiers)
    found["pelvis"] = find(None, (_PELVIS,))
    head = find(None, (_HEAD,))
    found["head_top"] = find(None, (_HEAD_TOP,))
    found["thorax"] = None
    for key, value in joint_map.items():
        if key == "head":
            head = names.index(value)
        else:
            found[key] = names.index(value)
    if found["pelvis"] is None and parents is not None and "pelvis" not in joint_map:
        found["pelvis"] = _common_ancestor(parents, found["l_hip"], found["r_hip"])
    if found["head_top"] is None and head is not None and parents is not None:
        children = [i for i, p in enumerate(parents) if p == head]
        if len(children) == 1:
            found["head_top"] = children[0]
        else:
            tagged = [i for i in children if any(t in split[i][1] for t in ("end", "top", "nub"))]
            found["head_top"] = tagged[0] if tagged else None
    return JointMatch(tuple(found[j] for j in EVAL_JOINTS), head)


def map_to_eval_joints(names: Sequence[str], parents: Sequence[int], positions: torch.Tensor,
                       joint_map: Mapping[str, str] | None = None,
                       head_top_factor: float = 1.0) -> torch.Tensor:
    """The 15 evaluation joints of a skeleton motion.

    Args:
        names: K source joint names.
        parents: K parent indices (-1 for a root).
        positions: [T, K, 3] positions of every source joint (any units, any up axis: only
            distances are used).
        joint_map: explicit {evaluation joint or "head": source name} overrides.
        head_top_factor: head top = head + factor * (head - thorax) where it is extrapolated.

    Returns:
        [T, 15, 3] in EVAL_JOINTS order, same dtype and units as `positions`.

    Raises:
        ValueError: listing the evaluation joints that were not found and the available names.
    """
    names, parents = list(names), list(parents)
    if positions.ndim != 3 or positions.shape[1:] != (len(names), 3):
        raise ValueError(f"expected positions [T, {len(names)}, 3], got {list(positions.shape)}")
    if len(parents) != len(names):
        raise ValueError(f"expected {len(names)} parents, got {len(parents)}")
    match = match_joints(names, parents, joint_map)
    src = list(match.sources)
    idx = EVAL_JOINTS.index
    need_head = src[idx("thorax")] is None or src[idx("head_top")] is None
    missing = [j for j, s in zip(EVAL_JOINTS, src) if s is None and j not in ("thorax", "head_top")]
    if need_head and match.head is None and src[idx("head_top")] is None:
        missing += ["head (for thorax and head_top)"]
    if missing:
        raise ValueError(
            f"could not find the evaluation joints {missing} in the skeleton; pass "
            f"joint_map={{'<evaluation joint>': '<source name>', ...}}; available names: {names}"
        )
    out = [None if s is None else positions[:, s] for s in src]
    if out[idx("thorax")] is None:
        anchor = match.head if match.head is not None else src[idx("head_top")]
        chain = _ancestors(parents, anchor, include_self=match.head is not None)
        chain = [c for c in chain if c != src[idx("pelvis")]] or [anchor]
        mid = 0.5 * (positions[:, src[idx("l_shoulder")]] + positions[:, src[idx("r_shoulder")]])
        dist = (positions[:, chain] - mid[:, None]).norm(dim=-1).median(dim=0).values  # [C]
        out[idx("thorax")] = positions[:, chain[int(dist.argmin())]]
    head_top = out[idx("head_top")]
    explicit = joint_map is not None and "head_top" in joint_map
    if not explicit and match.head is not None and (
            head_top is None
            or (head_top - positions[:, match.head]).norm(dim=-1).median() < _min_length(positions)):
        head = positions[:, match.head]
        neck = out[idx("thorax")]
        if (head - neck).norm(dim=-1).median() < _min_length(positions):
            parent = parents[match.head]  # the head is the thorax: use its parent instead
            neck = positions[:, parent] if parent >= 0 else neck
        out[idx("head_top")] = head + head_top_factor * (head - neck)
    return torch.stack(out, dim=1)


def _min_length(positions: torch.Tensor) -> float:
    """1 mm in the positions' units, from the skeleton's extent (a body is about 1.7 m)."""
    extent = (positions.amax(dim=1) - positions.amin(dim=1)).norm(dim=-1).median()
    return float(extent) / 1700.0


def _ancestors(parents: Sequence[int], i: int, include_self: bool) -> list[int]:
    out = [i] if include_self else []
    p = parents[i]
    while p >= 0:
        out.append(p)
        p = parents[p]
    return out


def _common_ancestor(parents: Sequence[int], a: int | None, b: int | None) -> int | None:
    if a is None or b is None:
        return None
    up_a = _ancestors(parents, a, include_self=False)
    up_b = set(_ancestors(parents, b, include_self=False))
    return next((i for i in up_a if i in up_b), None)
