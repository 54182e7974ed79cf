"""Relative poses of a sequence's adjacent pairs from its feature and match caches: the weak poses' estimators.

For each adjacent pair (i, j = i + 1): 3D points of frame i from the chosen source, the 2D keypoints of frame
j matched to them through the verified inliers of ``matches.h5``, and ``cv2.solvePnPRansac(SOLVEPNP_EPNP)``
with an optional Levenberg-Marquardt refinement on the inliers (``WeakPoseEstimator``, ``estimate_sequence``).
Sources:

- ``stereo``: SIFT matches between the rectified left and right images of frame i along image rows
  (``preprocess.geometry.stereo``), depth = f * baseline / disparity;
- ``depth``: the ground-truth (or projected LiDAR) depth map of frame i at the keypoints;
- ``mono``: the keyframe VO of ``preprocess.vo.monocular`` on the tracks of the verified matches
  (``estimate_sequence_mono``); where it finds no initial pair, the pairwise chaining: R and the translation
  direction from the verified F (E = K^T F K), the length from EPnP on the points triangulated in the previous
  pair, so that the trajectory keeps the scale of its first pair (``|t| = 1``).

A stereo / depth PnP pose must explain the pair's verified matches about as well as their F does (median
Sampson distance, ``guard_sampson_ratio``, ``guard_sampson_px``); the mono chaining's must be within
``guard_rotation_deg`` of F's rotation. A pair that fails (too few points or inliers, guard) is retried as
(i, i + 2) with the two motions split evenly (a black or duplicated frame), else it takes the previous
motion (constant velocity); pairs whose F says "no camera motion" get the identity. Every fallback is
counted and logged; no pose is ever NaN.

Poses: ``T_j_i`` maps points from camera i to camera j (X_j = R X_i + t, metres; target-to-source for a
target i); absolute poses are camera-to-world with the first frame as the world.
"""

from __future__ import annotations

import numpy as np

from preprocess.data.sequence import Sequence, read_image
from preprocess.geometry import matching, stereo, two_view
from preprocess.geometry.pnp import solve_pnp
from preprocess.geometry.two_view import interpolate_half, rotation_free_parallax_deg, to_matrix, triangulate_two_view
from preprocess.utils import h5io
from preprocess.utils.errors import get_logger
from preprocess.vo import monocular, track_refinement, tracks

# inliers (evenly strided) whose cheirality picks the pose of a verified F for the guards: the pose is E's,
# the points only choose among its four decompositions (the vote on all ~2000 would cost about 3 ms a pair)
CHEIRALITY_POINTS = 200

DEFAULT_CONF = dict(
    source=None,
    pnp_threshold=2.0,
    pnp_iterations=1000,
    pnp_confidence=0.999,
    refine_lm=True,
    min_points=30,
    min_inliers=20,
    # mono: PnP against the decomposition of F (degrees)
    guard_rotation_deg=2.0,
    guard_translation_deg=15.0,
    # stereo / depth: a PnP pose is refused where its median Sampson distance on the pair's verified inliers
    # exceeds guard_sampson_ratio x F's + guard_sampson_px (epipolar_consistency)
    guard_sampson_ratio=2.0,
    guard_sampson_px=0.05,
    max_depth=80.0,
    triangulation_max_error=2.0,
    min_parallax_deg=0.2,
    static_match_px=2.0,
    **monocular.DEFAULT_CONF,
    # mono: the tracks' observations aligned to their first patch before the VO (half_px 0: SIFT's positions)
    track_refinement=dict(track_refinement.DEFAULT_CONF),
    # the stereo matcher's settings; its depth cap is max_depth above (one home for every source)
    stereo=dict(stereo.DEFAULT_CONF),
)


