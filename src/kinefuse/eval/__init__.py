"""Evaluation of trained models: per-frame and sequential evaluation (the Tracker on held-out episodes), the
open-loop runner, qualitative strips. Pose-error metrics are `kinefuse.geometry.metrics`."""
