"""The grasp check of `generate`: an episode that drops the tool is re-simulated with the next seed draw, or
flagged when every attempt drops; a retried episode resumes; the summary counts both."""

from __future__ import annotations

import json

import pytest

import kinefuse.sim
from kinefuse import schema as S
from kinefuse.data import io
from kinefuse.data.generate import episode_seed, generate, retry_seed

ARGS = dict(episodes=1, frames=6, width=64, height=48, seed=7, progress=False)


def _dropping(monkeypatch, drop_seeds):
    """simulate_episode reporting a drop at frame 2 for the seeds in `drop_seeds`; returns the seeds used."""
    real = kinefuse.sim.simulate_episode
    used = []

    def fake(config, seed, **kw):
        used.append(int(seed))
        arrays, attrs = real(config, seed, **kw)
        if seed in drop_seeds:
            arrays = {k: (v[:3] if k not in (S.K, S.T_CAM_PALM) else v) for k, v in arrays.items()}
            attrs = {**attrs, S.ATTR_DROPPED: 1, "drop_frame": 2, "frames": 3}
        return arrays, attrs

    monkeypatch.setattr(kinefuse.sim, "simulate_episode", fake)
    return used


@pytest.mark.slow
def test_a_dropped_episode_is_retried_with_the_next_seed(tmp_path, monkeypatch):
    first = episode_seed(7, "train", 0)
    used = _dropping(monkeypatch, {first})
    summary = generate(tmp_path / "d", **ARGS)
    assert used == [first, retry_seed(first, 1)]
    (rec,) = summary["manifest"]["episodes"]
    assert rec["seed"] == retry_seed(first, 1) and rec["dropped"] == 0 and rec["attempts"] == 2
    assert rec["frames"] == 6 and 0.0 <= rec["contact_share"] <= 1.0
    assert summary["grasp"]["retried_episodes"] == 1 and summary["grasp"]["dropped_episodes"] == 0
    _, attrs = io.read_episode(tmp_path / "d" / rec["file"])
    sim = json.loads(attrs[S.ATTR_SIM_ATTRS])
    assert sim["grasp_attempts"] == 2 and sim["dropped_seeds"] == [first]
    # resume keeps the retried episode (its seed is one of the episode's draws)
    again = generate(tmp_path / "d", resume=True, **ARGS)
    assert again["reused"] == 1 and again["generated"] == 0


@pytest.mark.slow
def test_an_episode_that_always_drops_is_flagged(tmp_path, monkeypatch):
    first = episode_seed(7, "train", 0)
    seeds = {retry_seed(first, a) for a in range(2)}
    _dropping(monkeypatch, seeds)
    summary = generate(tmp_path / "d", drop_retries=1, **ARGS)
    (rec,) = summary["manifest"]["episodes"]
    assert rec["dropped"] == 1 and rec["frames"] == 3 and rec["attempts"] == 2 and rec["seed"] == first
    assert summary["grasp"]["dropped"] == [rec["file"]]
    assert summary["manifest"]["generate_args"]["drop_retries"] == 1
