"""Numeric precision of the refiner on this machine."""

from __future__ import annotations

from pathlib import Path


def cpu_has_bf16() -> bool:
    """True on CPUs with native bfloat16 matrix units (AMX or AVX512-BF16)."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags
