"""The visuo-haptic refiner (paper section III-D): tokens [v; h], a translation head and a rotation head.

Each head is one transformer encoder layer over the fused sequence, mean-pooled and projected:
dt = tanh(W_t mean(z_trans)) * n (n = 1 cm per axis; with `readout` "split" the visual and haptic
tokens are pooled apart, tanh(W_v mean(z_v) + W_h mean(z_h))), dr6d = W_rot mean(z_rot) + [1,0,0,0,1,0] (so an
untrained head outputs ~identity), and T' = egocentric_update(T~, dt, rot6d_to_matrix(dr6d)). V-only
(encoder "vonly") is the same without haptic tokens.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from torch import nn

from kinefuse.geometry import egocentric_update, rot6d_to_matrix
from kinefuse.haptic_layout import N_TOUCH
from kinefuse.models.config import RefinerConfig
from kinefuse.models.layers import TransformerLayer
from kinefuse.models.normalize import HapticNormalizer, mask_haptics
from kinefuse.models.registry import get_encoder
from kinefuse.models.visual import VisualEncoder

__all__ = ["Refiner", "attention_shares"]

_ROT6D_IDENTITY = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0)
_OUT_INIT_STD = 0.01  # output layers start near the zero update: std of each output ~ 0.01


def attention_shares(weights: torch.Tensor, n_visual: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Attention mass per key averaged over queries, and its split into visual vs haptic keys.

    Args:
        weights: B,H,N,N attention probabilities (rows sum to 1).
        n_visual: number of leading visual tokens L.

    Returns:
        (B,H,2 shares [visual, haptic], each row summing to 1; B,H,N mean mass per key token).
    """
    per_key = weights.float().mean(dim=2)
    shares = torch.stack((per_key[..., :n_visual].sum(-1), per_key[..., n_visual:].sum(-1)), dim=-1)
    return shares, per_key


