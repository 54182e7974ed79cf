"""Exact nearest-neighbour descriptor matching with Lowe's ratio test and a mutual check (PyTorch).

Squared distances come out of one GEMM on augmented descriptors, ``[a, |a|^2, 1] . [-2b, 1, |b|^2]``, so no
N x M temporary beyond the distance block itself. Rows are processed in blocks (memory stays
``block x M`` floats, and each block is reduced while it is still in cache); the column minima for the
mutual check are carried across blocks as values only: a's best match b is mutual when their distance
equals b's column minimum (exact ties would pass both ways; they do not occur with real descriptors).

SIFT descriptors are integers 0..255, so every squared distance is an integer below 2^24 and the float32
GEMM is exact. ``precision="bf16"`` (``auto`` on CPUs with bfloat16 matrix units) runs the product on those
units instead: uint8 values are exact in bfloat16 and the products are summed in float32, but each dot product
comes out rounded to bfloat16 (8 significant bits); measured slower than float32 here so far (the per-column
candidates and the gathers cost more than the product saves), so fp32 is the default. Those approximate
distances only choose candidates: the
``CANDIDATES`` nearest per row and per column are re-scored exactly in float32, and a row or column is accepted
only if its first non-candidate, lowered by a bound on the rounding error, cannot beat the exact second-best
(row) or minimum (column); the few that fail are computed exactly. The matches, ratios and mutual checks are
therefore identical to the float32 matcher's, bit for bit (tests/test_matching.py).
"""

from __future__ import annotations

import numpy as np
import torch

from preprocess.geometry import ransac
from preprocess.utils.conf import merge_conf
from preprocess.utils.h5io import SNIPPET_LENGTH

# precision fp32 by default: the bf16 path is exact but measured slower (README, "Matching speed and accuracy")
DEFAULT_CONF = dict(ratio=0.8, mutual=True, block_rows=512, precision="fp32")
PRECISIONS = ("auto", "fp32", "bf16")
CANDIDATES = 4  # approximate nearest neighbours re-scored exactly, per row and per column (bf16 path)
# bound on the relative error of a bfloat16-rounded dot product (round to nearest: 2^-8; twice that, for margin)
BF16_RELATIVE_ERROR = 2.0**-7


def resolve_matching_precision(name: str) -> str:
    """fp32 or bf16: ``auto`` is bf16 where the CPU has bfloat16 matrix units."""
    if name not in PRECISIONS:
        raise ValueError(f"matching precision must be one of {PRECISIONS}, got {name!r}")
    if name != "auto":
        return name
    from preprocess.utils.hardware import cpu_has_bf16

    return "bf16" if cpu_has_bf16() else "fp32"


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
    ``mutual``, a is also b's nearest neighbour in a. ``precision`` bf16 (integer-valued descriptors only, such
    as SIFT's uint8) chooses candidates on bfloat16 matrix units and gives the identical result.
    """
    na, nb = len(desc_a), len(desc_b)
    if na == 0 or nb < 2:
        return np.zeros((0, 2), np.int32), np.zeros(0, np.float32)
    precision = resolve_matching_precision(precision)
    if precision == "bf16" and nb > CANDIDATES and na > CANDIDATES:
        return _match_bf16(desc_a, desc_b, ratio, mutual, block_rows)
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
    keep = ratios < ratio
    if mutual:
        keep &= d1 <= col_min[best]
    ia = torch.nonzero(keep).squeeze(1)
    matches = torch.stack([ia, best[ia]], 1).numpy().astype(np.int32)
    return matches, ratios[ia].numpy().astype(np.float32)


def _integer_descriptors(desc: np.ndarray) -> torch.Tensor:
    d = np.asarray(desc)
    if d.dtype != np.uint8 and not (np.all(d == np.round(d)) and d.min() >= 0 and d.max() <= 255):
        raise ValueError("bf16 matching needs integer descriptors in 0..255 (SIFT's uint8)")
    return torch.from_numpy(np.ascontiguousarray(d, dtype=np.float32))


def _match_bf16(desc_a, desc_b, ratio, mutual, block_rows) -> tuple[np.ndarray, np.ndarray]:
    """``match_descriptors`` with the product on bfloat16 units and exact re-scoring (module docstring)."""
    A, B = _integer_descriptors(desc_a), _integer_descriptors(desc_b)
    na, nb, k = len(A), len(B), CANDIDATES
    a2, b2 = (A * A).sum(1), (B * B).sum(1)  # exact: integers below 2^24
    Ab, Bt = A.bfloat16(), B.bfloat16().t().contiguous()
    # |approximate - exact| squared distance <= 2 * rel * |a . b| <= 2 * rel * |a| |b| (+ float32 slack)
    bound_a = 2.0 * BF16_RELATIVE_ERROR * a2.sqrt() * b2.sqrt().max() + 8.0
    bound_b = 2.0 * BF16_RELATIVE_ERROR * b2.sqrt() * a2.sqrt().max() + 8.0
    best = torch.empty(na, dtype=torch.int64)
    d1, d2 = torch.empty(na), torch.empty(na)
    col_vals = torch.full((k + 1, nb), float("inf"))
    col_rows = torch.zeros((k + 1, nb), dtype=torch.int64)
    for r0 in range(0, na, block_rows):
        rows = slice(r0, min(r0 + block_rows, na))
        E = a2[rows, None] + b2[None, :] - 2.0 * (Ab[rows] @ Bt).float()  # approximate squared distances
        vals, idx = torch.topk(E, k + 1, dim=1, largest=False, sorted=True)
        cand = idx[:, :k]
        exact = a2[rows, None] + b2[cand] - 2.0 * (A[rows, None, :] * B[cand]).sum(-1)
        ev, order = exact.sort(1)
        best[rows], d1[rows], d2[rows] = cand.gather(1, order[:, :1])[:, 0], ev[:, 0], ev[:, 1]
        unsure = torch.nonzero(vals[:, k] - bound_a[rows] < ev[:, 1]).squeeze(1) + r0
        if len(unsure):  # a non-candidate might be among the two nearest: score those rows exactly
            D = a2[unsure, None] + b2[None, :] - 2.0 * (A[unsure] @ B.t())
            v, i = torch.topk(D, 2, dim=1, largest=False, sorted=True)
            best[unsure], d1[unsure], d2[unsure] = i[:, 0], v[:, 0], v[:, 1]
        if mutual:
            m = min(k + 1, E.shape[0])
            bv, bi = torch.topk(E, m, dim=0, largest=False, sorted=True)
            allv, allr = torch.cat([col_vals, bv]), torch.cat([col_rows, bi + r0])
            col_vals, pick = torch.topk(allv, k + 1, dim=0, largest=False, sorted=True)
            col_rows = allr.gather(0, pick)
    ratios = d1.clamp_min(0).sqrt() / d2.clamp_min(1e-12).sqrt()
    keep = ratios < ratio
    if mutual:
        cand = col_rows[:k]  # (k, nb) rows nearest to each column, approximately
        exact = a2[cand] + b2[None, :] - 2.0 * (A[cand] * B[None, :, :]).sum(-1)
        col_min = exact.amin(0)
        unsure = torch.nonzero(col_vals[k] - bound_b < col_min).squeeze(1)
        if len(unsure):
            col_min[unsure] = (a2[:, None] + b2[None, unsure] - 2.0 * (A @ B[unsure].t())).amin(0)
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
