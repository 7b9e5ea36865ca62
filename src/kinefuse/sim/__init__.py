"""Simulated in-hand tracking data: MuJoCo scene from the hand URDF, haptic sensors read by name, motion
sources, occluders, RGB-D renderer with a depth sensor model, and `simulate_episode`. See docs/simulation.md.
"""

from kinefuse.sim.config import EpisodeConfig
from kinefuse.sim.episode import bench_simulate, simulate_episode
from kinefuse.sim.motions import MOTIONS, make_motion

__all__ = ["MOTIONS", "EpisodeConfig", "bench_simulate", "make_motion", "simulate_episode"]
