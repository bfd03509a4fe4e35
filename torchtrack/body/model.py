"""`BodyModel`: pose [N, 31] -> cone frames and the 15 evaluation joints."""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .dofs import NUM_DOFS
from .shape import BodyShape
from .skeleton import CONE_FRAMES, FRAME_NAMES, LEVELS, LeanTree, build_chain, lean_frames

#: The 15 evaluation joints (HumanEva layout).
JOINT_NAMES: tuple[str, ...] = (
    "pelvis", "thorax", "head_top",
    "l_shoulder", "l_elbow", "l_wrist",
    "r_shoulder", "r_elbow", "r_wrist",
    "l_hip", "l_knee", "l_ankle",
    "r_hip", "r_knee", "r_ankle",
)
#: (cone index, end) of each joint: end 0 = the cone's origin, 1 = its far end.
JOINT_CONE_ENDS: tuple[tuple[int, int], ...] = (
    (0, 0), (9, 0), (9, 1),
    (5, 0), (6, 0), (6, 1),
    (7, 0), (8, 0), (8, 1),
    (1, 0), (2, 0), (2, 1),
    (3, 0), (4, 0), (4, 1),
)
#: Bones between evaluation joints (parent, child), for drawing and length checks.
BONES: tuple[tuple[int, int], ...] = (
    (0, 1), (1, 2), (1, 3), (3, 4), (4, 5), (1, 6), (6, 7), (7, 8),
    (0, 9), (9, 10), (10, 11), (0, 12), (12, 13), (13, 14),
)


@dataclass(frozen=True)
class BodyState:
    """The posed body.

    Attributes:
        cone_frames: [N, 10, 4, 4] ``T_world_cone``; rotation columns 0 and 1 are scaled by the
            cone's x- and y-scale (as the framework stores them), column 2 is the unit axis,
            the translation is the cone's origin (mm).
        joints: [N, 15, 3] the evaluation joints in world mm (order :data:`JOINT_NAMES`).
        radii: [10, 2] (radius at the cone origin, radius at its far end), mm.
        lengths: [10] signed cone lengths, mm (negative for the arm cones: they extend along -z).
    """

    cone_frames: torch.Tensor
    joints: torch.Tensor
    radii: torch.Tensor
    lengths: torch.Tensor

    @property
    def num_poses(self) -> int:
        return int(self.joints.shape[0])

    def cone_ends(self) -> tuple[torch.Tensor, torch.Tensor]:
        """([N, 10, 3] cone origins, [N, 10, 3] cone far ends) in world mm."""
        origin = self.cone_frames[..., :3, 3]
        tip = origin + self.cone_frames[..., :3, 2] * self.lengths[:, None]
        return origin, tip

    def __getitem__(self, index) -> "BodyState":
        """Select poses: ``state[i]`` or ``state[a:b]`` (keeps the leading N dimension)."""
        if isinstance(index, int):
            index = slice(index, index + 1 if index != -1 else None)
        return BodyState(self.cone_frames[index], self.joints[index], self.radii, self.lengths)


def check_pose(pose: torch.Tensor) -> torch.Tensor:
    """Check a pose batch; a single pose [31] is returned as [1, 31]."""
    if not isinstance(pose, torch.Tensor):
        raise TypeError(f"expected pose as a torch.Tensor [N, 31], got {type(pose).__name__}")
    if pose.dim() == 1 and pose.shape[0] == NUM_DOFS:
        pose = pose.unsqueeze(0)
    if pose.dim() != 2 or pose.shape[1] != NUM_DOFS:
        raise ValueError(f"expected pose [N, 31], got {list(pose.shape)}")
    if not pose.is_floating_point():
        raise TypeError(f"expected a floating-point pose, got {pose.dtype}")
    return pose