class WeakPoseEstimator:
    """Relative poses of a sequence's adjacent pairs from its feature and match caches."""

    def __init__(self, seq: Sequence, feats, matches, stereo_feats, source: str, conf: dict, match_conf: dict):
        self.seq, self.feats, self.matches, self.stereo_feats = seq, feats, matches, stereo_feats
        self.source, self.conf, self.match_conf = source, conf, match_conf
        self.K = seq.K
        self.mono_map: dict[int, np.ndarray] = {}  # mono: frame-i keypoint index -> 3D point in camera i
        self.mono_scale = 1.0
        self._feats: dict[tuple[str, str], dict] = {}  # the last few frames' features (each read once)
        self._keypoints: dict[str, np.ndarray] = {}  # every frame's keypoints (pixels), read once
        self._stored_pairs = {h5io.pair_key(a, b) for a, b in h5io.pair_keys(matches)}

    def features(self, fid: str, stereo_partner: bool = False) -> dict:
        """Keypoints and descriptors of a frame (of its stereo partner), the last few kept."""
        key = (fid, "stereo" if stereo_partner else "mono")
        if key not in self._feats:
            if len(self._feats) > 8:
                self._feats.pop(next(iter(self._feats)))
            self._feats[key] = h5io.read_frame_features(
                self.stereo_feats if stereo_partner else self.feats, fid, ("keypoints", "descriptors"), image_size=False
            )
            if not stereo_partner:
                self._keypoints[fid] = self._feats[key]["keypoints"]
        return self._feats[key]

    def keypoints(self, fid: str) -> np.ndarray:
        """A frame's keypoints (N, 2) pixels, without its descriptors (all frames' kept: 22 KB a frame); the
        stereo source reads them with the descriptors, which its stereo matching of the frame needs next."""
        if self.source == "stereo":
            return self.features(fid)["keypoints"]
        if fid not in self._keypoints:
            self._keypoints[fid] = h5io.read_frame_features(self.feats, fid, ("keypoints",), False)["keypoints"]
        return self._keypoints[fid]

    def pair(self, i: int, j: int) -> dict:
        """Verified matches of frames i, j (indices into the sequence) from matches.h5, or matched now."""
        a, b = self.seq.frame_ids[i], self.seq.frame_ids[j]
        key = h5io.pair_key(a, b)
        if key in self._stored_pairs:
            p = h5io.read_pair(self.matches, a, b, ("matches", "inliers", "F"), ("verified",))
            p["reason"] = "" if p["verified"] else str(self.matches[key].attrs["reason"])  # a verified pair has none
        else:
            p = matching.match_pair(self.features(a), self.features(b), key, self.match_conf)
        return p

    def points3d(self, i: int, wanted: np.ndarray):
        """Metric 3D points of frame i (camera i, metres) for the keypoints ``wanted`` (indices; those a match
        to the next frame needs) and the keypoint indices they belong to."""
        fid = self.seq.frame_ids[i]
        if self.source == "stereo":
            f, r = self.features(fid), self.features(fid, stereo_partner=True)
            return stereo.stereo_points(
                f["keypoints"],
                f["descriptors"],
                r["keypoints"],
                r["descriptors"],
                self.K,
                self.seq.baseline,
                self.conf["max_depth"],
                self.conf["stereo"],
                left=wanted,
            )
        D = self.seq.depth(i)
        wanted = np.unique(wanted)
        kp = self.keypoints(fid)[wanted]
        u = np.clip(np.round(kp[:, 0]).astype(int), 0, D.shape[1] - 1)
        v = np.clip(np.round(kp[:, 1]).astype(int), 0, D.shape[0] - 1)
        z = D[v, u].astype(np.float64)
        keep = np.nonzero((z > 0) & (z < self.conf["max_depth"]))[0]
        kp, z, idx = kp[keep], z[keep], wanted[keep]
        X = (np.c_[kp, np.ones(len(idx))] @ np.linalg.inv(self.K).T) * z[:, None]
        return X, idx

    def _inliers(self, p, i, j):
        """The keypoints of frames i and j (pixels) and the verified inliers of their pair p (keypoint indices)."""
        return self.keypoints(self.seq.frame_ids[i]), self.keypoints(self.seq.frame_ids[j]), p["matches"][p["inliers"]]

    def _f_rotation(self, p, i, j):
        fa, fb, m = self._inliers(p, i, j)
        E = two_view.essential_from_fundamental(p["F"], self.K)
        vote = m[:: max(1, len(m) // CHEIRALITY_POINTS)]  # which of E's four poses: a vote, not a fit
        R, t = two_view.pose_from_essential(E, fa[vote[:, 0]], fb[vote[:, 1]], self.K)
        return R, t, fa, fb, m

    def metric_pair(self, i: int, j: int) -> dict:
        """stereo / depth: EPnP from the 3D points of frame i to the matched keypoints of frame j, kept where the
        pose explains the pair's verified 2D matches (``epipolar_consistency``)."""
        p = self.pair(i, j)
        if not p["verified"]:
            return unverified_result(p)
        fa, fb, m = self._inliers(p, i, j)
        X, idx = self.points3d(i, m[:, 0])
        lookup = np.full(len(fa), -1)
        lookup[idx] = np.arange(len(idx))
        sel = lookup[m[:, 0]] >= 0
        res = solve_pnp(X[lookup[m[sel, 0]]], fb[m[sel, 1]], self.K, self.conf)
        if res["ok"]:
            xa, xb = fa[m[:, 0]].astype(np.float64), fb[m[:, 1]].astype(np.float64)
            pose_px, f_px = epipolar_consistency(res["T"], p["F"], xa, xb, self.K)
            if pose_px > sampson_limit_px(f_px, self.conf):
                res.update(
                    ok=False,
                    reason=f"PnP pose leaves the matches {pose_px:.3f} px from their epipolar lines, F {f_px:.3f} px "
                    "(guard)",
                )
        return res

    def mono_pair(self, i: int, j: int) -> dict:
        """mono: R and t direction from F, |t| from EPnP on the previous pair's triangulated points."""
        p = self.pair(i, j)
        if not p["verified"]:
            self.mono_map = {}
            return unverified_result(p)
        R, t_dir, fa, fb, m = self._f_rotation(p, i, j)
        t_dir = t_dir / np.linalg.norm(t_dir)
        res = dict(ok=True, points=0, inliers=0, reason="")
        shared = [k for k, a in enumerate(m[:, 0]) if int(a) in self.mono_map]
        if self.mono_map:
            X = np.array([self.mono_map[int(m[k, 0])] for k in shared]).reshape(-1, 3)
            pnp = solve_pnp(X, fb[m[shared, 1]], self.K, self.conf)
            res.update(points=pnp["points"], inliers=pnp["inliers"])
            if pnp["ok"]:
                dev_r, dev_t = deviation_from_f(pnp["T"], R, t_dir)
                if dev_r <= self.conf["guard_rotation_deg"] and dev_t <= self.conf["guard_translation_deg"]:
                    self.mono_scale = float(np.linalg.norm(pnp["T"][:3, 3]))
                else:
                    res.update(
                        reason=f"scale kept: PnP deviates {dev_r:.2f} deg / {dev_t:.1f} deg from F (guard)",
                        scale_fallback=True,
                    )
            else:
                res.update(reason=f"scale kept: {pnp['reason']}", scale_fallback=True)
        elif i > 0:
            res.update(reason="scale kept: no triangulated points from the previous pair", scale_fallback=True)
        T = to_matrix(R, self.mono_scale * t_dir)
        X, keep, _ = triangulate_two_view(
            fa[m[:, 0]].astype(np.float64),
            fb[m[:, 1]].astype(np.float64),
            np.eye(4),
            T,
            self.K,
            self.conf["triangulation_max_error"],
            self.conf["min_parallax_deg"],
        )
        Xj = X @ T[:3, :3].T + T[:3, 3]
        self.mono_map = {int(b): Xj[k] for k, b in enumerate(m[:, 1]) if keep[k]}
        res["T"] = T
        return res

    def estimate(self, i: int, j: int) -> dict:
        return self.mono_pair(i, j) if self.source == "mono" else self.metric_pair(i, j)


def unverified_result(p: dict) -> dict:
    """A pair estimate's result where the matches' F did not verify: static where F said the camera did not move."""
    return dict(
        ok=False,
        static="no camera motion" in p["reason"],
        reason=f"matches unverified: {p['reason']}",
        points=0,
        inliers=0,
    )


def epipolar_consistency(T: np.ndarray, F: np.ndarray, x_i: np.ndarray, x_j: np.ndarray, K: np.ndarray):
    """(pose, F): the median Sampson distances in pixels of the matches x_i <-> x_j (N, 2 pixels) under the
    fundamental matrix of the pose T (4, 4; X_j = R X_i + t, translation normalised) and under the pair's F.

    A metric PnP pose that is right explains the verified matches about as well as their F does; a wrong one
    (bad 3D points) leaves them off its epipolar lines. The decomposition of F is not the reference: on a
    dominant plane or a short forward baseline many poses fit the matches and F's rotation can be degrees off
    while the PnP pose is exact. A pose without translation (a standing camera) has no epipolar geometry: it
    counts as consistent (0 px)."""
    f_px = float(np.median(two_view.sampson_distance(F, x_i, x_j)))
    t = T[:3, 3]
    if np.linalg.norm(t) < 1e-9:
        return 0.0, f_px
    F_pose = two_view.fundamental_from_pose(T[:3, :3], t / np.linalg.norm(t), K)
    return float(np.median(two_view.sampson_distance(F_pose, x_i, x_j))), f_px


def sampson_limit_px(f_px: float, conf: dict) -> float:
    """The Sampson guard's limit in pixels on a PnP pose's median Sampson distance, given F's (``f_px``)."""
    return conf["guard_sampson_ratio"] * f_px + conf["guard_sampson_px"]


def deviation_from_f(T: np.ndarray, R_f: np.ndarray, t_f: np.ndarray) -> tuple[float, float]:
    """(rotation, translation direction) angles in degrees between a PnP pose T (4, 4; X_j = R X_i + t) and the
    rotation R_f and translation direction t_f of the pair's F: what the guards compare with their limits."""
    return two_view.rotation_angle_deg(T[:3, :3] @ R_f.T), two_view.angle_between_deg(T[:3, 3], t_f)


def estimate_sequence(est: WeakPoseEstimator, log=None) -> dict:
    """Relative poses T_{i+1,i} for all adjacent pairs, with fallbacks; absolute camera-to-world poses."""
    from tqdm import tqdm

    log = log or get_logger()
    n = len(est.seq)
    rel = np.tile(np.eye(4), (n - 1, 1, 1))
    method = [""] * (n - 1)
    reason = [""] * (n - 1)
    points = np.zeros(n - 1, np.int64)
    inliers = np.zeros(n - 1, np.int64)
    valid = np.zeros(n - 1, bool)
    last_good = np.eye(4)
    bar = tqdm(total=n - 1, desc=f"weak poses {est.seq.name}", disable=None, mininterval=2.0)
    i = 0
    while i < n - 1:
        r = est.estimate(i, i + 1)
        points[i], inliers[i] = r.get("points", 0), r.get("inliers", 0)
        if r["ok"]:
            rel[i], method[i], valid[i] = r["T"], "scale_kept" if r.get("scale_fallback") else "pnp", True
            reason[i] = r["reason"]
            last_good = r["T"]
            i += 1
            bar.update(1)
            continue
        if r.get("static"):
            rel[i], method[i], reason[i] = np.eye(4), "static", r["reason"]
            i += 1
            bar.update(1)
            continue
        # (i, i + 2): skips a black, blurred or duplicated frame i + 1
        if i + 2 <= n - 1 and est.source != "mono":
            r2 = est.estimate(i, i + 2)
            if r2["ok"]:
                half = interpolate_half(r2["T"])
                rel[i], rel[i + 1] = half, r2["T"] @ np.linalg.inv(half)
                method[i] = method[i + 1] = "skip_pair"
                reason[i] = reason[i + 1] = f"{r['reason']}; motion of ({i}, {i + 2}) split in two"
                points[i + 1], inliers[i + 1] = r2["points"], r2["inliers"]
                last_good = half
                log.warning("pair %d-%d failed (%s): used pair %d-%d", i, i + 1, r["reason"], i, i + 2)
                i += 2
                bar.update(2)
                continue
        rel[i], method[i], reason[i] = last_good, "constant_velocity", r["reason"]
        log.warning("pair %d-%d failed (%s): previous motion used", i, i + 1, r["reason"])
        i += 1
        bar.update(1)
    bar.close()
    absolute = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n - 1):
        absolute[k + 1] = absolute[k] @ np.linalg.inv(rel[k])
    counts = {m: method.count(m) for m in ("pnp", "scale_kept", "static", "skip_pair", "constant_velocity")}
    return dict(
        relative=rel,
        absolute=absolute,
        method=method,
        reason=reason,
        points=points,
        inliers=inliers,
        valid=valid,
        counts=counts,
    )


def median_parallax_deg(fa, fb, m, R, K) -> float:
    """Median rotation-free parallax (deg) of the matches m (keypoint indices into fa, fb) under rotation R."""
    return float(
        np.median(rotation_free_parallax_deg(fa[m[:, 0]].astype(np.float64), fb[m[:, 1]].astype(np.float64), R, K))
    )


def pair_motion(est: WeakPoseEstimator, p: dict, i: int, j: int) -> dict:
    """R, unit t (X_j = R X_i + t) of a verified pair's F and the median rotation-free parallax of its inliers;
    for an unverified pair, whether its F says "no camera motion"."""
    if not p["verified"]:
        return dict(verified=False, static="no camera motion" in p["reason"], R=None, t=None)
    R, t, fa, fb, m = est._f_rotation(p, i, j)
    return dict(
        verified=True, static=False, R=R, t=t / np.linalg.norm(t), parallax_deg=median_parallax_deg(fa, fb, m, R, est.K)
    )


def track_edges(est: WeakPoseEstimator, log=None):
    """Edges of the track graph and the motion of every adjacent pair, from ``matches.h5``.

    Edges: the verified inliers of every cached pair; for a pair whose F says "no camera motion", its matches
    that moved at most ``static_match_px`` (the same points, the camera standing still); around an adjacent
    pair that failed otherwise (a black or blurred frame), the pairs (i - 1, i + 1) and (i, i + 2), matched
    and verified now, bridge the gap. Motions: R and the unit t from each verified adjacent pair's F."""
    seq, conf = est.seq, est.conf
    index = {fid: k for k, fid in enumerate(seq.frame_ids)}
    edges, motion = [], [dict(verified=False, static=False, R=None, t=None) for _ in range(len(seq) - 1)]
    done = set()

    def add(i, j):
        if (i, j) in done or not (0 <= i < j < len(seq)):
            return None
        done.add((i, j))
        p = est.pair(i, j)
        if p["verified"]:
            edges.append((i, j, p["matches"][p["inliers"]]))
        elif "no camera motion" in p["reason"]:
            fa = est.keypoints(seq.frame_ids[i])
            fb = est.keypoints(seq.frame_ids[j])
            m = p["matches"]
            still = np.linalg.norm(fa[m[:, 0]] - fb[m[:, 1]], axis=1) <= conf["static_match_px"]
            edges.append((i, j, m[still]))
        return p

    for a, b in h5io.pair_keys(est.matches):
        i, j = sorted((index[a], index[b]))
        p = add(i, j)
        if p is not None and j == i + 1:
            motion[i] = pair_motion(est, p, i, j)
    for i in range(len(seq) - 1):
        if (i, i + 1) not in done:  # an adjacent pair no snippet needed: matched now
            motion[i] = pair_motion(est, add(i, i + 1), i, i + 1)
    for i in range(len(seq) - 1):
        if not motion[i]["verified"] and not motion[i]["static"]:
            for a, b in ((i - 1, i + 1), (i, i + 2)):
                add(a, b)
            if log:
                log.warning(
                    "pair %d-%d unverified: bridged by the pairs (%d, %d) and (%d, %d)",
                    i,
                    i + 1,
                    i - 1,
                    i + 1,
                    i,
                    i + 2,
                )
    return edges, motion


# the weak-pose settings the VO shares with the pairwise sources (PnP, triangulation, guards)
VO_STAGE_KEYS = (
    "pnp_threshold",
    "pnp_iterations",
    "pnp_confidence",
    "min_points",
    "min_inliers",
    "guard_rotation_deg",
    "guard_translation_deg",
    "triangulation_max_error",
    "min_parallax_deg",
)


def run_mono_vo(est: WeakPoseEstimator, log=None):
    """(the VO after its run, its result or None where no initial pair was found, the tracks, every frame's
    keypoints as the VO used them, pixels): the keyframe VO of ``preprocess.vo`` on the tracks of the verified
    matches, their observations aligned to their first patch (``track_refinement``)."""
    log = log or get_logger()
    seq = est.seq
    search = est.conf["search_radius_px"] > 0  # the map-point search needs every frame's descriptors
    kps = [est.keypoints(fid) for fid in seq.frame_ids]
    desc = [est.features(fid)["descriptors"] for fid in seq.frame_ids] if search else None
    edges, motion = track_edges(est, log)
    trk = tracks.build_tracks([len(k) for k in kps], edges)
    refine = est.conf["track_refinement"]
    if refine["half_px"] > 0:
        kps, moved = track_refinement.refine_track_positions(
            lambda f: read_image(seq.image_paths[f], gray=True), kps, trk, refine
        )
        later = len(trk.track) - trk.count
        log.info("%s: %d of %d later track observations aligned to their first patch", seq.name, moved, later)
    vo_conf = {k: est.conf[k] for k in (*monocular.DEFAULT_CONF, *VO_STAGE_KEYS)}
    sizes = None
    if est.conf["observation_size_px"] > 0:
        sizes = [h5io.read_frame_features(est.feats, fid, ("scales",), False)["scales"] for fid in seq.frame_ids]
    vo = monocular.MonocularVO(seq.K, kps, trk, motion, vo_conf, log, descriptors=desc, sizes=sizes)
    return vo, vo.run(), trk, kps


def estimate_sequence_mono(est: WeakPoseEstimator, log=None) -> dict:
    """The ``mono`` source: keyframe VO with a sliding-window bundle adjustment (``preprocess.vo``) on the
    tracks of the verified matches; the pairwise chaining (``estimate_sequence``) if no initial pair is found."""
    log = log or get_logger()
    seq = est.seq
    _, r, trk, _ = run_mono_vo(est, log)
    if r is None:
        log.warning("%s: no initial pair with enough parallax: pairwise mono chaining used", seq.name)
        out = estimate_sequence(est, log)
        out["vo"] = dict(used=False, tracks=trk.count)
        return out
    n = len(seq)
    fm = r["frame_method"]
    method, reason = [], []
    for i in range(n - 1):
        m = fm[i + 1]
        if m == "pnp" and not r["tracked"][i]:
            m = fm[i] if fm[i] in ("skip_pair", "constant_velocity") else m
        method.append(m)
        reason.append(r["frame_reason"][i + 1] or r["frame_reason"][i])
    valid = np.array(
        [r["tracked"][i] and r["tracked"][i + 1] and method[i] in ("pnp", "f_direction") for i in range(n - 1)]
    )
    counts = {m: method.count(m) for m in ("pnp", "f_direction", "reinit", "static", "skip_pair", "constant_velocity")}
    return dict(
        relative=r["relative"],
        absolute=r["absolute"],
        method=method,
        reason=reason,
        points=r["points"][1:],
        inliers=r["inliers"][1:],
        valid=valid,
        counts=counts,
        vo=dict(
            used=True,
            tracks=trk.count,
            mean_track_length=float(trk.lengths().mean()) if trk.count else 0.0,
            keyframes=len(r["keyframes"]),
            initial_pair=list(r["initial_pair"]),
            ba_runs=r["ba_runs"],
            ba_iterations=r["ba_iterations"],
            search_found=r["search_found"],
            reinits=r["reinits"],
            radial_k1=r["radial_k1"],
            radial_calibration=r["radial_calibration"],
            global_ba=r["global_ba"],
        ),
    )
