"""Stage 3: weak camera poses (the motion stereo ORB-SLAM2's tracking gives), by the estimators of
``preprocess.vo.relative_poses``: EPnP + RANSAC on the 2D-3D matches of each adjacent pair (sources ``stereo``,
``depth``), or the keyframe VO (``mono``). Writes ``weak_poses.h5`` (relative and absolute poses, per-pair
method and fallback reason), the KITTI-format trajectory, and, with ground truth, the evaluation and its figure
(``preprocess.vo.weak_pose_evaluation``).

Poses: ``T_j_i`` maps points from camera i to camera j (X_j = R X_i + t, metres; target-to-source for a
target i); absolute poses are camera-to-world with the first frame as the world.
"""

from __future__ import annotations

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"

import json  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402

from preprocess.data.datasets import resolve_sequence  # noqa: E402
from preprocess.data.kitti import write_poses_file  # noqa: E402
from preprocess.data.manifest import declared_weak_pose_source  # noqa: E402
from preprocess.data.sequence import Sequence  # noqa: E402
from preprocess.geometry import matching  # noqa: E402
from preprocess.utils import h5io  # noqa: E402
from preprocess.utils.code_version import code_version  # noqa: E402
from preprocess.utils.conf import merge_conf, parse_conf_json  # noqa: E402
from preprocess.utils.errors import DataError, cli_entry, get_logger, sequence_parser  # noqa: E402
from preprocess.utils.outputs import atomic_output, check_output_paths  # noqa: E402
from preprocess.vo.relative_poses import DEFAULT_CONF, WeakPoseEstimator, estimate_sequence, estimate_sequence_mono  # noqa: E402
from preprocess.vo.weak_pose_evaluation import ate_summary, write_evaluation  # noqa: E402


def default_source(ds: dict, seq: Sequence) -> str:
    """The manifest's source (``declared_weak_pose_source``: weak_pose_source, else stereo with a stereo camera),
    else depth where the sequence has ground-truth depth, else mono."""
    return declared_weak_pose_source(ds) or ("depth" if seq.depth_loader is not None else "mono")


# the share of pairs a sequence's weak poses may bridge by a fallback, unless its manifest entry allows more
MAX_FALLBACK_SHARE = 0.1
# bridged pairs that are never an error by themselves: one black or duplicated frame bridges two
MIN_BRIDGED_PAIRS = 2


def check_fallbacks(result: dict, ds: dict, manifest_path, dataset: str, sequence: str) -> None:
    """A DataError when more pairs than ``weak_pose_max_fallback_share`` of the manifest's dataset (default
    MAX_FALLBACK_SHARE), and more than MIN_BRIDGED_PAIRS, took the previous motion or were bridged over a
    skipped frame: such weak poses are
    mostly extrapolated (a VO that lost its map), not measured, and would train the networks on made-up
    motion. Nothing is written then; the message names the counts and the setting that accepts them."""
    counts = result["counts"]
    pairs = max(len(result["method"]), 1)
    bridged = counts.get("constant_velocity", 0) + counts.get("skip_pair", 0)
    limit = float(ds.get("weak_pose_max_fallback_share", MAX_FALLBACK_SHARE))
    if bridged > max(limit * pairs, MIN_BRIDGED_PAIRS):
        raise DataError(
            manifest_path,
            f"datasets.{dataset}, sequence {sequence}: {bridged} of {pairs} pairs ({100 * bridged / pairs:.0f} %) "
            f"have no weak pose of their own (fallbacks {counts}), more than {100 * limit:.0f} %; check the "
            f"matches or the weak-pose source, or set datasets.{dataset}.weak_pose_max_fallback_share to accept them",
        )


