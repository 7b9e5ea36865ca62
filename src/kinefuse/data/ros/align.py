"""Time alignment: each stream of a recording sampled at the camera frames (header stamps, nanoseconds).

Depth is the message nearest in time to a colour frame, at most `max_image_skew_s` away; joint states,
contact and wrenches the latest message at or before the frame, at most `max_age_s` old; the ground-truth
pose the nearest, at most `max_age_s` away. The palm pose is a chain of the static tf tree.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from kinefuse.data.ros.topics import NS, TopicMap
from kinefuse.errors import InputError


@dataclass
class _Stream:
    topic: str
    stamps: list[int] = field(default_factory=list)
    values: list[Any] = field(default_factory=list)

    def add(self, stamp: int, value: Any) -> None:
        if self.stamps and stamp <= self.stamps[-1]:
            raise InputError(
                f"topic {self.topic}: header stamp of message {len(self.stamps)} "
                f"({stamp / NS:.6f} s) is not after the previous one ({self.stamps[-1] / NS:.6f} s); "
                "stamps must increase"
            )
        self.stamps.append(stamp)
        self.values.append(value)

    def array(self) -> np.ndarray:
        return np.asarray(self.stamps, dtype=np.int64)


def _latest(stream: _Stream, frames_ns: np.ndarray, max_age_ns: int) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the index of the latest message at or before it and whether it is at most max_age old."""
    st = stream.array()
    idx = np.searchsorted(st, frames_ns, side="right") - 1
    ok = idx >= 0
    ok[ok] = frames_ns[ok] - st[idx[ok]] <= max_age_ns
    return np.maximum(idx, 0), ok


