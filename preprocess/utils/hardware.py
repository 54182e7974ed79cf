"""What the machine's processor offers: bfloat16 and int8 matrix units (AMX, AVX-512 BF16 / VNNI).

A unit counts only where oneDNN may use it: ``ONEDNN_MAX_CPU_ISA`` (or its older name ``DNNL_MAX_CPU_ISA``)
caps the instruction sets oneDNN dispatches to, so with ``ONEDNN_MAX_CPU_ISA=AVX2`` a newer CPU runs the AVX2
float32 kernels and ``auto`` precisions resolve as on an AVX2-only CPU (a training still does not reproduce an
AVX2 machine's run: measured in docs/training.md).
"""

from __future__ import annotations

import os
from functools import lru_cache
from pathlib import Path

# oneDNN's ISA names and their bit masks: each ISA's mask contains the masks of the ISAs it extends
ONEDNN_ISA_MASKS = {
    "SSE41": 0x1,
    "AVX": 0x3,
    "AVX2": 0x7,
    "AVX2_VNNI": 0xF,
    "AVX2_VNNI_2": 0x1F,
    "AVX512_CORE": 0x27,
    "AVX512_CORE_VNNI": 0x67,
    "AVX512_CORE_BF16": 0xE7,
    "AVX10_1_512": 0x1EF,
    "AVX512_CORE_FP16": 0x1EF,
    "AVX10_1_512_AMX": 0xFEF,
    "AVX512_CORE_AMX": 0xFEF,
    "AVX10_1_512_AMX_FP16": 0x1FEF,
    "AVX512_CORE_AMX_FP16": 0x1FEF,
}

# /proc/cpuinfo flag -> the oneDNN ISA whose kernels use it
_UNIT_ISA = {
    "avx512_bf16": "AVX512_CORE_BF16",
    "amx_bf16": "AVX512_CORE_AMX",
    "avx512_vnni": "AVX512_CORE_VNNI",
    "avx_vnni": "AVX2_VNNI",
    "amx_int8": "AVX512_CORE_AMX",
}


@lru_cache(maxsize=1)
def cpu_flags() -> frozenset:
    """The feature flags /proc/cpuinfo lists (empty where it cannot be read)."""
    try:
        return frozenset(Path("/proc/cpuinfo").read_text().split())
    except OSError:
        return frozenset()


def onednn_isa_cap() -> int | None:
    """Bit mask of the highest ISA oneDNN may dispatch to, from ``ONEDNN_MAX_CPU_ISA`` / ``DNNL_MAX_CPU_ISA``;
    None where unset, ``ALL`` / ``DEFAULT``, or a name oneDNN does not know (oneDNN then applies no cap)."""
    value = os.environ.get("ONEDNN_MAX_CPU_ISA") or os.environ.get("DNNL_MAX_CPU_ISA") or ""
    return ONEDNN_ISA_MASKS.get(value.strip().upper())


def _usable(flag: str) -> bool:
    if flag not in cpu_flags():
        return False
    cap = onednn_isa_cap()
    need = ONEDNN_ISA_MASKS[_UNIT_ISA[flag]]
    return cap is None or cap & need == need


def cpu_has_bf16() -> bool:
    """True where /proc/cpuinfo lists ``amx_bf16`` or ``avx512_bf16`` (bfloat16 products run on matrix units)
    and the oneDNN ISA cap allows it."""
    return _usable("amx_bf16") or _usable("avx512_bf16")


def cpu_has_int8() -> bool:
    """True where /proc/cpuinfo lists ``amx_int8``, ``avx512_vnni`` or ``avx_vnni`` (int8 products with int32
    sums on matrix or vector units) and the oneDNN ISA cap allows it."""
    return _usable("amx_int8") or _usable("avx512_vnni") or _usable("avx_vnni")
