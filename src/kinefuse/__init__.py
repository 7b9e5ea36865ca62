"""KineFuse: visuo-haptic 6D pose tracking of tools held by multi-fingered hands."""

__version__ = "0.1.0"