def _nearest(stream: _Stream, frames_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the index of the nearest message and |its stamp - the frame's| (ns)."""
    st = stream.array()
    hi = np.clip(np.searchsorted(st, frames_ns), 0, len(st) - 1)
    lo = np.clip(hi - 1, 0, len(st) - 1)
    pick = np.where(np.abs(st[lo] - frames_ns) <= np.abs(st[hi] - frames_ns), lo, hi)
    return pick, np.abs(st[pick] - frames_ns)


def _unsynced(topic: str, what: str, t: int, frames_ns: np.ndarray, limit_s: float) -> InputError:
    rel = (frames_ns[t] - frames_ns[0]) / NS
    return InputError(
        f"topic {topic}: no {what} within {limit_s * 1e3:.0f} ms of camera frame {t} (t = {rel:.3f} s); "
        "the streams are not synchronised (check the clocks, or raise the tolerance in the topic map)"
    )


def _age_ns(topics: TopicMap) -> int:
    """`max_age_s` in nanoseconds."""
    return int(round(topics.max_age_s * NS))


def _tf_chain(transforms: dict[str, tuple[str, np.ndarray]], parent: str, child: str) -> np.ndarray | None:
    """T_parent_child from a static tf tree {child: (parent, T_parent_child)}; None when not connected."""

    def to_root(frame: str) -> list[tuple[str, np.ndarray]]:
        chain, seen = [(frame, np.eye(4))], {frame}
        T = np.eye(4)
        while frame in transforms and transforms[frame][0] not in seen:
            p, T_pf = transforms[frame]
            T = T_pf @ T  # T_p_start
            frame = p
            seen.add(frame)
            chain.append((frame, T.copy()))
        return chain  # (ancestor, T_ancestor_start)

    a = dict(to_root(parent))
    for anc, T_anc_child in to_root(child):
        if anc in a:
            return np.linalg.inv(a[anc]) @ T_anc_child
    return None


def _align_depth(
    where: str, topics: TopicMap, stream: _Stream, frames_ns: np.ndarray, hw: tuple[int, int]
) -> list[np.ndarray]:
    """Per frame, the depth image nearest in time (at most `max_image_skew_s` away), of the colour's size."""
    skew_ns = int(round(topics.max_image_skew_s * NS))
    dpick, dgap = _nearest(stream, frames_ns)
    bad = np.nonzero(dgap > skew_ns)[0]
    if bad.size:
        raise _unsynced(topics.depth, "depth image", int(bad[0]), frames_ns, topics.max_image_skew_s)
    depth = [stream.values[i] for i in dpick]
    H, W = hw
    for d in depth:
        if d.shape != (H, W):
            raise InputError(
                f"{where}: topic {topics.depth}: depth is {d.shape[1]}x{d.shape[0]}, colour {W}x{H} "
                "(record the depth aligned to colour)"
            )
    return depth


def _align_joints(
    where: str, topics: TopicMap, stream: _Stream, frames_ns: np.ndarray, names: list[str]
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Per frame, the hand's joint positions and velocities (in the order of `names`) of the latest
    JointState, and whether the velocities were recorded (else: finite differences at the camera rate)."""
    idx, ok = _latest(stream, frames_ns, _age_ns(topics))
    if not ok.all():
        raise _unsynced(topics.joint_states, "joint state", int(np.argmin(ok)), frames_ns, topics.max_age_s)
    T, J = len(frames_ns), len(names)
    joint_pos = np.zeros((T, J))
    joint_vel = np.zeros((T, J))
    have_vel = True
    order_cache: dict[tuple[str, ...], np.ndarray] = {}
    for t, i in enumerate(idx):
        msg_names, pos, vel = stream.values[i]
        key = tuple(msg_names)
        if key not in order_cache:
            missing = [n for n in names if n not in msg_names]
            if missing:
                raise InputError(f"{where}: topic {topics.joint_states}: joint {missing[0]!r} is missing")
            order_cache[key] = np.array([msg_names.index(n) for n in names])
        o = order_cache[key]
        if len(pos) != len(msg_names):
            raise InputError(
                f"{where}: topic {topics.joint_states}: {len(pos)} positions for {len(msg_names)} names"
            )
        joint_pos[t] = pos[o]
        if len(vel) == len(msg_names):
            joint_vel[t] = vel[o]
        else:
            have_vel = False
    if not have_vel:  # no velocities recorded: finite differences at the camera rate
        ts = (frames_ns - frames_ns[0]) / NS
        joint_vel = np.gradient(joint_pos, ts, axis=0) if T > 1 else np.zeros_like(joint_pos)
    return joint_pos, joint_vel, have_vel


def _align_contact(
    where: str, topics: TopicMap, stream: _Stream, frames_ns: np.ndarray, names: list[str], hand_name: str
) -> np.ndarray:
    """Per frame and joint, 1 where the latest contact message lists the joint with a position > 0.5."""
    contact = np.zeros((len(frames_ns), len(names)), np.uint8)
    idx, ok = _latest(stream, frames_ns, _age_ns(topics))
    if not ok.all():
        raise _unsynced(topics.contact, "contact message", int(np.argmin(ok)), frames_ns, topics.max_age_s)
    for t, i in enumerate(idx):
        msg_names, pos, _ = stream.values[i]
        for n, v in zip(msg_names, pos, strict=False):
            if n not in names:
                raise InputError(f"{where}: topic {topics.contact}: {n!r} is not a joint of hand {hand_name}")
            contact[t, names.index(n)] = 1 if v > 0.5 else 0
    return contact


def _align_wrenches(
    topics: TopicMap,
    streams: dict[str, _Stream],
    wrench_topics: dict[str, str],
    frames_ns: np.ndarray,
    names: list[str],
) -> tuple[np.ndarray, np.ndarray, dict[str, int]]:
    """Per frame, each F/T joint's force of the latest wrench; a missing, stale or non-finite one is
    ft_available = 0 (force 0). Returns (force, ft_available, {joint: frames without a reading})."""
    T, J = len(frames_ns), len(names)
    force = np.zeros((T, J, 3))
    ft_available = np.zeros((T, J), np.uint8)
    dropouts = {}
    for joint, topic in wrench_topics.items():
        j = names.index(joint)
        idx, ok = _latest(streams[topic], frames_ns, _age_ns(topics))
        f = np.stack(streams[topic].values)[idx]
        ok &= np.all(np.isfinite(f), axis=1)
        force[ok, j] = f[ok]
        ft_available[ok, j] = 1
        dropouts[joint] = int((~ok).sum())
    return force, ft_available, dropouts


def _align_ground_truth(topics: TopicMap, stream: _Stream, frames_ns: np.ndarray) -> np.ndarray:
    """Per frame, the ground-truth pose nearest in time (at most `max_age_s` away), (T, 4, 4)."""
    pick, gap = _nearest(stream, frames_ns)
    bad = np.nonzero(gap > _age_ns(topics))[0]
    if bad.size:
        raise _unsynced(topics.ground_truth, "ground-truth pose", int(bad[0]), frames_ns, topics.max_age_s)
    return np.stack([stream.values[i] for i in pick])
