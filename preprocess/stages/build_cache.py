"""Stage 4: the training cache of one sequence -> train_cache.h5, read by ``train.data.SnippetDataset``.

Contents (kind ``train_cache``; all pixel quantities at the training resolution, default 128 x 416):

- ``images`` (N, H, W, C) uint8, RGB or gray (C = 1), resized with area averaging;
- ``K`` (3, 3) float64, the intrinsics scaled to the training size;
- ``frame_ids`` (N,) UTF-8 strings (``h5io.write_strings``; read with ``h5io.read_strings``);
- ``snippets`` (S, L) int32 frame indices in temporal order, the target in the middle; a snippet is listed
  only if every (target, source) pair was verified in ``matches.h5``;
- ``pairs`` (P, 2) int32 frame indices (lower, higher), ``match_offsets`` (P + 1,) int64 and ``matches``
  (M, 4) float32 ``x_lo, y_lo, x_hi, y_hi``: all verified F-inliers of pair p are rows
  ``match_offsets[p]:match_offsets[p + 1]`` (ragged);
- ``weak_absolute`` (N, 4, 4) weak camera-to-world poses, ``weak_valid`` (N - 1,) per adjacent pair;
- optional ``gt_poses`` (N, 4, 4) camera-to-world (first frame = world) and ``gt_depth`` (N, H, W) float16
  metres (0 = unknown), resized by nearest sampling (dense maps) or by keeping the nearest point per
  training pixel (sparse LiDAR maps).

Pixel convention: x_train = (x + 0.5) * W_train / W - 0.5 (pixel centres map onto pixel centres), and K is
scaled the same way.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from preprocess.data.datasets import resolve_sequence
from preprocess.data.sequence import check_frame, image_channels, read_image
from preprocess.utils import h5io
from preprocess.utils.code_version import code_version
from preprocess.utils.conf import merge_conf, parse_conf_json
from preprocess.utils.errors import DataError, cli_entry, get_logger, sequence_parser
from preprocess.utils.outputs import check_output_paths

DEFAULT_CONF = dict(height=128, width=416, snippet_length=h5io.SNIPPET_LENGTH)


def resize_matrix(orig_size, size) -> np.ndarray:
    """3x3 S with x_train = S x_orig (homogeneous pixels), for (width, height) sizes."""
    sx, sy = size[0] / orig_size[0], size[1] / orig_size[1]
    return np.array([[sx, 0.0, 0.5 * sx - 0.5], [0.0, sy, 0.5 * sy - 0.5], [0.0, 0.0, 1.0]])


def resize_points(xy: np.ndarray, orig_size, size) -> np.ndarray:
    S = resize_matrix(orig_size, size)
    return xy * np.array([S[0, 0], S[1, 1]]) + np.array([S[0, 2], S[1, 2]])


def resize_depth(depth: np.ndarray, size) -> np.ndarray:
    """Depth (H, W) metres -> (h, w): nearest sampling for dense maps; for sparse maps (under half valid) the
    nearest valid point of each training pixel's footprint is kept, so LiDAR points are not dropped."""
    H, W = depth.shape
    w, h = size
    if np.count_nonzero(depth) > 0.5 * depth.size:
        xs = np.clip(np.round((np.arange(w) + 0.5) * W / w - 0.5).astype(int), 0, W - 1)
        ys = np.clip(np.round((np.arange(h) + 0.5) * H / h - 0.5).astype(int), 0, H - 1)
        return depth[np.ix_(ys, xs)]
    v, u = np.nonzero(depth > 0)
    tu = np.clip(np.round((u + 0.5) * w / W - 0.5).astype(int), 0, w - 1)
    tv = np.clip(np.round((v + 0.5) * h / H - 0.5).astype(int), 0, h - 1)
    out = np.full(h * w, np.inf)
    np.minimum.at(out, tv * w + tu, depth[v, u])
    out[~np.isfinite(out)] = 0
    return out.reshape(h, w)


def without_static_frames(windows: list[list[int]], frame_ids: list[str], static: set[str]) -> list[list[int]]:
    """The snippets (lists of frame indices) none of whose frames is in ``static`` (frame ids where the car stands
    still, e.g. SfMLearner's static_frames.txt for KITTI raw): a standing car gives no parallax to learn from."""
    return [w for w in windows if not any(frame_ids[k] in static for k in w)]


