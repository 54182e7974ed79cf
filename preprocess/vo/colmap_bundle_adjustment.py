"""pycolmap's bundle adjuster (Ceres) behind the interface of ``bundle_adjustment.bundle_adjust``.

Not used by the pipeline: it is the independent reference of ``tests/test_vo.py`` (the same Huber cost reached
from the same start) and the baseline of ``bench/bench_bundle_adjustment.py`` (ours is faster on the mono VO's
windows: building the reconstruction from Python costs more than Ceres saves). Same conventions: world-to-camera
``T_cw`` (N, 4, 4), world points X (m, 3), the observations ``obs`` (``bundle_adjustment.Observations``), a
pinhole K.
"""

from __future__ import annotations

import numpy as np

from preprocess.vo.bundle_adjustment import DEFAULT_CONF


def bundle_adjust_colmap(
    T_cw, X, obs, K, fixed, huber_px: float = DEFAULT_CONF["huber_px"], max_iterations: int = 10, k1=None
):
    """(T_cw, X, summary, k1): poses and points after Ceres' Levenberg-Marquardt on the Huber (``huber_px``)
    reprojection error, the ``fixed`` cameras held, one thread. ``k1``: None for a pinhole camera with its
    intrinsics held (k1 returned None); a number to self-calibrate the radial distortion from it as
    ``bundle_adjust(..., k1=)`` does: a ``SIMPLE_RADIAL`` camera (one focal length, K's fx, which must equal
    fy; its distortion is OpenCV's k1) with only that parameter refined, and Ceres' inner iterations (the
    points re-solved between steps, as ours with ``point_iterations``)."""
    import pycolmap

    if obs.sigma is not None:
        raise ValueError("bundle_adjust_colmap: observations with standard deviations are not supported")
    pycolmap.logging.minloglevel = 2
    m, N = len(X), len(T_cw)
    rec = pycolmap.Reconstruction()
    calibrate = k1 is not None
    if calibrate and abs(K[0, 0] - K[1, 1]) > 1e-9 * K[0, 0]:
        raise ValueError(f"SIMPLE_RADIAL has one focal length: fx {K[0, 0]} and fy {K[1, 1]} differ")
    rec.add_camera_with_trivial_rig(
        pycolmap.Camera(
            model="SIMPLE_RADIAL" if calibrate else "PINHOLE",
            width=int(round(2 * K[0, 2])),
            height=int(round(2 * K[1, 2])),
            params=[K[0, 0], K[0, 2], K[1, 2], float(k1)] if calibrate else [K[0, 0], K[1, 1], K[0, 2], K[1, 2]],
            camera_id=1,
        )
    )
    by_camera = [np.nonzero(obs.camera == n)[0] for n in range(N)]
    slot = np.empty(len(obs), np.int64)  # each observation's index among its image's 2D points
    for n, g in enumerate(by_camera):
        slot[g] = np.arange(len(g))
        image = pycolmap.Image(
            name=str(n), points2D=[pycolmap.Point2D(xy=xy) for xy in obs.uv[g]], camera_id=1, image_id=n + 1
        )
        rec.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pycolmap.Rotation3d(T_cw[n, :3, :3]), T_cw[n, :3, 3]))
    ids = []
    bounds = np.searchsorted(obs.point, np.arange(m + 1))
    for p in range(m):
        track = pycolmap.Track()
        seen = range(bounds[p], bounds[p + 1])
        track.add_elements([pycolmap.TrackElement(int(obs.camera[k]) + 1, int(slot[k])) for k in seen])
        ids.append(rec.add_point3D(np.asarray(X[p], np.float64), track))
    config = pycolmap.BundleAdjustmentConfig()
    if not calibrate:
        config.set_constant_cam_intrinsics(1)
    for n in range(N):
        config.add_image(n + 1)
        if fixed[n]:
            config.set_constant_rig_from_world_pose(rec.image(n + 1).frame_id)
    options = pycolmap.BundleAdjustmentOptions(
        refine_focal_length=False, refine_principal_point=False, refine_extra_params=calibrate, print_summary=False
    )
    options.ceres.solver_options.use_inner_iterations = calibrate
    options.ceres.loss_function_type = pycolmap.LossFunctionType.HUBER
    options.ceres.loss_function_scale = float(huber_px)
    options.ceres.solver_options.max_num_iterations = int(max_iterations)
    options.ceres.solver_options.num_threads = 1
    summary = pycolmap.create_default_bundle_adjuster(options, config, rec).solve()
    T = np.array(T_cw, np.float64)
    for n in range(N):
        T[n, :3, :4] = rec.image(n + 1).cam_from_world().matrix()
    k1_out = float(rec.camera(1).params[3]) if calibrate else None
    return T, np.array([rec.point3D(i).xyz for i in ids]).reshape(-1, 3), summary, k1_out
