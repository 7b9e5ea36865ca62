"""Training pairs, FoundationPose protocol (paper section III-E, "Training pairs").

For a frame with ground truth T*, the hypothesis T̃ is T* perturbed by egocentric noise (rotation angle
uniform in [1°, 10°] about a random axis, translation norm uniform in [2 mm, 10 mm] in a random direction).
The object is rendered at T̃ into the crop window around T̃'s projection (A), the observed RGB-D — with
synthetic rectangular occlusion of the object region, ratio uniform in [0, 0.9] — is warped into the same
window (B), and the frame's haptic tensor gets force-channel domain randomisation. The target is the delta
that takes T̃ to T*.

All randomness of one pair comes from the sample seed the sampler hands out with the index, so pairs are the
same whichever worker renders them and after a resume.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
import torch

from kinefuse.data.augment import ForceAugment, occlude_frame
from kinefuse.geometry.se3 import perturb_pose

HAND_POINTS = 256  # points on the hand's collision surfaces for the penetration loss


@dataclass(frozen=True)
class PairConfig:
    """How training pairs are drawn.

    Attributes:
        rot_deg: range of the hypothesis rotation error (deg).
        trans_m: range of the hypothesis translation error (m).
        occlusion_max: synthetic occlusion ratio is uniform in [0, occlusion_max].
        rgb_noise: std of Gaussian noise on the observed crop's RGB (in [0, 1] units).
        depth_noise_m: std of Gaussian noise on the observed depth (m), applied to the XYZ channels.
        force: force-channel domain randomisation.
        render: build crops (False for the haptic-only stage, which needs none).
        occluded_share: share of pairs that get synthetic occlusion at all (the occlusion curriculum:
            1.0 = every pair, as the paper; lower keeps more pairs with the whole tool visible).
        fine_share: share of pairs whose hypothesis error is drawn from the fine ranges instead, the size
            of the error left after a first refinement iteration (what the second iteration sees).
        fine_rot_deg, fine_trans_m: those ranges (deg, m).
        hidden_share: share of pairs whose whole tool region is covered (occlusion ratio 1: the tool
            hidden, as in the tracker's updates with no visual evidence), drawn before the occlusion above;
            the haptic pathway alone can then correct the hypothesis. 0 (the default) draws nothing, so the
            pairs are those of a run without it.
    """

    rot_deg: tuple[float, float] = (1.0, 10.0)
    trans_m: tuple[float, float] = (0.002, 0.010)
    occlusion_max: float = 0.9
    rgb_noise: float = 4.0 / 255.0
    depth_noise_m: float = 0.001
    force: ForceAugment = field(default_factory=ForceAugment)
    render: bool = True
    occluded_share: float = 1.0
    fine_share: float = 0.0
    fine_rot_deg: tuple[float, float] = (0.0, 3.0)
    fine_trans_m: tuple[float, float] = (0.0, 0.003)
    hidden_share: float = 0.0

    def __post_init__(self) -> None:
        if not (0 <= self.rot_deg[0] <= self.rot_deg[1]) or not (0 <= self.trans_m[0] <= self.trans_m[1]):
            raise ValueError("PairConfig: rot_deg and trans_m must be ranges lo <= hi, lo >= 0")
        if not 0 <= self.occlusion_max < 1:
            raise ValueError("PairConfig.occlusion_max must be in [0, 1)")
        for name in ("occluded_share", "fine_share", "hidden_share"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"PairConfig.{name} must be in [0, 1]")

    def hypothesis_ranges(self, rng: np.random.Generator) -> tuple[tuple, tuple]:
        """(rot_deg, trans_m) ranges of one pair's hypothesis error."""
        if self.fine_share > 0 and rng.uniform() < self.fine_share:
            return self.fine_rot_deg, self.fine_trans_m
        return self.rot_deg, self.trans_m

    def occlusion_ratio(self, rng: np.random.Generator) -> float:
        """One pair's synthetic occlusion ratio."""
        if self.hidden_share > 0 and rng.uniform() < self.hidden_share:
            return 1.0
        if self.occluded_share < 1 and rng.uniform() >= self.occluded_share:
            return 0.0
        return float(rng.uniform(0.0, self.occlusion_max))

    def to_dict(self) -> dict:
        return asdict(self)


class PairDataset(torch.utils.data.Dataset):
    """Training pairs over a FrameDataset; items are indexed by (frame index, sample seed).

    Args:
        frames: a `kinefuse.data.dataset.FrameDataset` (or its `kinefuse.train.cache.CachedFrames`).
        tool: the `kinefuse.objects.Tool` of the episodes, or a sequence of Tools for a dataset of several
            tools, with `frame_tool`.
        hand: the `kinefuse.hand.HandSpec` (fingertips for the attraction loss).
        crop_px, crop_ratio: the model's crop size and ratio.
        cfg: PairConfig.
        frame_tool: with a sequence of tools, (len(frames),) the index into it of each frame's tool (its
            episode's): the hypothesis crop A is rendered with that tool's mesh, the crop window sized by its
            diameter and the XYZ channels normalised by its radius.

    Items: A, B (6,S,S) float32 crops and mask (1,S,S) float32, the tool's visible pixels in B (absent when
    cfg.render is False); haptics (J,TAU,7) float32, (J,TAU,15) with `touch` (the touch channels at T_hyp,
    `kinefuse.data.touch`);
    T_hyp, T_gt (4,4) float64; T_palm_obj (4,4) float64 (haptic-only target); tips_cam (F,3) float64;
    tip_contact (F,) float32; hand_pts_cam (P,3) float64 points on the hand's collision surfaces; with
    several tools, tool_index () int64, the frame's tool (the losses take its model points and surface).
    """

    def __init__(
        self,
        frames,
        tool,
        hand,
        crop_px: int,
        crop_ratio: float,
        cfg: PairConfig,
        frame_tool=None,
        touch: bool = False,
    ) -> None:
        self.frames, self.tool, self.hand = frames, tool, hand
        self.touch = bool(touch)
        self.crop_px, self.crop_ratio, self.cfg = crop_px, crop_ratio, cfg
        self.tools = None  # one tool: self.tool, exactly as before tool families
        if isinstance(tool, list | tuple):
            if frame_tool is None or len(frame_tool) != len(frames):
                raise ValueError("PairDataset: several tools need frame_tool, one index per frame")
            frame_tool = np.asarray(frame_tool, dtype=np.int64)
            if frame_tool.min(initial=0) < 0 or frame_tool.max(initial=0) >= len(tool):
                raise ValueError("PairDataset: frame_tool indexes outside the tools")
            self.tools, self.frame_tool = list(tool), frame_tool
        self._tip_joint = np.array(
            [
                int(np.nonzero((hand.joint_finger == f) & hand.contact_mask)[0][0])
                for f in range(hand.n_fingers)
            ]
        )

    def __len__(self) -> int:
        return len(self.frames)

    def __getitem__(self, key: tuple[int, int]) -> dict:
        index, seed = key
        rng = np.random.default_rng(seed)
        fr = self.frames[index]
        tool = self.tool if self.tools is None else self.tools[int(self.frame_tool[index])]
        T_gt = fr["T_cam_obj"].to(torch.float64)
        rot_deg, trans_m = self.cfg.hypothesis_ranges(rng)
        T_hyp = perturb_pose(T_gt, rot_deg, trans_m, torch.Generator().manual_seed(int(rng.integers(2**62))))
        h = self.cfg.force(fr["haptics"].numpy(), rng)
        T_cam_palm = fr["T_cam_palm"].to(torch.float64)
        q = fr["joint_pos"].numpy().astype(np.float64)
        if "tips_cam" in fr:  # precomputed by the frame cache
            tips_cam, hand_cam = (
                fr["tips_cam"].numpy().astype(np.float64),
                fr["hand_pts_cam"].numpy().astype(np.float64),
            )
        else:
            R, t = T_cam_palm[:3, :3].numpy(), T_cam_palm[:3, 3].numpy()
            tips_cam = np.asarray(self.hand.tip_positions(q), dtype=np.float64) @ R.T + t  # F,3
            hand_cam = (
                np.asarray(self.hand.collision_points(q, n_points=HAND_POINTS, seed=0)) @ R.T + t
            )  # P,3
        if self.touch:  # each fingertip against the tool's surface at this pair's hypothesis
            from kinefuse.data.touch import Touch

            touch = Touch(self.hand, h, T_cam_palm.numpy(), tool.surface, tool.radius)
            h = np.concatenate([h, touch.channels(T_hyp.numpy())], axis=-1)
        item = {
            "haptics": torch.from_numpy(h),
            "T_hyp": T_hyp,
            "T_gt": T_gt,
            "T_palm_obj": torch.linalg.inv(T_cam_palm) @ T_gt,
            "tips_cam": torch.from_numpy(tips_cam),
            "tip_contact": fr["haptics"][self._tip_joint, -1, 2].clone(),
            "hand_pts_cam": torch.from_numpy(hand_cam),
        }
        if self.tools is not None:
            item["tool_index"] = torch.tensor(int(self.frame_tool[index]), dtype=torch.int64)
        if self.cfg.render:
            item.update(self._crops(fr, T_hyp, rng, tool))
        return item

    def _crops(self, fr: dict, T_hyp: torch.Tensor, rng: np.random.Generator, tool) -> dict:
        import cv2

        from kinefuse.models.crops import crop_windows, make_crops, subimage_map

        K = _np(fr["K"]).astype(np.float64)
        # Only the hypothesis window (plus a 2 px margin for interpolation) is copied out of the frame:
        # make_crops(offset_uv=...) then gives exactly the crops of the full image.
        windows = crop_windows(K, T_hyp[None], tool.diameter, self.crop_px, self.crop_ratio)
        center, radius, S_map, _ = windows
        H, W = fr["rgb"].shape[:2]
        (cu, cv), r = center[0], float(radius[0]) + 2.0
        u0, v0 = int(np.clip(np.floor(cu - r), 0, W)), int(np.clip(np.floor(cv - r), 0, H))
        u1, v1 = int(np.clip(np.ceil(cu + r) + 1, 0, W)), int(np.clip(np.ceil(cv + r) + 1, 0, H))
        rgb = np.array(_np(fr["rgb"])[v0:v1, u0:u1], dtype=np.uint8)
        depth = np.array(_np(fr["depth"])[v0:v1, u0:u1], dtype=np.float32)
        mask = _np(fr["mask"])[v0:v1, u0:u1]
        box = None
        if "box" in fr:  # the object's box in full-image pixels, shifted into the sub-image
            bu0, bv0, bu1, bv1 = (int(x) for x in fr["box"])
            box = (bu0 - u0, bv0 - v0, bu1 - u0, bv1 - v0) if bu0 >= 0 else (-1, -1, -1, -1)
        ratio = self.cfg.occlusion_ratio(rng)
        rgb, depth, rect = occlude_frame(rgb, depth, mask, ratio, rng, box=box)
        visible = np.array(mask, dtype=np.uint8)  # the label of the object focus: the tool where it is seen
        if rect is not None:
            ru0, rv0, ru1, rv1 = rect
            visible[rv0:rv1, ru0:ru1] = 0
        A, B, _ = make_crops(
            rgb,
            depth,
            K,
            T_hyp[None],
            tool,
            self.crop_px,
            crop_ratio=self.crop_ratio,
            offset_uv=(u0, v0),
            windows=windows,
        )
        A, B = A[0].float(), B[0].float().clone()
        M = (S_map[0] @ subimage_map(u0, v0))[:2]
        mask_crop = cv2.warpAffine(
            visible, M, (self.crop_px, self.crop_px), flags=cv2.INTER_NEAREST, borderValue=0
        )
        valid = (B[3:].abs().sum(0, keepdim=True) > 0).float()
        g = torch.Generator().manual_seed(int(rng.integers(2**62)))
        B[:3] = (B[:3] + self.cfg.rgb_noise * torch.randn(B[:3].shape, generator=g)).clamp(0, 1)
        xyz_std = self.cfg.depth_noise_m / float(tool.radius)
        B[3:] = B[3:] + valid * xyz_std * torch.randn(B[3:].shape, generator=g)
        return {"A": A, "B": B, "mask": torch.from_numpy(mask_crop[None].astype(np.float32))}


def _np(x) -> np.ndarray:
    """A frame field as numpy (FrameDataset gives tensors, the frame cache memory-mapped arrays)."""
    return x.numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


def collate(items: list[dict]) -> dict:
    """Stack a list of pair items into a batch."""
    return {k: torch.stack([it[k] for it in items]) for k in items[0]}
