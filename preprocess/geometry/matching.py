"""Exact nearest-neighbour descriptor matching with Lowe's ratio test and a mutual check (PyTorch, float32).

Squared distances come out of one GEMM on augmented descriptors, ``[a, |a|^2, 1] . [-2b, 1, |b|^2]``, so no
N x M temporary beyond the distance block itself. Rows are processed in blocks (memory stays
``block x M`` floats, and each block is reduced while it is still in cache); the column minima for the
mutual check are carried across blocks as values only: a's best match b is mutual when their distance
equals b's column minimum (exact ties would pass both ways; they do not occur with real descriptors).
"""

from __future__ import annotations

import numpy as np
import torch

from preprocess.geometry import ransac
from preprocess.utils.conf import merge_conf
from preprocess.utils.h5io import SNIPPET_LENGTH

DEFAULT_CONF = dict(ratio=0.8, mutual=True, block_rows=512)


def _augment(desc: np.ndarray, side: str) -> torch.Tensor:
    d = torch.from_numpy(np.ascontiguousarray(desc, dtype=np.float32))
    sq = (d * d).sum(1, keepdim=True)
    one = torch.ones_like(sq)
    return torch.cat([d, sq, one], 1) if side == "a" else torch.cat([-2.0 * d, one, sq], 1)


@torch.no_grad()
def match_descriptors(
    desc_a: np.ndarray, desc_b: np.ndarray, ratio: float = 0.8, mutual: bool = True, block_rows: int = 512
) -> tuple[np.ndarray, np.ndarray]:
    """Match descriptors of image a to image b.

    Returns ``matches`` (M, 2) int32 (index in a, index in b) and ``dist_ratio`` (M,) float32, the ratio of the
    best to the second-best L2 distance. A match is kept if that ratio is below ``ratio`` and, with
    ``mutual``, a is also b's nearest neighbour in a.
    """
    na, nb = len(desc_a), len(desc_b)
    if na == 0 or nb < 2:
        return np.zeros((0, 2), np.int32), np.zeros(0, np.float32)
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
    )
    rconf = dict(conf["ransac"])
    rconf["seed"] = ransac.pair_seed(rconf["seed"], key)
    res = ransac.ransac_fundamental(fa["keypoints"][matches[:, 0]], fb["keypoints"][matches[:, 1]], **rconf)
    res["matches"] = matches
    return res