class Refiner(nn.Module):
    """Render-and-compare refiner with an optional haptic encoder; build with `kinefuse.models.make_model`.

    Attributes:
        cfg: the RefinerConfig (saved as config.json beside the weights).
        visual: VisualEncoder; haptic: HapticEncoder or None (V-only); normalizer: HapticNormalizer or None.
    """

    def __init__(self, cfg: RefinerConfig) -> None:
        entry = get_encoder(cfg.encoder)  # InputError naming the registered encoders
        super().__init__()
        self.cfg = cfg
        D, H = cfg.dim, cfg.heads
        self.visual = VisualEncoder(cfg)
        if cfg.encoder == "vonly":
            self.haptic, self.normalizer = None, None
        else:
            self.haptic = entry.haptic(cfg)
            self.normalizer = HapticNormalizer(cfg.n_joints, cfg.n_channels, cfg.normalizer_per_joint)
        ffn = max(1, round(cfg.ffn_mult * D))
        self.trans_head = TransformerLayer(D, H, ffn, cfg.dropout, norm_first=False)
        self.rot_head = TransformerLayer(D, H, ffn, cfg.dropout, norm_first=False)
        self.trans_out = nn.Linear(D, 3)
        self.rot_out = nn.Linear(D, 6)
        outs = [self.trans_out, self.rot_out]
        self.split_readout = cfg.readout == "split" and cfg.encoder != "vonly"
        if self.split_readout:  # the haptic tokens' own output weights (no bias: the visual ones carry it)
            self.trans_out_h = nn.Linear(D, 3, bias=False)
            self.rot_out_h = nn.Linear(D, 6, bias=False)
            outs += [self.trans_out_h, self.rot_out_h]
        for lin in outs:
            nn.init.normal_(lin.weight, std=_OUT_INIT_STD / D**0.5)
            if lin.bias is not None:
                nn.init.zeros_(lin.bias)
        self.register_buffer("rot6d_offset", torch.tensor(_ROT6D_IDENTITY), persistent=False)
        if cfg.gated:  # haptic-only branch (one layer over the haptic tokens) and the confidence gate
            self.haptic_head = TransformerLayer(D, H, ffn, cfg.dropout, norm_first=False)
            self.haptic_out = nn.Linear(D, 9)
            nn.init.normal_(self.haptic_out.weight, std=_OUT_INIT_STD / D**0.5)
            nn.init.zeros_(self.haptic_out.bias)
            self.gate = nn.Sequential(nn.LayerNorm(D), nn.Linear(D, 1))

    # --- sizes ----------------------------------------------------------------------------------------------
    @property
    def n_visual_tokens(self) -> int:
        return self.visual.n_tokens

    @property
    def n_haptic_tokens(self) -> int:
        return 0 if self.haptic is None else self.haptic.n_tokens

    @property
    def uses_haptics(self) -> bool:
        return self.haptic is not None

    # --- pieces ---------------------------------------------------------------------------------------------
    def haptic_tokens(self, haptics: torch.Tensor, zero_modalities=()) -> torch.Tensor:
        """Raw haptics B,J,TAU,C -> normalised, masked (config + `zero_modalities`) -> B,n_haptic,D tokens."""
        if self.haptic is None:
            raise ValueError("haptic_tokens: a V-only refiner has no haptic encoder")
        cfg = self.cfg
        if (
            not isinstance(haptics, torch.Tensor)
            or haptics.dim() != 4
            or tuple(haptics.shape[1:]) != (cfg.n_joints, cfg.tau, cfg.n_channels)
        ):
            shape = tuple(haptics.shape) if hasattr(haptics, "shape") else type(haptics).__name__
            raise ValueError(
                f"haptics: expected a B,{cfg.n_joints},{cfg.tau},{cfg.n_channels} tensor, got {shape}"
            )
        if not bool(torch.isfinite(haptics).all()):
            raise ValueError("haptics: contains NaN or inf")
        h = self.normalizer(haptics.float())
        mods = tuple(cfg.masked_modalities) + tuple(
            (zero_modalities,) if isinstance(zero_modalities, str) else zero_modalities
        )
        if mods:
            h = mask_haptics(h, mods)
        return self.haptic(h)

    def tokens(self, A: torch.Tensor, B_obs: torch.Tensor, haptics=None, zero_modalities=()) -> torch.Tensor:
        """Fused sequence [v; h]: B, L + n_haptic, D (haptics ignored by V-only, required otherwise)."""
        return self._tokens(A, B_obs, haptics, zero_modalities)[0]

    def _tokens(self, A, B_obs, haptics=None, zero_modalities=()) -> tuple[torch.Tensor, torch.Tensor | None]:
        """(fused tokens, the object focus' mask logits or None)."""
        v, mask_logits = self.visual(A, B_obs)
        if self.haptic is None:
            return v, mask_logits
        if haptics is None:
            raise ValueError(f"haptics: required by the {self.cfg.encoder!r} refiner")
        if haptics.shape[0] != v.shape[0]:
            raise ValueError(f"haptics: batch {haptics.shape[0]} differs from the crops' batch {v.shape[0]}")
        h = self.haptic_tokens(haptics.to(v.device), zero_modalities)
        return torch.cat((v, h.to(v.dtype)), dim=1), mask_logits

    def heads(self, z: torch.Tensor, T_hyp: torch.Tensor, return_attention: bool = False) -> dict:
        """Translation/rotation heads on tokens z (B,N,D) and the egocentric update of T_hyp (B,4,4)."""
        if T_hyp.dim() != 3 or tuple(T_hyp.shape[1:]) != (4, 4) or T_hyp.shape[0] != z.shape[0]:
            raise ValueError(f"T_hyp: expected {z.shape[0]},4,4 poses, got {tuple(T_hyp.shape)}")
        zt, wt = self.trans_head(z, need_weights=return_attention)
        zr, wr = self.rot_head(z, need_weights=return_attention)
        with torch.autocast(device_type=z.device.type, enabled=False):
            dt = torch.tanh(self._readout(zt, self.trans_out, "trans_out_h")) * self.cfg.trans_norm_m
            dr6d = self._readout(zr, self.rot_out, "rot_out_h") + self.rot6d_offset
            T = T_hyp.to(dt.device)
            T_new = egocentric_update(T, dt.to(T.dtype), rot6d_to_matrix(dr6d.to(T.dtype)))
        out = {"dt": dt, "dr6d": dr6d, "T_new": T_new}
        if self.cfg.gated:
            out = self._gate(z, out, T_hyp)
        if return_attention:
            L = self.n_visual_tokens
            st, kt = attention_shares(wt, L)
            sr, kr = attention_shares(wr, L)
            out["attn"] = {"trans": st, "rot": sr, "trans_keys": kt, "rot_keys": kr, "n_visual": L}
        return out

    def _readout(self, z: torch.Tensor, out: nn.Linear, haptic_out: str) -> torch.Tensor:
        """A head's pooled output: out(mean z) (`cfg.readout` "mean"), or out(mean z_v) + haptic_out(mean z_h)
        ("split"), in float32."""
        if not self.split_readout:
            return out(z.float().mean(1))
        L = self.n_visual_tokens
        return out(z[:, :L].float().mean(1)) + getattr(self, haptic_out)(z[:, L:].float().mean(1))

    def haptic_update(self, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The gated model's haptic-only branch on haptic tokens h (B,n_haptic,D): (dt B,3 m, dr6d B,6), the
        update it proposes from touch alone (float32)."""
        zh, _ = self.haptic_head(h)
        with torch.autocast(device_type=h.device.type, enabled=False):
            o = self.haptic_out(zh.float().mean(1))
            return torch.tanh(o[:, :3]) * self.cfg.trans_norm_m, o[:, 3:] + self.rot6d_offset

    def _gate(self, z: torch.Tensor, fused: dict, T_hyp: torch.Tensor) -> dict:
        """Gated dual head: blend the fused update with a haptic-only one by a learned per-sample gate."""
        dt_h, dr_h = self.haptic_update(z[:, self.n_visual_tokens :])
        with torch.autocast(device_type=z.device.type, enabled=False):
            g = torch.sigmoid(self.gate(z.float().mean(1)))  # B,1
            dt = g * fused["dt"] + (1 - g) * dt_h
            dr6d = g * fused["dr6d"] + (1 - g) * dr_h
            T = T_hyp.to(dt.device)
            T_new = egocentric_update(T, dt.to(T.dtype), rot6d_to_matrix(dr6d.to(T.dtype)))
        return {
            "dt": dt,
            "dr6d": dr6d,
            "T_new": T_new,
            "gate": g[:, 0],
            "dt_fused": fused["dt"],
            "dr6d_fused": fused["dr6d"],
            "dt_haptic": dt_h,
            "dr6d_haptic": dr_h,
        }

    # --- forward --------------------------------------------------------------------------------------------
    def forward(
        self,
        A: torch.Tensor,
        B_obs: torch.Tensor,
        haptics: torch.Tensor | None,
        T_hyp: torch.Tensor,
        return_attention: bool = False,
        zero_modalities=(),
    ) -> dict:
        """One refinement step.

        Args:
            A: B,6,S,S rendered crops at T_hyp (RGB/255, normalised XYZ), see `make_crops`.
            B_obs: B,6,S,S observed crops in the same windows.
            haptics: B,J,TAU,C raw haptic tensors (normalised inside), or None for V-only.
            T_hyp: B,4,4 hypotheses `T_cam_obj`.
            return_attention: also return attention shares (costs nothing when False).
            zero_modalities: haptic modalities to zero at inference ("proprio", "ft", "contact", "all").

        Returns:
            dict with "dt" B,3 (m, camera axes), "dr6d" B,6, "T_new" B,4,4 (T_hyp's dtype) and, with
            return_attention, "attn": {"trans", "rot": B,H,2 [visual, haptic] shares of attention mass
            (averaged over queries, summing to 1 per head); "trans_keys", "rot_keys": B,H,N per token;
            "n_visual": L}. A gated model also returns "gate" (B,) and the branches' "dt_fused", "dr6d_fused",
            "dt_haptic", "dr6d_haptic"; a model with an object focus "mask_logits" (B,1,S,S).
        """
        z, mask_logits = self._tokens(A, B_obs, haptics, zero_modalities)
        out = self.heads(z, T_hyp, return_attention)
        if mask_logits is not None:
            out["mask_logits"] = mask_logits
        return out

    def with_touch(self, h: torch.Tensor, T_hyp, touch) -> torch.Tensor:
        """Raw haptics B,J,TAU,7 with the touch channels at the hypotheses T_hyp (B,4,4) appended: B,J,TAU,15
        (`touch`: the frame's `kinefuse.data.touch.Touch`; None gives zeros, the hand's pose unknown)."""
        if touch is None:
            g = h.new_zeros(*h.shape[:-1], N_TOUCH)
        else:
            T = T_hyp.detach().cpu().numpy() if isinstance(T_hyp, torch.Tensor) else np.asarray(T_hyp)
            g = torch.from_numpy(touch.channels(T.reshape(-1, 4, 4))).to(h)
        return torch.cat((h, g.expand(*h.shape[:-1], N_TOUCH)), dim=-1)

    # --- inference ------------------------------------------------------------------------------------------
    def inference_copy(self) -> Refiner:
        """A copy in eval mode with the CNN's BatchNorms folded into their convolutions
        (`visual.fuse_conv_bn`) and its convolution weights in channels-last memory, the layout of the
        activations (`VisualEncoder.forward`), so no convolution converts its weights every call: the same
        refinement, faster; for the Tracker. Not for training or saving (safetensors wants contiguous
        weights)."""
        import copy

        from kinefuse.models.visual import fuse_conv_bn

        return fuse_conv_bn(copy.deepcopy(self).eval()).to(memory_format=torch.channels_last)

    @torch.inference_mode()
    def refine(
        self,
        rgb,
        depth,
        K,
        T_init,
        haptics,
        tool,
        iterations: int = 2,
        renderer=None,
        autocast: bool = False,
        zero_modalities=(),
        timings: dict | None = None,
        touch=None,
    ) -> list:
        """Render-and-compare refinement of one frame (or a batch of hypotheses), `iterations` passes.

        Pass i renders the object at pass i-1's output (the first at T_init), crops the observation in that
        window and refines. Runs in eval mode (the previous mode is restored).

        Args:
            rgb: H,W,3 uint8 image (or B,H,W,3); depth: H,W m (or B,H,W), 0 = invalid; K: 3x3 (or B,3,3).
            T_init: 4,4 or B,4,4 hypotheses `T_cam_obj`.
            haptics: J,TAU,C or B,J,TAU,C raw haptics (None for V-only).
            tool: the kinefuse.objects.Tool being tracked.
            iterations: refinement passes (the paper: 2).
            renderer: a HypothesisRenderer to reuse (default: the cached one for this tool and crop size).
            autocast: run the network under bfloat16 autocast.
            zero_modalities: haptic modalities zeroed at inference.
            timings: if a dict, per-iteration wall times (ms) are appended to its lists "render", "crop"
                (warp and XYZ maps) and "network".
            touch: for a model with `cfg.touch`, the frame's `kinefuse.data.touch.Touch`: every pass appends
                the touch channels at its own hypothesis to the raw haptics; None gives zeros (the hand's
                pose unknown). Ignored by other models.

        Returns:
            list of `iterations` poses, each shaped as T_init (numpy float64 if T_init is numpy, else torch);
            fewer when an iteration's pose is not renderable (non-finite or behind the camera: a diverged
            refinement), which then is the last one returned.
        """
        from kinefuse.errors import InputError
        from kinefuse.models.crops import make_crops, renderable

        if isinstance(iterations, bool) or not isinstance(iterations, int) or iterations < 1:
            raise InputError(f"iterations: expected an int >= 1, got {iterations!r}")
        as_numpy = isinstance(T_init, np.ndarray)
        T = torch.as_tensor(np.asarray(T_init) if as_numpy else T_init, dtype=torch.float64)
        single = T.dim() == 2
        T = T.reshape(-1, 4, 4)
        h = None
        if self.haptic is not None:
            if haptics is None:
                raise InputError(f"haptics: required by the {self.cfg.encoder!r} refiner")
            h = torch.as_tensor(np.asarray(haptics) if isinstance(haptics, np.ndarray) else haptics).float()
            h = h.reshape(-1, *h.shape[-3:])
            if len(h) not in (1, len(T)):
                raise InputError(f"haptics: {len(h)} samples for {len(T)} hypotheses")
            h = h.expand(T.shape[0], -1, -1, -1)
        with_touch = h is not None and self.cfg.touch
        device = next(self.parameters()).device
        # switching modes walks every submodule (~1 ms at batch 1): only when the model is in training mode
        was_training = self.training
        if was_training:
            self.eval()
        poses = []
        try:
            for _ in range(iterations):
                if poses and not renderable(T):  # diverged: the caller keeps its previous estimate
                    break
                A, B_obs, _ = make_crops(
                    rgb,
                    depth,
                    K,
                    T,
                    tool,
                    self.cfg.crop_px,
                    crop_ratio=self.cfg.crop_ratio,
                    renderer=renderer,
                    timings=timings,
                )
                t_net = time.perf_counter()
                h_in = self.with_touch(h, T, touch) if with_touch else h
                with torch.autocast(device.type, dtype=torch.bfloat16, enabled=autocast):
                    out = self.forward(
                        A.to(device),
                        B_obs.to(device),
                        None if h_in is None else h_in.to(device),
                        T.to(device, torch.float32),
                        zero_modalities=zero_modalities,
                    )
                # Compose in float64 from the predicted deltas so that chained iterations stay exact.
                T = egocentric_update(
                    T, out["dt"].double().cpu(), rot6d_to_matrix(out["dr6d"].double().cpu())
                )
                poses.append(T[0] if single else T)
                if timings is not None:
                    timings.setdefault("network", []).append((time.perf_counter() - t_net) * 1e3)
        finally:
            if was_training:
                self.train()
        return [p.numpy() for p in poses] if as_numpy else poses
