"""pycolmap's incremental mapper on this project's features and matches: the reference for the mono VO.

A COLMAP database is filled from ``features.h5`` and ``matches.h5``: one shared camera with the sequence's K
(its focal length and principal point held fixed, as the VO holds them; with ``radial``, the default, a radial
distortion refined from 0, as the VO self-calibrates its k1: SIMPLE_RADIAL, or OPENCV where fx != fy; else
PINHOLE), every frame's keypoints, every pair's putative matches, and each
verified pair's inlier matches with its F as the pair's two-view geometry (so COLMAP builds its tracks from the
same verified matches as the VO). ``pycolmap.incremental_mapping`` then registers the frames, possibly as
several models where it cannot bridge a stretch. Poses are camera-to-world (4, 4) in each model's own frame
and scale; frames are indices into the sequence.
"""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

DEFAULT_CONF = dict(
    # COLMAP's default of 16 degrees finds no initial pair among adjacent driving frames (tracks of 3-5 frames)
    init_min_tri_angle_deg=4.0,
    # a driving camera moves along its axis: COLMAP's default 0.95 refuses such pairs as the initial one
    init_max_forward_motion=0.9999,
    # refine a radial distortion of the shared camera (the VO's self-calibration does), or hold it pinhole
    radial=True,
    num_threads=1,
    seed=0,
)


def camera_params(K: np.ndarray, radial: bool) -> tuple[str, str]:
    """(COLMAP camera model, its parameters as ImageReaderOptions takes them) of the pinhole K (pixels)."""
    fx, fy, cx, cy = (float(v) for v in (K[0, 0], K[1, 1], K[0, 2], K[1, 2]))
    if not radial:
        return "PINHOLE", f"{fx!r},{fy!r},{cx!r},{cy!r}"
    if abs(fx - fy) <= 1e-9 * fx:
        return "SIMPLE_RADIAL", f"{fx!r},{cx!r},{cy!r},0.0"
    return "OPENCV", f"{fx!r},{fy!r},{cx!r},{cy!r},0.0,0.0,0.0,0.0"


def fill_database(db_path: Path, seq, features_h5: Path, matches_h5: Path, radial: bool = True) -> dict[str, int]:
    """Write a new COLMAP database at ``db_path`` (replaced if there) from the features and matches of ``seq``,
    with the camera of ``camera_params``; returns each frame id's image id."""
    import pycolmap

    folders = {p.parent for p in seq.image_paths}
    if len(folders) != 1:
        raise ValueError(f"{seq.dataset}/{seq.name}: the images lie in {len(folders)} folders, the mapper needs one")
    db_path = Path(db_path)
    db_path.unlink(missing_ok=True)
    pycolmap.Database.open(db_path).close()
    model, params = camera_params(seq.K, radial)
    reader = pycolmap.ImageReaderOptions(camera_model=model, camera_params=params)
    names = [p.name for p in seq.image_paths]
    pycolmap.import_images(db_path, folders.pop(), pycolmap.CameraMode.SINGLE, names, reader)
    db = pycolmap.Database.open(db_path)
    try:
        by_name = {im.name: im.image_id for im in db.read_all_images()}
        ids = {f: by_name[n] for f, n in zip(seq.frame_ids, names)}
        with h5py.File(features_h5, "r") as F, h5py.File(matches_h5, "r") as M:
            for f in seq.frame_ids:
                db.write_keypoints(ids[f], F[f]["keypoints"][()].astype(np.float32))
            for a in M:
                for b in M[a]:
                    g = M[a][b]
                    m = g["matches"][()].astype(np.uint32)
                    db.write_matches(ids[a], ids[b], m)
                    if g.attrs["verified"]:
                        tvg = pycolmap.TwoViewGeometry(
                            config=pycolmap.TwoViewGeometryConfiguration.UNCALIBRATED,
                            F=g["F"][()].astype(np.float64),
                            inlier_matches=m[g["inliers"][()].astype(bool)],
                        )
                        db.write_two_view_geometry(ids[a], ids[b], tvg)
    finally:
        db.close()
    return ids


def incremental_mapping(
    seq, features_h5: Path, matches_h5: Path, workdir: Path, conf: dict | None = None
) -> list[dict]:
    """pycolmap's incremental mapper on the database of ``fill_database`` (written in ``workdir``): its models,
    largest first, each a dict with ``frames`` (indices into the sequence, increasing), ``absolute`` (n, 4, 4)
    camera-to-world, ``points``, ``observations`` and ``camera`` (the model and its final parameters)."""
    import pycolmap

    c = dict(DEFAULT_CONF, **(conf or {}))
    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    ids = fill_database(workdir / "database.db", seq, features_h5, matches_h5, bool(c["radial"]))
    frame_of = {image_id: n for n, image_id in enumerate(ids[f] for f in seq.frame_ids)}
    options = pycolmap.IncrementalPipelineOptions()
    options.ba_refine_focal_length = False
    options.ba_refine_principal_point = False
    options.ba_refine_extra_params = bool(c["radial"])
    options.num_threads = int(c["num_threads"])
    options.random_seed = int(c["seed"])
    options.mapper.init_min_tri_angle = float(c["init_min_tri_angle_deg"])
    options.mapper.init_max_forward_motion = float(c["init_max_forward_motion"])
    recs = pycolmap.incremental_mapping(workdir / "database.db", seq.image_paths[0].parent, workdir / "sparse", options)
    models = []
    for rec in recs.values():
        frames, poses = [], []
        for image in rec.images.values():
            if image.has_pose:
                T = np.eye(4)
                T[:3] = image.cam_from_world().matrix()
                frames.append(frame_of[image.image_id])
                poses.append(np.linalg.inv(T))
        order = np.argsort(frames)
        models.append(
            dict(
                frames=np.asarray(frames)[order],
                absolute=np.asarray(poses)[order],
                points=rec.num_points3D(),
                observations=sum(len(p.track.elements) for p in rec.points3D.values()),
                camera=(rec.camera(1).model.name, [float(v) for v in rec.camera(1).params]),
            )
        )
    return sorted(models, key=lambda m: -len(m["frames"]))
