"""What the machine's processor offers: bfloat16 matrix units (AMX, AVX-512 BF16)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=1)
def cpu_has_bf16() -> bool:
    """True where /proc/cpuinfo lists ``amx_bf16`` or ``avx512_bf16`` (bfloat16 products run on matrix units)."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags
