"""Downstream manipulation (paper IV-C): the `kinefuse/ToolTipReorient-v0` environment, pose sources, the PPO
policy and its evaluation. See docs/manipulation.md."""
