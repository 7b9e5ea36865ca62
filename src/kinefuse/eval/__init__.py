"""Evaluation: pose-error metrics (`kinefuse.eval.metrics`), per-frame and sequential evaluation, reports."""
