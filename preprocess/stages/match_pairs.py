"""Stage 2: match the frame pairs a training snippet needs and verify them by 8-point RANSAC -> matches.h5.

For each pair (i, j) of ``snippet_pairs`` (i before j): exact mutual nearest neighbours with Lowe's ratio
test (``matching``), then ``ransac_fundamental`` on the keypoint positions (pixels of the original images).
Each pair's RANSAC seed is derived from the configured seed and the pair key, so results do not depend on
the order in which pairs are processed.
"""

from __future__ import annotations

import os

# Small batched linear algebra (3x3 SVDs) is many times slower with a multithreaded OpenBLAS; the matching
# GEMM runs in torch, which has its own thread pool.
os.environ["OPENBLAS_NUM_THREADS"] = "1"

import argparse  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from preprocess.geometry import matching  # noqa: E402
from preprocess.utils import h5io
from preprocess.utils.code_version import code_version  # noqa: E402
from preprocess.utils.conf import parse_conf_json
from preprocess.utils.errors import cli_entry, get_logger  # noqa: E402
from preprocess.utils.outputs import check_output_paths

DEFAULT_CONF = matching.PAIR_CONF


def main(conf: dict, features_h5, out_h5, threads: int = 1) -> list[dict]:
    from tqdm import tqdm

    log = get_logger()
    torch.set_num_threads(max(1, threads))
    conf = matching.resolve_pair_conf(conf)
    rows = []
    with h5io.open_cache(features_h5, "features") as feats:
        ids = h5io.frame_ids(feats)
        pairs = h5io.snippet_pairs(ids, conf["snippet_length"])
        code = code_version("preprocess.stages.match_pairs")
        with h5io.atomic_h5(out_h5, conf, code, "matches") as out:
            out.attrs["features_settings"] = feats.attrs["settings"]
            cache: dict[str, dict] = {}
            for i, j in tqdm(pairs, desc="match", disable=None, mininterval=2.0):
                for fid in (i, j):
                    if fid not in cache:
                        cache[fid] = h5io.read_frame_features(
                            feats, fid, ("keypoints", "descriptors"), image_size=False
                        )
                key = h5io.pair_key(i, j)
                res = matching.match_pair(cache[i], cache[j], key, conf)
                h5io.write_pair(out, i, j, res)
                rows.append(
                    dict(
                        pair=key,
                        putative=len(res["matches"]),
                        inliers=res["num_inliers"],
                        verified=res["verified"],
                        reason=res["reason"],
                    )
                )
                # keep only the frames later pairs still need (memory does not grow with the sequence)
                keep = set(ids[max(0, ids.index(j) - conf["snippet_length"]) :])
                for fid in [f for f in cache if f not in keep]:
                    del cache[fid]
            out.attrs["num_pairs"] = len(rows)
            out.attrs["num_unverified"] = sum(not r["verified"] for r in rows)
    inl = [r["inliers"] for r in rows if r["verified"]]
    bad = [r for r in rows if not r["verified"]]
    log.info(
        "%d pairs matched: putative mean %.0f, inliers mean %.0f (min %s), %d unverified -> %s",
        len(rows),
        np.mean([r["putative"] for r in rows]) if rows else 0,
        np.mean(inl) if inl else 0,
        min(inl) if inl else "-",
        len(bad),
        out_h5,
    )
    for r in bad:
        log.warning("pair %s unverified: %s", r["pair"], r["reason"])
    return rows


@cli_entry
def cli(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--features", type=Path, required=True, help="features.h5 of the sequence")
    p.add_argument("--out", type=Path, required=True, help="matches.h5 to write")
    p.add_argument("--conf", default="{}", help="settings as JSON: snippet_length, matching{...}, ransac{...}")
    p.add_argument("--threads", type=int, default=1, help="torch threads for the descriptor GEMM")
    a = p.parse_args(argv)
    check_output_paths(a.out)
    main(parse_conf_json(a.conf), features_h5=a.features, out_h5=a.out, threads=a.threads)


if __name__ == "__main__":
    cli()
