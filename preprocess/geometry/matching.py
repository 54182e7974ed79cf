"""Exact nearest-neighbour descriptor matching with Lowe's ratio test and a mutual check (PyTorch).

Squared distances come out of one GEMM on augmented descriptors, ``[a, |a|^2, 1] . [-2b, 1, |b|^2]``, so no
N x M temporary beyond the distance block itself. Rows are processed in blocks (memory stays
``block x M`` floats, and each block is reduced while it is still in cache); the column minima for the
mutual check are carried across blocks as values only: a's best match b is mutual when their distance
equals b's column minimum (exact ties would pass both ways; they do not occur with real descriptors).

SIFT descriptors are integers 0..255, so every squared distance is an integer below 2^24 and the float32
GEMM is exact. ``precision="int8"`` (``auto`` on CPUs with int8 matrix units: AMX-INT8 or AVX-512 VNNI)
runs the product on those units instead, still exactly: with the offset descriptors a - 128 and b - 128 (int8),
a . b = (a - 128) . (b - 128) + 128 (sum a + sum b) - 128^2 d for d dimensions, folded into per-row and
per-column integer terms, so the squared distances come out of an int8 x int8 -> int32 product as exact
integers. The matches,
ratios and mutual checks are therefore identical to the float32 matcher's, bit for bit (tests/test_matching.py),
with no candidates to re-score.
"""

from __future__ import annotations

import numpy as np
import torch

from preprocess.geometry import ransac
from preprocess.utils.conf import merge_conf
from preprocess.utils.h5io import SNIPPET_LENGTH

# auto: the int8 product where the CPU has int8 matrix units; the same matches as fp32 either way
DEFAULT_CONF = dict(ratio=0.8, mutual=True, block_rows=512, precision="auto")
PRECISIONS = ("auto", "fp32", "int8")


def resolve_matching_precision(name: str) -> str:
    """fp32 or int8: ``auto`` is int8 where the CPU has int8 matrix units and torch an int8 product."""
    if name not in PRECISIONS:
        raise ValueError(f"matching precision must be one of {PRECISIONS}, got {name!r}")
    if name != "auto":
        return name
    from preprocess.utils.hardware import cpu_has_int8

    return "int8" if cpu_has_int8() and hasattr(torch, "_int_mm") else "fp32"


def _augment(desc: np.ndarray, side: str) -> torch.Tensor:
    d = torch.from_numpy(np.ascontiguousarray(desc, dtype=np.float32))
    sq = (d * d).sum(1, keepdim=True)
    one = torch.ones_like(sq)
    return torch.cat([d, sq, one], 1) if side == "a" else torch.cat([-2.0 * d, one, sq], 1)


@torch.no_grad()
def match_descriptors(
    desc_a: np.ndarray,
    desc_b: np.ndarray,
    ratio: float = 0.8,
    mutual: bool = True,
    block_rows: int = 512,
    precision: str = "fp32",
) -> tuple[np.ndarray, np.ndarray]:
    """Match descriptors of image a to image b.

    Returns ``matches`` (M, 2) int32 (index in a, index in b) and ``dist_ratio`` (M,) float32, the ratio of the
    best to the second-best L2 distance. A match is kept if that ratio is below ``ratio`` and, with
    ``mutual``, a is also b's nearest neighbour in a. ``precision`` int8 (integer-valued descriptors 0..255
    only, such as SIFT's uint8) runs the product on int8 matrix units and gives the identical result.
    """
    na, nb = len(desc_a), len(desc_b)
    if na == 0 or nb < 2:
        return np.zeros((0, 2), np.int32), np.zeros(0, np.float32)
    precision = resolve_matching_precision(precision)
    if precision == "int8":
        return _match_int8(desc_a, desc_b, ratio, mutual, block_rows)
    A = _augment(desc_a, "a")
    B = _augment(desc_b, "b").t().contiguous()  # (130, nb)
    best = torch.empty(na, dtype=torch.int64)
    d1 = torch.empty(na)
    d2 = torch.empty(na)
    col_min = torch.full((nb,), float("inf"))
    for r0 in range(0, na, block_rows):
        D = A[r0 : r0 + block_rows] @ B  # squared distances, (rows, nb)
        vals, idx = torch.topk(D, 2, dim=1, largest=False, sorted=True)
        best[r0 : r0 + len(D)] = idx[:, 0]
        d1[r0 : r0 + len(D)] = vals[:, 0]
        d2[r0 : r0 + len(D)] = vals[:, 1]
        if mutual:
            col_min = torch.minimum(col_min, torch.amin(D, dim=0))
    ratios = d1.clamp_min(0).sqrt() / d2.clamp_min(1e-12).sqrt()
    return _kept_matches(ratios, d1, best, col_min, ratio, mutual)