def write_outputs(result: dict, seq: Sequence, source: str, conf: dict, out_h5, out_txt) -> None:
    code = code_version("preprocess.stages.weak_poses")
    with h5io.atomic_h5(out_h5, conf, code, "weak_poses") as f:
        f.attrs["source"] = source
        f.attrs["counts"] = json.dumps(result["counts"])
        h5io.write_strings(f, "frame_ids", seq.frame_ids)  # UTF-8: read with h5io.read_strings
        f.create_dataset("absolute", data=result["absolute"])
        f.create_dataset("relative", data=result["relative"])
        h5io.write_strings(f, "pairs", [[a, b] for a, b in zip(seq.frame_ids[:-1], seq.frame_ids[1:])])
        f.create_dataset("valid", data=result["valid"])
        f.create_dataset("num_points", data=result["points"])
        f.create_dataset("num_inliers", data=result["inliers"])
        h5io.write_strings(f, "method", result["method"])
        h5io.write_strings(f, "reason", result["reason"])
    with atomic_output(out_txt) as tmp:
        write_poses_file(tmp, result["absolute"])


def main(
    conf,
    manifest_path,
    dataset,
    sequence,
    features_h5,
    matches_h5,
    out_h5,
    out_txt,
    eval_json=None,
    eval_png=None,
    stereo_h5=None,
    match_conf=None,
) -> dict:
    log = get_logger()
    conf = merge_conf(DEFAULT_CONF, conf, "weak_poses")
    ds, seq = resolve_sequence(manifest_path, dataset, sequence)
    source = conf["source"] or default_source(ds, seq)
    if source == "stereo" and (seq.stereo_paths is None or stereo_h5 is None):
        raise DataError(
            manifest_path, f"datasets.{dataset}: weak_pose_source stereo needs a stereo_camera and its features"
        )
    if source == "depth" and seq.depth_loader is None:
        raise DataError(manifest_path, f"datasets.{dataset}: weak_pose_source depth needs ground-truth depth")
    conf["source"] = source
    sf = h5io.open_cache(stereo_h5, "features") if source == "stereo" else None
    try:
        with h5io.open_cache(features_h5, "features") as feats, h5io.open_cache(matches_h5, "matches") as matches:
            if h5io.frame_ids(feats) != seq.frame_ids:
                raise DataError(features_h5, "frames differ from the sequence's (stale cache? rerun extract_features)")
            mconf = matching.resolve_pair_conf(match_conf or h5io.settings_of(matches))
            est = WeakPoseEstimator(seq, feats, matches, sf, source, conf, mconf)
            result = estimate_sequence_mono(est, log) if source == "mono" else estimate_sequence(est, log)
    finally:
        if sf is not None:
            sf.close()
    result["source"] = source
    check_fallbacks(result, ds, manifest_path, dataset, sequence)
    write_outputs(result, seq, source, conf, out_h5, out_txt)
    ev = write_evaluation(result, seq, dataset, sequence, eval_json, eval_png)
    log.info(
        "%s/%s: %d pairs by %s, fallbacks %s.%s",
        dataset,
        sequence,
        len(seq) - 1,
        source,
        result["counts"],
        ate_summary(ev),
    )
    return dict(result=result, evaluation=ev)


@cli_entry
def cli(argv=None):
    p = sequence_parser(__doc__)
    p.add_argument("--features", type=Path, required=True, help="features.h5 (monocular camera)")
    p.add_argument("--stereo-features", type=Path, help="features_stereo.h5 (stereo partner), for source stereo")
    p.add_argument("--matches", type=Path, required=True, help="matches.h5")
    p.add_argument("--out", type=Path, required=True, help="weak_poses.h5 to write")
    p.add_argument("--txt", type=Path, required=True, help="weak_poses.txt (KITTI format) to write")
    p.add_argument("--eval-json", type=Path, help="evaluation against ground truth (written even without it)")
    p.add_argument("--eval-png", type=Path, help="trajectory figure (top view)")
    p.add_argument("--conf", default="{}", help="settings as JSON (keys of DEFAULT_CONF)")
    a = p.parse_args(argv)
    check_output_paths(a.out, a.txt, a.eval_json, a.eval_png)
    cv2.setNumThreads(1)
    main(
        parse_conf_json(a.conf),
        manifest_path=a.manifest,
        dataset=a.dataset,
        sequence=a.sequence,
        features_h5=a.features,
        matches_h5=a.matches,
        out_h5=a.out,
        out_txt=a.txt,
        eval_json=a.eval_json,
        eval_png=a.eval_png,
        stereo_h5=a.stereo_features,
    )


if __name__ == "__main__":
    cli()
