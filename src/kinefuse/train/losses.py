"""Training losses of the paper (section III-E):

    L = L_pose + λ_ADD · L_ADD + λ_attr · L_attr + λ_pen · L_pen (+ λ_mask · L_mask)

All distances are expressed in units of the translation normaliser n (1 cm by default), so the four terms are
of comparable size and the λ defaults are simple.

- L_pose: MSE on the egocentric deltas that take the hypothesis T̃ to the ground truth T*: translation
  (divided by n) and the 6D rotation.
- L_ADD: mean distance between model points under the predicted and ground-truth poses.
- L_attr: fingertips in contact should touch the object surface under the predicted pose: the signed distance
  from each contacting fingertip centre to the surface should equal the fingertip radius (hinge with a
  tolerance, zero inside it).
- L_pen: hand collision points (with their radius) should not be inside the object under the predicted pose
  (hinge with the same tolerance, the depth MuJoCo's soft contacts allow).

The surface is represented by dense surface samples with outward normals; the signed distance of a point is
its offset from the nearest sample along that sample's normal (exact on flat faces, differentiable in the
pose).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch

from kinefuse.geometry.rotations import matrix_to_rot6d
from kinefuse.geometry.se3 import egocentric_delta, se3_inverse, transform_points


@dataclass(frozen=True)
class LossConfig:
    """Loss weights and scales.

    Attributes:
        lambda_add: weight of L_ADD.
        lambda_attr: weight of L_attr.
        lambda_pen: weight of L_pen.
        trans_norm_m: translation normaliser n (m), the unit of every distance term.
        contact_tol_m: tolerance of the contact and penetration hinges (m).
        lambda_mask: weight of L_mask (object focus).
    """

    lambda_add: float = 1.0
    lambda_attr: float = 0.1
    lambda_pen: float = 0.1
    trans_norm_m: float = 0.01
    contact_tol_m: float = 0.002
    lambda_mask: float = 1.0

    def __post_init__(self) -> None:
        for name in ("lambda_add", "lambda_attr", "lambda_pen", "contact_tol_m", "lambda_mask"):
            if getattr(self, name) < 0:
                raise ValueError(f"LossConfig.{name} must be >= 0")
        if self.trans_norm_m <= 0:
            raise ValueError("LossConfig.trans_norm_m must be > 0")

    def to_dict(self) -> dict:
        return asdict(self)


class SurfaceSDF:
    """Signed distance (m, positive outside) to a surface given by samples and their outward normals.

    The nearest sample is found with a KD-tree on detached points (the choice of sample carries no gradient
    anyway); the offset along that sample's normal is computed in torch, so gradients reach the points.

    Args:
        surf_pts: M,3 surface samples (object frame, m); surf_normals: M,3 outward unit normals.
    """

    def __init__(self, surf_pts: torch.Tensor, surf_normals: torch.Tensor) -> None:
        from scipy.spatial import cKDTree

        self.pts, self.normals = surf_pts, surf_normals
        self.tree = cKDTree(surf_pts.detach().cpu().numpy())

    def __call__(self, p_obj: torch.Tensor) -> torch.Tensor:
        """p_obj: ...,3 points in the object frame -> ... signed distances."""
        _, idx = self.tree.query(p_obj.detach().float().cpu().numpy().reshape(-1, 3))
        idx = torch.as_tensor(idx, device=p_obj.device).reshape(p_obj.shape[:-1])
        nearest, normal = self.pts.to(p_obj)[idx], self.normals.to(p_obj)[idx]
        return ((p_obj - nearest) * normal).sum(-1)


class ToolSDFs:
    """The surfaces of several tools, one `SurfaceSDF` each, for a batch of pairs of different tools.

    `sdf(p_obj, tool_index)`: p_obj B,...,3 points (each row in its own tool's object frame), tool_index (B,)
    the row's tool -> B,... signed distances, each row to its own tool's surface (differentiable in p_obj).
    """

    def __init__(self, sdfs: list[SurfaceSDF]) -> None:
        self.sdfs = list(sdfs)

    def __len__(self) -> int:
        return len(self.sdfs)

    def __call__(self, p_obj: torch.Tensor, tool_index: torch.Tensor) -> torch.Tensor:
        out = p_obj.new_zeros(p_obj.shape[:-1])
        idx = tool_index.to(p_obj.device)
        for t in torch.unique(idx).tolist():
            rows = torch.nonzero(idx == t).squeeze(1)
            out = out.index_put((rows,), self.sdfs[int(t)](p_obj[rows]))
        return out


def batch_geometry(geom: dict, batch: dict) -> tuple[torch.Tensor, object]:
    """(model points, signed distance) for a batch: the tool's own (N,3 points, a SurfaceSDF) for a run of one
    tool; for several tools (geom "model_pts" T,N,3 and "sdf" a ToolSDFs) each pair's tool's, by its
    batch "tool_index": B,N,3 points and an sdf(p_obj) of B,...,3 points."""
    pts, sdf = geom["model_pts"], geom["sdf"]
    if pts.dim() == 3:
        index = batch["tool_index"].to(pts.device)
        pts = pts[index]
        if isinstance(sdf, ToolSDFs):
            multi = sdf

            def sdf(p_obj: torch.Tensor) -> torch.Tensor:
                return multi(p_obj, index)

    return pts, sdf


def pose_loss(
    dt_pred: torch.Tensor,
    dr6d_pred: torch.Tensor,
    T_hyp: torch.Tensor,
    T_gt: torch.Tensor,
    trans_norm_m: float,
) -> torch.Tensor:
    """MSE on the egocentric deltas. dt_pred: B,3 (m); dr6d_pred: B,6; T_hyp, T_gt: B,4,4."""
    dt_gt, dR_gt = egocentric_delta(T_hyp, T_gt)
    lt = ((dt_pred - dt_gt) / trans_norm_m).pow(2).mean(-1)
    lr = (dr6d_pred - matrix_to_rot6d(dR_gt)).pow(2).mean(-1)
    return (lt + lr).mean()


def add_loss(
    T_pred: torch.Tensor, T_gt: torch.Tensor, model_pts: torch.Tensor, trans_norm_m: float
) -> torch.Tensor:
    """Mean model-point distance, in units of trans_norm_m. model_pts: N,3 or B,N,3 (object frame, m)."""
    pts = model_pts.to(T_pred).expand(T_pred.shape[0], -1, -1)
    return (transform_points(T_pred, pts) - transform_points(T_gt, pts)).norm(dim=-1).mean() / trans_norm_m


def attraction_loss(
    T_pred: torch.Tensor,
    tips_cam: torch.Tensor,
    tip_contact: torch.Tensor,
    tip_radius_m: torch.Tensor,
    sdf: SurfaceSDF,
    cfg: LossConfig,
) -> torch.Tensor:
    """Contacting fingertips touch the surface.

    tips_cam: B,F,3 fingertip centres; tip_contact: B,F in {0,1}; tip_radius_m: F.
    """
    sd = sdf(transform_points(se3_inverse(T_pred), tips_cam))  # B,F
    gap = (sd - tip_radius_m.to(sd)).abs() - cfg.contact_tol_m
    err = torch.relu(gap / cfg.trans_norm_m).pow(2) * tip_contact.to(sd)
    return err.sum() / tip_contact.to(sd).sum().clamp_min(1.0)


def penetration_loss(
    T_pred: torch.Tensor,
    hand_pts_cam: torch.Tensor,
    hand_pt_radius_m: torch.Tensor,
    sdf: SurfaceSDF,
    cfg: LossConfig,
) -> torch.Tensor:
    """Hand collision spheres (centres B,P,3 in the camera frame, radii P) may not sink into the object."""
    sd = sdf(transform_points(se3_inverse(T_pred), hand_pts_cam))  # B,P
    depth = hand_pt_radius_m.to(sd) - sd - cfg.contact_tol_m
    return torch.relu(depth / cfg.trans_norm_m).pow(2).mean()


def mask_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Binary cross-entropy plus soft Dice (1 - 2|p t| / (|p| + |t|), per crop) of B,1,S,S logits."""
    logits, target = logits.float(), target.to(logits.device).float()
    bce = torch.nn.functional.binary_cross_entropy_with_logits(logits, target)
    p = torch.sigmoid(logits).flatten(1)
    t = target.flatten(1)
    dice = 1.0 - (2.0 * (p * t).sum(1) + 1.0) / (p.sum(1) + t.sum(1) + 1.0)
    return bce + dice.mean()


def mask_iou(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Mean intersection over union of the thresholded (p > 0.5) masks; crops with neither count as 1."""
    p = (logits > 0).flatten(1)
    t = (target.to(logits.device) > 0.5).flatten(1)
    inter, union = (p & t).sum(1).float(), (p | t).sum(1).float()
    return torch.where(union > 0, inter / union.clamp_min(1), torch.ones_like(union)).mean()


def total_loss(
    pred: dict[str, torch.Tensor],
    batch: dict[str, torch.Tensor],
    geom: dict[str, torch.Tensor],
    cfg: LossConfig,
) -> dict[str, torch.Tensor]:
    """All four terms and their weighted sum, each logged on its own.

    Args:
        pred: model output with `dt` (B,3), `dr6d` (B,6), `T_new` (B,4,4).
        batch: `T_hyp`, `T_gt` (B,4,4); optionally `tips_cam` (B,F,3), `tip_contact` (B,F),
            `hand_pts_cam` (B,P,3).
        geom: `model_pts` (N,3), `sdf` (SurfaceSDF), `tip_radius` (F,), `hand_pt_radius` (P,); for pairs of
            several tools `model_pts` (T,N,3) and `sdf` a ToolSDFs, with batch `tool_index` (B,)
            (`batch_geometry`).

    Returns:
        dict with `loss`, `pose`, `add`, `attr`, `pen` (scalar tensors), and `mask`, `mask_iou` for a model
        with an object focus (pred `mask_logits`, batch `mask`).
    """
    n = cfg.trans_norm_m
    model_pts, sdf = batch_geometry(geom, batch)
    out = {
        "pose": pose_loss(pred["dt"], pred["dr6d"], batch["T_hyp"], batch["T_gt"], n),
        "add": add_loss(pred["T_new"], batch["T_gt"], model_pts, n),
    }
    zero = out["pose"].new_zeros(())
    out["attr"] = (
        attraction_loss(
            pred["T_new"],
            batch["tips_cam"],
            batch["tip_contact"],
            geom["tip_radius"],
            sdf,
            cfg,
        )
        if "tips_cam" in batch and cfg.lambda_attr > 0
        else zero
    )
    out["pen"] = (
        penetration_loss(
            pred["T_new"],
            batch["hand_pts_cam"],
            geom["hand_pt_radius"],
            sdf,
            cfg,
        )
        if "hand_pts_cam" in batch and cfg.lambda_pen > 0
        else zero
    )
    out["loss"] = (
        out["pose"]
        + cfg.lambda_add * out["add"]
        + cfg.lambda_attr * out["attr"]
        + cfg.lambda_pen * out["pen"]
    )
    if "mask_logits" in pred and "mask" in batch:
        out["mask"] = mask_loss(pred["mask_logits"], batch["mask"])
        with torch.no_grad():
            out["mask_iou"] = mask_iou(pred["mask_logits"], batch["mask"])
        out["loss"] = out["loss"] + cfg.lambda_mask * out["mask"]
    return out