def _integer_descriptors(desc: np.ndarray) -> torch.Tensor:
    d = np.asarray(desc)
    if d.dtype != np.uint8 and not (np.all(d == np.round(d)) and d.min() >= 0 and d.max() <= 255):
        raise ValueError("int8 matching needs integer descriptors in 0..255 (SIFT's uint8)")
    return torch.from_numpy(np.ascontiguousarray(d, dtype=np.int32))


def _match_int8(desc_a, desc_b, ratio, mutual, block_rows) -> tuple[np.ndarray, np.ndarray]:
    """``match_descriptors`` with the product on int8 units, exact: |a - b|^2 = r_a + r_b - 2 (a - 128) . (b - 128)
    with r = |x|^2 - 256 sum(x) + 128^2 d for d dimensions (integers; for SIFT's d = 128 every term is below
    2^24 and the sums fit int32)."""
    A, B = _integer_descriptors(desc_a), _integer_descriptors(desc_b)
    na, nb, dim = len(A), len(B), A.shape[1]
    ra = ((A * A).sum(1) - 256 * A.sum(1) + 128 * 128 * dim).int()
    rb = ((B * B).sum(1) - 256 * B.sum(1) + 128 * 128 * dim).int()
    a8, b8 = (A - 128).to(torch.int8), (B - 128).to(torch.int8)
    big = torch.iinfo(torch.int32).max
    best = torch.empty(na, dtype=torch.int64)
    d1, d2 = torch.empty(na, dtype=torch.int32), torch.empty(na, dtype=torch.int32)
    col_min = torch.full((nb,), big, dtype=torch.int32)
    for r0 in range(0, na, block_rows):
        rows = slice(r0, min(r0 + block_rows, na))
        # (b8.t() as a view: measured twice as fast as a contiguous transposed copy)
        D = torch.add(rb[None, :], torch._int_mm(a8[rows], b8.t()), alpha=-2).add_(ra[rows, None])
        if mutual:
            col_min = torch.minimum(col_min, torch.amin(D, dim=0))
        v1, i1 = D.min(1)  # nearest and second nearest: two passes, cheaper than topk here
        D.scatter_(1, i1[:, None], big)
        best[rows], d1[rows], d2[rows] = i1, v1, D.amin(1)
    ratios = d1.float().sqrt() / d2.float().clamp_min(1e-12).sqrt()
    return _kept_matches(ratios, d1, best, col_min, ratio, mutual)


def _kept_matches(ratios, d1, best, col_min, ratio, mutual) -> tuple[np.ndarray, np.ndarray]:
    """(matches (M, 2) int32: index in a, its nearest in b; their ratios (M,) float32) of the rows of a whose
    nearest / second-nearest distance ratio is under ``ratio`` and, with ``mutual``, whose nearest in b has
    them as its nearest too (``d1`` squared distance to the nearest, ``col_min`` each column's smallest)."""
    keep = ratios < ratio
    if mutual:
        keep &= d1 <= col_min[best]
    ia = torch.nonzero(keep).squeeze(1)
    matches = torch.stack([ia, best[ia]], 1).numpy().astype(np.int32)
    return matches, ratios[ia].numpy().astype(np.float32)


PAIR_CONF = dict(
    snippet_length=SNIPPET_LENGTH, matching=DEFAULT_CONF, ransac=ransac.DEFAULT_CONF
)  # the match stage's defaults


def resolve_pair_conf(conf: dict) -> dict:
    """Matching and RANSAC settings of a match stage (its defaults merged in) and its snippet length."""
    out = merge_conf(PAIR_CONF, conf, "match_pairs")
    out["snippet_length"] = int(out["snippet_length"])
    return out


def match_pair(fa: dict, fb: dict, key: str, conf: dict) -> dict:
    """Match and verify one pair given the two frames' feature dicts; matches index (a, b)."""
    mconf = conf["matching"]
    matches, _ = match_descriptors(
        fa["descriptors"],
        fb["descriptors"],
        ratio=mconf["ratio"],
        mutual=mconf["mutual"],
        block_rows=mconf["block_rows"],
        precision=mconf["precision"],
    )
    rconf = dict(conf["ransac"])
    rconf["seed"] = ransac.pair_seed(rconf["seed"], key)
    res = ransac.ransac_fundamental(fa["keypoints"][matches[:, 0]], fb["keypoints"][matches[:, 1]], **rconf)
    res["matches"] = matches
    return res
