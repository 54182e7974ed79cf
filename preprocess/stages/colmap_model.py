"""The mono VO's map as a COLMAP model, for COLMAP, hloc or any reader of its format.

Runs the keyframe VO of the weak-pose stage (``relative_poses.run_mono_vo``, the stage's settings: deterministic,
so the same map as a ``mono`` weak-pose run on the same caches) and writes its keyframes, the points at least two
keyframes see, and those observations as a COLMAP binary model (``cameras.bin``, ``images.bin``,
``points3D.bin``) with ``pycolmap.Reconstruction.write``. One camera for the sequence: ``OPENCV`` with the VO's
radial distortion k1 where it self-calibrated one (its model is OpenCV's), else ``PINHOLE``. Every keyframe
holds all its keypoints as recorded (pixels of the images, before any undistortion), those of the map's points
linked to them. Poses are world-to-camera with the first frame's camera as the world, as the weak poses;
units are the VO's (its first pair's baseline is 1). Written to a temporary folder, renamed when complete.
"""

from __future__ import annotations

import os

os.environ["OPENBLAS_NUM_THREADS"] = "1"

import json  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from preprocess.data.datasets import resolve_sequence  # noqa: E402
from preprocess.geometry import matching  # noqa: E402
from preprocess.utils import h5io  # noqa: E402
from preprocess.utils.conf import merge_conf, parse_conf_json  # noqa: E402
from preprocess.utils.errors import DataError, cli_entry, get_logger, sequence_parser  # noqa: E402
from preprocess.utils.outputs import check_output_paths, make_parent, remove_quietly, temporary_path  # noqa: E402
from preprocess.vo import relative_poses  # noqa: E402


def vo_model(vo, keypoints) -> dict:
    """The VO's keyframes and map in the first frame's world: keyframes (n,) frame indices, T_cw (n, 4, 4),
    points (m, 3), and per keyframe the keypoint indices (into ``keypoints[f]``) and point indices of its
    observations of the points at least two keyframes see."""
    kfs = list(vo.keyframes)
    world = vo.T[0]  # the VO's world to the first frame's camera
    T_cw = vo.T[kfs] @ np.linalg.inv(world)
    seen = []
    for f in kfs:
        t = vo.tracks.track_of[f]
        k = np.nonzero(t >= 0)[0]
        k = k[np.isfinite(vo.X[t[k], 0])]
        seen.append((k, t[k]))
    tracks_all = np.concatenate([t for _, t in seen]) if seen else np.zeros(0, np.int64)
    ids, counts = np.unique(tracks_all, return_counts=True)
    ids = ids[counts >= 2]
    X = vo.X[ids] @ world[:3, :3].T + world[:3, 3]
    obs = []
    for k, t in seen:
        pos = np.searchsorted(ids, t)
        hit = (pos < len(ids)) & (ids[np.minimum(pos, len(ids) - 1)] == t)
        obs.append((k[hit], pos[hit]))
    return dict(keyframes=kfs, T_cw=T_cw, points=X, observations=obs)


def write_model(model: dict, K, k1: float, image_size, image_names, keypoints, out_dir: Path) -> dict:
    """``model`` (``vo_model``) as a COLMAP binary model in ``out_dir`` (replaced whole when complete);
    returns the counts written."""
    import pycolmap

    K = np.asarray(K, np.float64)
    width, height = (int(v) for v in image_size)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    if k1:
        camera = pycolmap.Camera(
            model="OPENCV", width=width, height=height, params=[fx, fy, cx, cy, k1, 0, 0, 0], camera_id=1
        )
    else:
        camera = pycolmap.Camera(model="PINHOLE", width=width, height=height, params=[fx, fy, cx, cy], camera_id=1)
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(camera)
    for n, f in enumerate(model["keyframes"]):
        T = model["T_cw"][n]
        image = pycolmap.Image(
            name=str(image_names[f]),
            points2D=[pycolmap.Point2D(xy=xy) for xy in np.asarray(keypoints[f], np.float64)],
            camera_id=1,
            image_id=n + 1,
        )
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pycolmap.Rotation3d(T[:3, :3]), T[:3, 3]))
    elements = [[] for _ in range(len(model["points"]))]
    for n, (k, p) in enumerate(model["observations"]):
        for kk, pp in zip(k.tolist(), p.tolist()):
            elements[pp].append(pycolmap.TrackElement(n + 1, kk))
    for xyz, el in zip(model["points"], elements):
        track = pycolmap.Track()
        track.add_elements(el)
        rec.add_point3D(np.asarray(xyz, np.float64), track)
    out_dir = Path(out_dir)
    make_parent(out_dir)
    tmp = temporary_path(out_dir)
    old = temporary_path(out_dir)
    try:
        tmp.mkdir()
        rec.write(str(tmp))
        if out_dir.exists():
            os.replace(out_dir, old)
        os.replace(tmp, out_dir)
    finally:
        remove_quietly(tmp)
        remove_quietly(old)
    rec.update_point_3d_errors()
    return dict(
        images=rec.num_images(),
        points3D=rec.num_points3D(),
        observations=int(rec.compute_num_observations()),
        mean_reprojection_error_px=float(rec.compute_mean_reprojection_error()),
        camera=camera.model.name,
    )


def main(conf, manifest_path, dataset, sequence, features_h5, matches_h5, out_dir) -> dict:
    log = get_logger()
    conf = merge_conf(relative_poses.DEFAULT_CONF, conf, "weak_poses")
    conf["source"] = "mono"
    _, seq = resolve_sequence(manifest_path, dataset, sequence)
    with h5io.open_cache(features_h5, "features") as feats, h5io.open_cache(matches_h5, "matches") as matches:
        if h5io.frame_ids(feats) != seq.frame_ids:
            raise DataError(features_h5, "frames differ from the sequence's (stale cache? rerun extract_features)")
        mconf = matching.resolve_pair_conf(h5io.settings_of(matches))
        est = relative_poses.WeakPoseEstimator(seq, feats, matches, None, "mono", conf, mconf)
        vo, result, _, keypoints = relative_poses.run_mono_vo(est, log)
    if result is None:
        raise DataError(matches_h5, f"{dataset}/{sequence}: the mono VO found no initial pair: no map to write")
    names = [Path(p).name for p in seq.image_paths]
    counts = write_model(vo_model(vo, keypoints), seq.K, vo.radial_k1, seq.image_size, names, keypoints, out_dir)
    log.info("%s/%s: COLMAP model of the mono VO in %s: %s", dataset, sequence, out_dir, json.dumps(counts))
    return counts


@cli_entry
def cli(argv=None):
    p = sequence_parser(__doc__)
    p.add_argument("--features", type=Path, required=True, help="features.h5 (monocular camera)")
    p.add_argument("--matches", type=Path, required=True, help="matches.h5")
    p.add_argument("--out", type=Path, required=True, help="folder of the COLMAP model to write")
    p.add_argument("--conf", default="{}", help="weak-pose settings as JSON (keys of vo.relative_poses.DEFAULT_CONF)")
    a = p.parse_args(argv)
    check_output_paths(a.out)
    cv2.setNumThreads(1)
    main(parse_conf_json(a.conf), a.manifest, a.dataset, a.sequence, a.features, a.matches, a.out)


if __name__ == "__main__":
    cli()
