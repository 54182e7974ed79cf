"""What the machine's processor offers: bfloat16 and int8 matrix units (AMX, AVX-512 BF16 / VNNI)."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path


@lru_cache(maxsize=1)
def cpu_flags() -> frozenset:
    """The feature flags /proc/cpuinfo lists (empty where it cannot be read)."""
    try:
        return frozenset(Path("/proc/cpuinfo").read_text().split())
    except OSError:
        return frozenset()


def cpu_has_bf16() -> bool:
    """True where /proc/cpuinfo lists ``amx_bf16`` or ``avx512_bf16`` (bfloat16 products run on matrix units)."""
    return bool({"amx_bf16", "avx512_bf16"} & cpu_flags())


def cpu_has_int8() -> bool:
    """True where /proc/cpuinfo lists ``amx_int8``, ``avx512_vnni`` or ``avx_vnni`` (int8 products with int32
    sums on matrix or vector units)."""
    return bool({"amx_int8", "avx512_vnni", "avx_vnni"} & cpu_flags())
