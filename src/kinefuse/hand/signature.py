"""A hand's signature: what a dataset and a trained model record about the hand, and how two are compared.

`hand_record(hand)` is what the dataset manifest and a run's config.json store under "hand":
`{"signature": hand_signature(hand), "source": {"urdf", "sensing", "palm", "package_path", "default"}}`. The
signature holds the URDF digest, the joint layout, the sensing layout (F/T and contact joints, fingertip
radii) and the finger-pair features; the source says how to load the hand again (`hand_from_record`).
`signature_difference(trained, given)` names, in one line, the first way two hands differ that matters to a
model (joint count, fingers, sensing, pair features, then the URDF itself), or None. Records without a
signature (checkpoints from before signatures existed) mean our hand: `record_signature(None)`.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np

from kinefuse.errors import InputError

SIGNATURE_VERSION = 1
_PAIR_ATOL = 1e-4  # pair features agreeing to this are the same (they are stored rounded to 1e-6)


def _sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def hand_signature(hand) -> dict:
    """JSON-ready signature of a HandSpec (see the module docstring)."""
    return {
        "version": SIGNATURE_VERSION,
        "name": str(hand.name),
        "urdf_sha256": _sha256(hand.urdf_path),
        "palm_link": hand.palm_link,
        "joint_names": list(hand.joint_names),
        "fingers": [
            {
                "name": f.name,
                "n_joints": len(f.joints),
                "tip_link": f.tip_link,
                "tip_radius_m": round(float(f.tip_radius), 6),
                "contact": bool(f.contact),
            }
            for f in hand.fingers
        ],
        "ft_joints": [int(i) for i in np.flatnonzero(hand.ft_mask)],
        "contact_joints": [int(i) for i in np.flatnonzero(hand.contact_mask)],
        "pair_feature_names": list(hand.pair_feature_names),
        "pair_features": np.asarray(hand.pair_features, dtype=np.float64).round(6).tolist(),
    }


def hand_record(
    hand,
    sensing: str | Path | None = None,
    palm: str | None = None,
    package_path: tuple[str, ...] | list[str] = (),
) -> dict:
    """The "hand" entry of a manifest or config.json: signature and how to load the hand again."""
    from kinefuse.hand.constants import KINEFUSE_HAND_URDF

    default = Path(hand.urdf_path).resolve() == KINEFUSE_HAND_URDF.resolve() and sensing is None
    return {
        "signature": hand_signature(hand),
        "source": {
            "default": bool(default and palm is None),
            "urdf": str(Path(hand.urdf_path).resolve()),
            "sensing": None if sensing is None else str(Path(sensing).resolve()),
            "palm": palm,
            "package_path": [str(p) for p in package_path],
        },
    }


def default_signature() -> dict:
    """The signature of our hand (`load_hand()`)."""
    from kinefuse.hand.load import load_hand

    return hand_signature(load_hand())


def record_signature(record) -> dict:
    """The signature in a "hand" entry; our hand's for an entry without one (None, or a bare name)."""
    if isinstance(record, dict) and isinstance(record.get("signature"), dict):
        return record["signature"]
    return default_signature()


def hand_from_record(record, where: str = "hand record"):
    """Load the hand a "hand" entry describes and check that it still has the recorded signature.

    Args:
        record: a `hand_record` dict; None or a bare name means our hand.
        where: what holds the record (for messages), e.g. the manifest's path.

    Raises:
        InputError: the URDF is gone or the hand loaded now differs from the recorded one.
    """
    from kinefuse.hand.load import load_hand

    if not isinstance(record, dict) or not isinstance(record.get("source"), dict):
        return load_hand()
    src = record["source"]
    if src.get("default"):
        hand = load_hand()
    else:
        if not Path(src["urdf"]).is_file():
            raise InputError(f"{where}: the hand's URDF {src['urdf']} no longer exists")
        pkg = src.get("package_path") or None
        hand = load_hand(src["urdf"], src.get("sensing"), palm=src.get("palm"), package_path=pkg)
    diff = signature_difference(record_signature(record), hand_signature(hand))
    if diff is not None:
        raise InputError(f"{where}: the hand in {src.get('urdf')} is no longer the recorded one: {diff}")
    return hand


def _fmt_joints(sig: dict, idx: list[int]) -> str:
    names = sig.get("joint_names") or []
    return "[" + ", ".join(names[i] if i < len(names) else str(i) for i in idx) + "]"


def signature_difference(trained: dict, given: dict) -> str | None:
    """The first difference between two signatures that matters to a model, in one line; None if the same.

    Args:
        trained: the signature the model (or dataset) was made with.
        given: the signature of the hand offered now.
    """
    a, b = trained, given
    lead = f"hand {b.get('name')!r} is not the hand the model was trained on ({a.get('name')!r})"
    na, nb = len(a["joint_names"]), len(b["joint_names"])
    if na != nb:
        return f"{lead}: {nb} joints, trained on {na}"
    fa = [f["n_joints"] for f in a["fingers"]]
    fb = [f["n_joints"] for f in b["fingers"]]
    if fa != fb:
        return f"{lead}: joints per finger {fb}, trained on {fa}"
    if a["ft_joints"] != b["ft_joints"]:
        return (
            f"{lead}: F/T sensors on {_fmt_joints(b, b['ft_joints'])}, trained with "
            f"{_fmt_joints(a, a['ft_joints'])}"
        )
    if a["contact_joints"] != b["contact_joints"]:
        return (
            f"{lead}: contact sensors on {_fmt_joints(b, b['contact_joints'])}, trained with "
            f"{_fmt_joints(a, a['contact_joints'])}"
        )
    if a["pair_feature_names"] != b["pair_feature_names"]:
        names_a, names_b = a["pair_feature_names"], b["pair_feature_names"]
        return f"{lead}: finger-pair features {names_b}, trained with {names_a}"
    pa, pb = np.asarray(a["pair_features"], float), np.asarray(b["pair_features"], float)
    if pa.shape != pb.shape:
        return f"{lead}: finger-pair features of shape {pb.shape}, trained with {pa.shape}"
    gap = np.abs(pa - pb)
    if gap.max(initial=0.0) > _PAIR_ATOL:
        i, j, p = np.unravel_index(int(np.argmax(gap)), gap.shape)
        names = [f["name"] for f in b["fingers"]]
        return (
            f"{lead}: finger-pair feature {a['pair_feature_names'][p]!r} of ({names[i]}, {names[j]}) is "
            f"{pb[i, j, p]:.4g}, trained with {pa[i, j, p]:.4g}"
        )
    if a["urdf_sha256"] != b["urdf_sha256"]:
        return (
            f"{lead}: same joint and sensing layout but another URDF (sha256 {b['urdf_sha256'][:12]}..., "
            f"trained with {a['urdf_sha256'][:12]}...)"
        )
    return None
