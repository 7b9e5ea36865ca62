"""Haptic encoders, one module each; adding one is a new module and one line in `kinefuse.models.registry`.

Every encoder maps normalised haptics B,J,TAU,C to B,n_tokens,D and shares `JointTokenizer`.
"""

from kinefuse.models.haptic.finger_mlp import FingerMLPEncoder
from kinefuse.models.haptic.joint16 import Joint16Encoder
from kinefuse.models.haptic.kinefuse import KineFuseEncoder
from kinefuse.models.haptic.naive import NaiveEncoder
from kinefuse.models.haptic.tokenizer import HapticEncoder, JointTokenizer

__all__ = [
    "HapticEncoder",
    "JointTokenizer",
    "FingerMLPEncoder",
    "Joint16Encoder",
    "KineFuseEncoder",
    "NaiveEncoder",
]