class BodyModel(nn.Module):
    """The Brown/HumanEva cone body model as a stateless, differentiable module.

    ``model(pose [N, 31]) -> BodyState``. Constants are buffers, so ``model.to(device, dtype)``
    moves everything. Two evaluators of the same tree:

    - ``fk="lean"`` (default): a dozen batched tensor operations (:func:`lean_frames`); the
      fast path used by the likelihood;
    - ``fk="chain"``: the pytorch-kinematics chain built from generated URDF text (rebuilt
      lazily for each device and dtype).

    Both agree to float64 rounding (tested) and match the framework's test vectors.

    Args:
        shape: the subject's :class:`BodyShape`.
        fk: ``"lean"`` or ``"chain"``.
    """

    def __init__(self, shape: BodyShape | None = None, fk: str = "lean"):
        super().__init__()
        if fk not in ("lean", "chain"):
            raise ValueError(f"fk must be 'lean' or 'chain', got {fk!r}")
        self.shape = BodyShape.default() if shape is None else shape
        self.fk = fk
        tree = LeanTree(self.shape)
        self.register_buffer("tree_A_R", tree.A_R, persistent=False)
        self.register_buffer("tree_a", tree.a, persistent=False)
        self.register_buffer("tree_b", tree.b, persistent=False)
        self.register_buffer("angle_index", tree.angle_index, persistent=False)
        self.register_buffer("radii", self.shape.radii.clone(), persistent=False)
        self.register_buffer("cone_lengths", self.shape.cone_lengths.clone(), persistent=False)
        self.register_buffer("col_scale", torch.cat([self.shape.scales, torch.ones(10, 1, dtype=torch.float64)], 1)[:, None, :],
                             persistent=False)                              # [10, 1, 3] column scales
        self.register_buffer("bottom_row", torch.tensor([0.0, 0.0, 0.0, 1.0], dtype=torch.float64).view(1, 1, 1, 4),
                             persistent=False)
        for k, (parent_pos, local) in enumerate(tree.plan):
            self.register_buffer(f"level{k}_parents", parent_pos, persistent=False)
            self.register_buffer(f"level{k}_locals", local, persistent=False)
        self.register_buffer("frame_inverse", tree.inverse, persistent=False)
        self.register_buffer("cone_frame_index", torch.tensor(CONE_FRAMES), persistent=False)
        self.register_buffer("joint_index", torch.tensor([c + 10 * e for c, e in JOINT_CONE_ENDS]),
                             persistent=False)
        self._parents = tree.parents
        self._chains: dict = {}

    # -------------------------------------------------------------------- helpers
    @property
    def dtype(self) -> torch.dtype:
        return self.radii.dtype

    @property
    def device(self) -> torch.device:
        return self.radii.device

    def _tree(self) -> LeanTree:
        tree = LeanTree.__new__(LeanTree)
        tree.A_R, tree.a, tree.b = self.tree_A_R, self.tree_a, self.tree_b
        tree.angle_index, tree.parents = self.angle_index, self._parents
        tree.plan = tuple((getattr(self, f"level{k}_parents"), getattr(self, f"level{k}_locals"))
                          for k in range(len(LEVELS)))
        tree.inverse = self.frame_inverse
        return tree

    def chain(self, dtype=None, device=None):
        """The pytorch-kinematics chain for a dtype and device (built once each)."""
        dtype = dtype or self.dtype
        device = torch.device(device or self.device)
        key = (dtype, str(device))
        if key not in self._chains:
            self._chains[key] = build_chain(self.shape, dtype=dtype, device=device)
        return self._chains[key]

    def frames(self, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """[N, 31] pose -> (R [N, 13, 3, 3], t [N, 13, 3]) unscaled tree frames (:data:`FRAME_NAMES`)."""
        pose = check_pose(pose)
        if self.fk == "lean":
            return lean_frames(pose, self._tree())
        return self._chain_frames(pose)

    def _chain_frames(self, pose: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        from .dofs import DOF_NAMES

        chain = self.chain(pose.dtype, pose.device)
        names = chain.get_joint_parameter_names()
        th = pose[:, [DOF_NAMES.index(n) for n in names]]
        T = chain.forward_kinematics_tensor(th, analytical_grad=False)       # [F, N, 4, 4]
        T = T[[chain.frame_to_idx[n] for n in FRAME_NAMES]].transpose(0, 1)  # [N, 13, 4, 4]
        return T[..., :3, :3], T[..., :3, 3]

    # -------------------------------------------------------------------- forward
    def forward(self, pose: torch.Tensor) -> BodyState:
        """Pose the body.

        Args:
            pose: [N, 31] (or [31]) framework-order pose, radians and mm.
        Returns:
            :class:`BodyState` with cone frames [N, 10, 4, 4] and joints [N, 15, 3].
        """
        R, t = self.frames(pose)
        R, t = R[:, self.cone_frame_index], t[:, self.cone_frame_index]              # [N, 10, 3, 3], [N, 10, 3]
        tip = t + R[..., 2] * self.cone_lengths[:, None]
        joints = torch.cat([t, tip], 1)[:, self.joint_index]                 # [N, 15, 3]
        top = torch.cat([R * self.col_scale, t.unsqueeze(-1)], -1)            # [N, 10, 3, 4]
        bottom = self.bottom_row.expand(top.shape[0], 10, 1, 4)
        cone_frames = torch.cat([top, bottom], -2)
        return BodyState(cone_frames=cone_frames, joints=joints, radii=self.radii, lengths=self.cone_lengths)

    def extra_repr(self) -> str:
        return f"fk={self.fk!r}, stature~{float(self.shape.lengths[[3, 2, 0, 17]].sum()):.0f} mm"