def main(conf, manifest_path, dataset, sequence, features_h5, matches_h5, weak_h5, out_h5) -> dict:
    from tqdm import tqdm

    log = get_logger()
    conf = merge_conf(DEFAULT_CONF, conf, "build_cache")
    size = (int(conf["width"]), int(conf["height"]))
    L = int(conf["snippet_length"])
    _, seq = resolve_sequence(manifest_path, dataset, sequence)
    n = len(seq)
    S = resize_matrix(seq.image_size, size)
    index = {fid: k for k, fid in enumerate(seq.frame_ids)}
    code = code_version("preprocess.stages.build_cache")
    with h5io.open_cache(matches_h5, "matches") as fm, h5io.open_cache(weak_h5, "weak_poses") as fw:
        weak_ids = h5io.read_strings(fw["frame_ids"])
        if weak_ids != seq.frame_ids:
            raise DataError(weak_h5, "frames differ from the sequence's (stale cache?)")
        with h5io.atomic_h5(out_h5, conf, code, "train_cache") as f:
            f.attrs.update(
                dataset=dataset,
                sequence=sequence,
                orig_width=seq.image_size[0],
                orig_height=seq.image_size[1],
                weak_source=fw.attrs["source"],
            )
            first = read_image(seq.image_paths[0])
            C = image_channels(first)  # every frame must match the first (validate checks it; so does this loop)
            images = f.create_dataset("images", (n, size[1], size[0], C), np.uint8, chunks=(1, size[1], size[0], C))
            for k, p in enumerate(tqdm(seq.image_paths, desc=f"cache {sequence}", disable=None, mininterval=2.0)):
                img = read_image(p)
                check_frame(p, img, (first.shape[1], first.shape[0]), C)
                small = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
                images[k] = small[..., None] if C == 1 else small[..., ::-1]  # BGR -> RGB
            f.create_dataset("K", data=S @ seq.K)
            h5io.write_strings(f, "frame_ids", seq.frame_ids)
            pairs, offsets, rows, verified, keypoints = [], [0], [], {}, {}
            with h5io.open_cache(features_h5, "features") as ff:
                for lo, hi in h5io.pair_keys(fm):
                    if lo not in index or hi not in index:
                        continue
                    pr = h5io.read_pair(fm, lo, hi)
                    verified[(index[lo], index[hi])] = bool(pr["verified"])
                    m = pr["matches"][pr["inliers"]]
                    for fid in (lo, hi):  # each frame is in several pairs: read its keypoints once
                        if fid not in keypoints:
                            keypoints[fid] = h5io.read_frame_features(ff, fid, ("keypoints",), image_size=False)[
                                "keypoints"
                            ]
                    ka, kb = keypoints[lo][m[:, 0]], keypoints[hi][m[:, 1]]
                    rows.append(np.c_[resize_points(ka, seq.image_size, size), resize_points(kb, seq.image_size, size)])
                    pairs.append((index[lo], index[hi]))
                    offsets.append(offsets[-1] + len(m))
            f.create_dataset("pairs", data=np.array(pairs, np.int32).reshape(-1, 2))
            f.create_dataset("match_offsets", data=np.array(offsets, np.int64))
            f.create_dataset("matches", data=(np.concatenate(rows) if rows else np.zeros((0, 4))).astype(np.float32))
            windows = [
                w
                for w in h5io.snippet_windows(n, L)
                if all(verified.get(tuple(sorted((w[len(w) // 2], s))), False) for s in w if s != w[len(w) // 2])
            ]
            unverified = len(h5io.snippet_windows(n, L)) - len(windows)
            windows = without_static_frames(windows, seq.frame_ids, seq.extra.get("static_frames", set()))
            static = len(h5io.snippet_windows(n, L)) - unverified - len(windows)
            f.create_dataset("snippets", data=np.array(windows, np.int32).reshape(-1, L))
            f.create_dataset("weak_absolute", data=fw["absolute"][()])
            f.create_dataset("weak_valid", data=fw["valid"][()])
            if seq.poses is not None:
                f.create_dataset("gt_poses", data=np.linalg.inv(seq.poses[0]) @ seq.poses)
            if seq.depth_loader is not None:
                depth = f.create_dataset("gt_depth", (n, size[1], size[0]), np.float16, chunks=(1, size[1], size[0]))
                for k in range(n):
                    depth[k] = resize_depth(seq.depth(k), size).astype(np.float16)
            f.attrs["num_snippets"] = len(windows)
            f.attrs["snippet_length"] = L
    log.info(
        "%s/%s: cache of %d frames at %dx%d, %d snippets of %d (dropped: %d with unverified pairs, %d with a "
        "static frame), %d matches -> %s",
        dataset,
        sequence,
        n,
        size[0],
        size[1],
        len(windows),
        L,
        unverified,
        static,
        offsets[-1],
        out_h5,
    )
    return dict(
        frames=n, snippets=len(windows), dropped=unverified + static, dropped_static=static, matches=offsets[-1]
    )


@cli_entry
def cli(argv=None):
    p = sequence_parser(__doc__)
    p.add_argument("--features", type=Path, required=True, help="features.h5")
    p.add_argument("--matches", type=Path, required=True, help="matches.h5")
    p.add_argument("--weak-poses", type=Path, required=True, help="weak_poses.h5")
    p.add_argument("--out", type=Path, required=True, help="train_cache.h5 to write")
    p.add_argument("--conf", default="{}", help="settings as JSON: height, width, snippet_length")
    a = p.parse_args(argv)
    check_output_paths(a.out)
    cv2.setNumThreads(1)
    main(
        parse_conf_json(a.conf),
        manifest_path=a.manifest,
        dataset=a.dataset,
        sequence=a.sequence,
        features_h5=a.features,
        matches_h5=a.matches,
        weak_h5=a.weak_poses,
        out_h5=a.out,
    )


if __name__ == "__main__":
    cli()
