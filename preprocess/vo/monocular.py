"""Monocular keyframe visual odometry on feature tracks, with a sliding-window bundle adjustment.

The ``mono`` weak poses (no stereo partner, no depth). Steps:

1. **Initialisation** from the first frame and the first later frame k whose shared tracks reconstruct with
   enough parallax: R and t-direction from the fundamental matrix of those tracks (the project's 8-point
   RANSAC), |t| = k frames, points triangulated, and a median triangulation angle of at least
   ``init_parallax_deg``; the frames between are placed by PnP on those points. Slow starts (a car pulling
   away) thus begin from a baseline that triangulates.
2. **Tracking**: every later frame by EPnP + RANSAC + Levenberg-Marquardt on the tracks that already have a
   3D point, checked against the rotation of its pair's F and, where that pair's median rotation-free
   parallax reaches ``guard_min_parallax_deg`` (below it F's translation direction is noise), against F's
   translation direction (the guards).
3. **Keyframes**: a tracked frame becomes one when the parallax to the last keyframe reaches
   ``keyframe_parallax_deg``, when fewer than ``keyframe_track_ratio`` of the last keyframe's points are still
   tracked, or after ``keyframe_max_gap`` frames. A new keyframe triangulates the tracks it shares with the
   window's keyframes, then the last ``window`` keyframes and their points are bundle-adjusted (Huber
   reprojection error, each observation in standard deviations of its keypoint's size, ``observation_size_px``;
   the newest ``window_free`` keyframes move, the older ones, at least two, are fixed and hold the gauge and
   the scale), points that stay far off (``outlier_px``) are dropped, and the frames since
   the previous keyframe are placed again by PnP on the refined points. After the last frame, a global
   bundle adjustment of all keyframes and all their points (the first two keyframes fixed;
   ``global_ba_iterations``, 0 = none) spreads the windows' errors over the sequence, every frame that is
   not a keyframe is placed once more on the final points, and the static and bridged frames (below) take
   their poses again from their neighbours as those ended.
4. **Fallbacks**, each counted: a frame whose PnP translation direction fails the guard, or whose step length
   is more than ``guard_step_ratio`` off the recent steps', takes F's rotation and direction with PnP's length
   (or the recent steps' length) (``f_direction``); a pair whose F says "no camera motion" takes the identity
   (``static``); a frame that cannot be tracked (too few points or inliers, a guard) takes the previous motion
   (``constant_velocity``), and once the next frame is tracked again it is re-placed half-way
   (``skip_pair``: a black or duplicated frame). No pose is ever NaN.

Poses: ``T_cw`` world-to-camera internally, world = the first frame's camera; the results are relative
motions T_{i+1,i} (X_{i+1} = R X_i + t) and camera-to-world poses, in the scale of one unit per frame of the
initial pair's baseline.
"""

from __future__ import annotations

import numpy as np

from preprocess.geometry import ransac, two_view
from preprocess.geometry.pnp import solve_pnp
from preprocess.geometry.two_view import interpolate_half, rotation_free_parallax_deg, to_matrix, triangulate_two_view
from preprocess.vo import bundle_adjustment, radial
from preprocess.vo.bundle_adjustment import Observations, bundle_adjust, k1_wald_statistic, project, reprojection_errors
from preprocess.vo.tracks import Tracks

DEFAULT_CONF = dict(
    init_parallax_deg=1.0,
    init_max_frames=40,
    init_min_points=60,
    window=7,
    window_free=3,
    keyframe_parallax_deg=2.0,
    # a keyframe while half the last one's points are still tracked: tracks are adjacent-pair chains (about 3.8
    # frames), so at 0.3 the map fell under PnP's minimum before the next keyframe (docs/weak_poses.md)
    keyframe_track_ratio=0.5,
    keyframe_max_gap=8,
    ba_iterations=8,
    global_ba_iterations=20,
    # the self-calibration starts from the size-weighted windows' map: 114 iterations to converge on the KITTI
    # sample (29 from the unweighted windows'); the relative-decrease test ends it early where it converges
    radial_iterations=150,
    radial_min_chi2=100.0,
    radial_min_keyframes=5,
    radial_min_observations=1000,
    radial_min_tracked_share=0.9,
    huber_px=bundle_adjustment.DEFAULT_CONF["huber_px"],  # the adjuster's, so that the two cannot differ
    outlier_px=4.0,
    max_points_per_window=1500,
    guard_min_parallax_deg=0.5,
    guard_step_ratio=3.0,
    new_point_parallax_deg=0.2,
    search_radius_px=0.0,
    search_ratio=0.8,
    search_max_distance=250.0,
    # the windowed adjustments' noise model: an observation's standard deviation is max(1, keypoint size / this)
    # px (0: 1 px each); large SIFT keypoints are located less precisely (docs/weak_poses.md)
    observation_size_px=4.0,
)


def pairs_within(a: np.ndarray, b: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs (i, j) with ||a[i] - b[j]|| <= radius for 2D point sets (pixels), by a grid of radius-sized
    cells: each point of a looks in the 3 x 3 cells around its own. Pairs sorted by i."""
    if len(a) == 0 or len(b) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    sel = np.nonzero(np.all((a >= b.min(0) - radius) & (a <= b.max(0) + radius), axis=1))[0]
    if len(sel) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    a = a[sel]  # only points of a near b's bounding box (a projection can be far off the image)
    lo = np.minimum(a.min(0), b.min(0))
    ca = np.floor((a - lo) / radius).astype(np.int64)
    cb = np.floor((b - lo) / radius).astype(np.int64)
    width = int(max(ca[:, 0].max(), cb[:, 0].max())) + 3
    key_b = (cb[:, 1] + 1) * width + cb[:, 0] + 1
    order = np.argsort(key_b, kind="stable")
    sorted_b = key_b[order]
    ii, jj = [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            key = (ca[:, 1] + 1 + dy) * width + ca[:, 0] + 1 + dx
            left = np.searchsorted(sorted_b, key, "left")
            count = np.searchsorted(sorted_b, key, "right") - left
            i = np.repeat(np.arange(len(a)), count)
            start = np.repeat(left - np.cumsum(count) + count, count)  # each run's first slot, per element
            ii.append(i)
            jj.append(order[start + np.arange(len(i))])
    i, j = np.concatenate(ii), np.concatenate(jj)
    near = ((a[i] - b[j]) ** 2).sum(1) <= radius * radius
    i, j = sel[i[near]], j[near]
    o = np.lexsort((j, i))
    return i[o], j[o]


class MonocularVO:
    """Keyframe VO over one sequence. ``keypoints[f]`` (N_f, 2) pixels; ``tracks`` from
    ``preprocess.vo.tracks.build_tracks``; ``pair_motion[i]`` for the pair (i, i + 1): dict(verified, static,
    R, t, parallax_deg) with R, t (unit) the motion X_{i+1} = R X_i + t recovered from its verified F (None if
    unverified) and the median rotation-free parallax of its inliers;
    ``conf``: DEFAULT_CONF keys plus the PnP / triangulation / guard keys of the weak-pose stage."""

    def __init__(self, K, keypoints, tracks: Tracks, pair_motion, conf: dict, log=None, descriptors=None, sizes=None):
        self.K = np.asarray(K, np.float64)
        self.kp = keypoints
        self.sizes = sizes  # (N_f,) keypoint sizes (OpenCV's diameter) per frame, px: the windows' noise model
        self.desc = descriptors  # (N_f, D) per frame, for the map-point search (search_radius_px > 0)
        self.found = 0  # observations the map-point search added
        self.tracks = tracks
        self.pm = pair_motion
        self.c = dict(DEFAULT_CONF, **conf)
        self.log = log
        self.n = len(keypoints)
        self.X = np.full((tracks.count, 3), np.nan)
        self.T = np.full((self.n, 4, 4), np.nan)
        self.tracked = np.zeros(self.n, bool)  # placed by PnP / BA (not a fallback)
        self.method = ["constant_velocity"] * self.n  # how frame f got its pose
        self.reason = [""] * self.n
        self.points = np.zeros(self.n, np.int64)
        self.inliers = np.zeros(self.n, np.int64)
        self.keyframes: list[int] = []
        self.ba_iterations = 0
        self.ba_runs = 0
        self.reinits = 0  # frames placed by re-initialising the map from their pair (``reinitialise``)
        self.radial_k1 = 0.0  # the radial distortion found by the final self-calibrating adjustment
        self.calibration: dict[str, float] = {}  # the self-calibration's k1, its sigma and statistic, iterations
        self.global_size = dict(points=0, observations=0)  # the final global adjustment's problem

    # ---- observations
    def observed(self, f: int):
        """(track ids, pixels) of the keypoints of frame f that belong to a track."""
        t = self.tracks.track_of[f]
        k = np.nonzero(t >= 0)[0]
        return t[k], self.kp[f][k].astype(np.float64)

    def shared(self, a: int, b: int):
        """(track ids, pixels in a, pixels in b) of the tracks seen in both frames."""
        ta, xa = self.observed(a)
        tb, xb = self.observed(b)
        common, ia, ib = np.intersect1d(ta, tb, assume_unique=True, return_indices=True)
        return common, xa[ia], xb[ib]

    def map_observations(self, f: int):
        """(track ids, world points, pixels) of frame f's tracks that have a 3D point."""
        t, x = self.observed(f)
        ok = np.isfinite(self.X[t, 0])
        return t[ok], self.X[t[ok]], x[ok]

    # ---- steps
    def initialise(self, f0: int) -> int | None:
        """Initial map from frame f0 and the first frame k whose two-view reconstruction (R, t from the F of
        their shared tracks, |t| = k - f0) has a median triangulation angle of ``init_parallax_deg``; returns k
        or None. (Adjacent pairs of a slow start are too short a baseline: their F's translation direction can
        be tens of degrees off.) A frame k whose median rotation-free parallax to f0 is under
        ``guard_min_parallax_deg`` is never the initial pair: the frames of a standing car give a verified F
        whose translation is noise, and the few noise points with a large triangulation angle would pass."""
        c = self.c
        chosen = None
        for k in range(f0 + 1, min(self.n, f0 + 1 + c["init_max_frames"])):
            ids, xa, xb = self.shared(f0, k)
            if len(ids) < c["init_min_points"]:
                break
            res = ransac.ransac_fundamental(xa, xb, seed=ransac.pair_seed(0, f"vo-init:{f0}:{k}"))
            if not res["verified"]:
                continue
            inl = res["inliers"]
            E = two_view.essential_from_fundamental(res["F"], self.K)
            R, t = two_view.pose_from_essential(E, xa[inl], xb[inl], self.K)
            if np.median(rotation_free_parallax_deg(xa[inl], xb[inl], R, self.K)) < c["guard_min_parallax_deg"]:
                continue  # (almost) no translation, as while the car stands: F's t and its points are noise
            T = to_matrix(R, t / np.linalg.norm(t) * (k - f0))
            X, keep, par = triangulate_two_view(
                xa[inl], xb[inl], np.eye(4), T, self.K, c["triangulation_max_error"], c["min_parallax_deg"]
            )
            if keep.sum() < c["init_min_points"]:
                continue
            chosen = (k, T, ids[inl][keep], X[keep])
            if np.median(par[keep]) >= c["init_parallax_deg"]:
                break
        if chosen is None:
            return None
        k, T, ids, X = chosen
        self.T[f0], self.T[k] = np.eye(4), T
        self.X[ids] = X
        for f in (f0, k):
            self.tracked[f], self.method[f] = True, "pnp"
        self.keyframes = [f0, k]
        self.bundle_adjust()
        for f in range(f0 + 1, k):
            self.track(f, guard=False)
        return k

    def solve_pnp(self, f: int) -> dict:
        c = self.c
        ids, Xw, x = self.map_observations(f)
        self.points[f] = len(ids)
        r = solve_pnp(Xw, x, self.K, dict(c, refine_lm=True))
        self.inliers[f] = r["inliers"]
        return r

    def recent_step(self, f: int) -> float | None:
        """Median translation length of the last (up to 5) tracked, moving steps before frame f, or None."""
        steps = []
        g = f - 1
        while g >= 1 and len(steps) < 5:
            if self.tracked[g] and self.tracked[g - 1] and self.method[g] != "static":
                steps.append(np.linalg.norm((self.T[g] @ np.linalg.inv(self.T[g - 1]))[:3, 3]))
            g -= 1
        return float(np.median(steps)) if len(steps) >= 3 else None

    def guard(self, f: int, T: np.ndarray) -> str:
        """Why the pose T of frame f is implausible, or '': its rotation or translation direction disagrees
        with the F of the pair (f - 1, f) (reason starting 'rotation' / 'translation'), or its step length
        differs from the recent steps by more than ``guard_step_ratio`` ('step')."""
        prev = f - 1
        p = self.pm[prev] if prev >= 0 else {}
        if prev < 0 or not self.tracked[prev]:  # no reference: nothing to check against
            return ""
        rel = T @ np.linalg.inv(self.T[prev])
        if p.get("R") is not None:
            dev_r = two_view.rotation_angle_deg(rel[:3, :3] @ p["R"].T)
            if dev_r > self.c["guard_rotation_deg"]:
                return f"rotation: PnP {dev_r:.2f} deg from the F rotation (guard)"
            if np.linalg.norm(rel[:3, 3]) > 1e-9 and p.get("parallax_deg", 0.0) >= self.c["guard_min_parallax_deg"]:
                dev_t = two_view.angle_between_deg(rel[:3, 3], p["t"])
                if dev_t > self.c["guard_translation_deg"]:
                    return f"translation: PnP direction {dev_t:.1f} deg from F's (guard)"
        ref = self.recent_step(f)
        if ref is not None and ref > 0:
            ratio = np.linalg.norm(rel[:3, 3]) / ref
            r = self.c["guard_step_ratio"]
            if not 1 / r <= ratio <= r:
                return f"step: PnP step {ratio:.2f} x the recent steps (guard)"
        return ""

    def track(self, f: int, guard: bool = True, reinit: bool = False) -> bool:
        """Place frame f by PnP on the map (checked by ``guard``), else by its pair's F direction where only
        the translation or step is in doubt; where the map cannot place it, re-initialise from its pair
        (``reinit``, the sequence loop only) or take the previous motion. True where placed."""
        r = self.solve_pnp(f)
        if r["ok"]:
            why = self.guard(f, r["T"]) if guard else ""
            if not why:
                self.T[f], self.tracked[f], self.method[f], self.reason[f] = r["T"], True, "pnp", ""
                return True
            p = self.pm[f - 1]
            if why.startswith(("translation", "step")) and p.get("R") is not None:
                # F's rotation and direction; the length PnP's, or the recent steps' when that is the doubt
                rel = r["T"] @ np.linalg.inv(self.T[f - 1])
                length = np.linalg.norm(rel[:3, 3]) if why.startswith("translation") else self.recent_step(f)
                self.T[f] = to_matrix(p["R"], length * p["t"]) @ self.T[f - 1]
                self.tracked[f], self.method[f], self.reason[f] = True, "f_direction", why
                return True
            r = dict(ok=False, reason=why)
        if reinit and self.reinitialise(f, r["reason"]):
            return True
        self.fallback(f, r["reason"])
        return False

    def reinitialise(self, f: int, reason: str) -> bool:
        """Frame f, which the map cannot place, from its verified pair (f - 1, f). First f - 1 joins the map as
        a keyframe (its tracks triangulated against the window's keyframes: the shortest baseline), and f is
        tried once more by PnP on the points that adds (``pnp`` if it passes the guards). Else f takes the F's
        rotation and translation direction and the length of the recent steps; then f becomes a keyframe, so
        the map goes on past a turn that took its points out of view (and the windowed adjustment refines f
        with them). f - 1 may have any pose: tracked, the previous motion (a frame the map lost, whose pair had
        no verified F) or its predecessor's (a static frame after such a one): it joins the map with that pose,
        which the windowed adjustment then refines on the points it sees, so one lost frame cannot leave every
        later one to the previous motion. False where the pair has no verified F, f - 1 has no pose yet or no
        recent step length is known: the caller takes the previous motion."""
        p = self.pm[f - 1]
        length = self.recent_step(f)
        if p.get("R") is None or not np.isfinite(self.T[f - 1]).all() or length is None or not self.keyframes:
            return False
        if self.keyframes[-1] != f - 1:  # the shortest baseline: f - 1 joins the map first
            self.add_keyframe(f - 1)
            r = self.solve_pnp(f)
            if r["ok"] and not self.guard(f, r["T"]):
                self.T[f], self.tracked[f], self.method[f], self.reason[f] = r["T"], True, "pnp", ""
                return True
        self.T[f] = to_matrix(p["R"], length * p["t"]) @ self.T[f - 1]
        self.tracked[f], self.method[f], self.reason[f] = True, "reinit", reason
        self.reinits += 1
        self.add_keyframe(f)
        if self.log:
            self.log.info("frame %d: map lost (%s), re-initialised from its pair's F", f, reason)
        return True

    def fallback(self, f: int, reason: str) -> None:
        """Constant velocity from the previous two poses (or the previous pose)."""
        a, b = f - 1, f - 2
        if b >= 0 and np.all(np.isfinite(self.T[b])):
            self.T[f] = self.T[a] @ np.linalg.inv(self.T[b]) @ self.T[a]
        else:
            self.T[f] = self.T[a]
        self.tracked[f], self.method[f], self.reason[f] = False, "constant_velocity", reason
        if self.log:
            self.log.warning("frame %d not tracked (%s): previous motion used", f, reason)

    def search_map_points(self, f: int) -> int:
        """Find the window's map points in the tracked frame f (ORB-SLAM's search of the local map): every
        point with a 3D position that a window keyframe sees and frame f does not is projected with f's pose;
        a keypoint of f that has no 3D point of its own, within ``search_radius_px`` of the projection,
        becomes an observation of that point when its descriptor is the nearest of the keypoints in the
        radius by ``search_ratio`` (Lowe's test), at most ``search_max_distance`` from it (L2, in the
        descriptors' units: OpenCV's uint8 SIFT, norm about 512), and no other point claims it more closely. A
        keypoint whose track has no 3D point yet brings its whole track along (the track is merged where it
        never shares a frame with the point's). Returns the observations added to frame f."""
        c = self.c
        r = c["search_radius_px"]
        if self.desc is None or r <= 0:
            return 0
        tof = self.tracks.track_of
        # the window's points, each with its newest keyframe observation's descriptor, that f does not see
        groups = [(kf, np.nonzero(tof[kf] >= 0)[0]) for kf in reversed(self.keyframes[-c["window"] :])]
        cand_t = np.concatenate([tof[kf][k] for kf, k in groups])
        cand_d = np.concatenate([self.desc[kf][k] for kf, k in groups])
        ok = np.isfinite(self.X[cand_t, 0]) & ~np.isin(cand_t, tof[f])
        cand_t, cand_d = cand_t[ok], cand_d[ok]
        cand_t, first_seen = np.unique(cand_t, return_index=True)  # the first of a track: its newest keyframe
        cand_d = cand_d[first_seen]
        if len(cand_t) == 0:
            return 0
        uv, z, _ = project(self.T[f][None], self.X[cand_t], self.K)
        front = z[:, 0] > 1e-6
        cand_t, uv, cand_d = cand_t[front], uv[front, 0], cand_d[front]
        own = tof[f]
        free = np.nonzero((own < 0) | ~np.isfinite(self.X[np.maximum(own, 0), 0]))[0]
        if len(free) == 0 or len(cand_t) == 0:
            return 0
        pi, qi = pairs_within(uv, self.kp[f][free].astype(np.float64), r)
        if len(pi) == 0:
            return 0
        dd = np.linalg.norm(cand_d[pi].astype(np.float32) - self.desc[f][free[qi]].astype(np.float32), axis=1)
        # per point: nearest and second-nearest descriptor within the radius
        order = np.lexsort((dd, pi))
        pi, qi, dd = pi[order], qi[order], dd[order]
        first = np.r_[True, pi[1:] != pi[:-1]]
        second_d = np.full(len(pi), np.inf)
        has_second = np.r_[pi[1:] == pi[:-1], False] & first
        second_d[has_second] = dd[np.nonzero(has_second)[0] + 1]
        keep = first & (dd < c["search_ratio"] * second_d) & (dd <= c["search_max_distance"])
        pi, qi, dd = pi[keep], qi[keep], dd[keep]
        if len(pi) == 0:
            return 0
        # one point per keypoint: the nearest descriptor
        order = np.lexsort((dd, qi))
        pi, qi = pi[order], qi[order]
        uniq = np.r_[True, qi[1:] != qi[:-1]]
        added = 0
        for p, q in zip(pi[uniq].tolist(), qi[uniq].tolist()):
            tid, kp = int(cand_t[p]), int(free[q])
            old = int(own[kp])
            if old < 0:
                own[kp] = tid
                added += 1
                continue
            obs = [(g, k) for g, k in self.tracks.observations(old).items() if tof[g][k] == old]
            if any(np.any(tof[g] == tid) for g, _ in obs):
                continue  # the two tracks share a frame: not one point
            for g, k in obs:
                tof[g][k] = tid
            added += 1
        self.found += added
        return added

    def parallax_to(self, kf: int, f: int) -> float:
        ids, xa, xb = self.shared(kf, f)
        if len(ids) == 0:
            return 0.0
        R = (self.T[f] @ np.linalg.inv(self.T[kf]))[:3, :3]
        return float(np.median(rotation_free_parallax_deg(xa, xb, R, self.K)))

    def needs_keyframe(self, f: int) -> bool:
        c, kf = self.c, self.keyframes[-1]
        if f - kf >= c["keyframe_max_gap"]:
            return True
        n_kf = len(self.map_observations(kf)[0])
        if self.inliers[f] < c["keyframe_track_ratio"] * n_kf:
            return True
        return self.parallax_to(kf, f) >= c["keyframe_parallax_deg"]

    def add_keyframe(self, f: int) -> None:
        c = self.c
        window = self.keyframes[-(c["window"] - 1) :]
        ids_f, x_f = self.observed(f)
        new = ~np.isfinite(self.X[ids_f, 0])
        for kf in window:  # oldest first: the widest baseline triangulates a track
            if not new.any():
                break
            tk, xk = self.observed(kf)
            common, ia, ib = np.intersect1d(ids_f[new], tk, assume_unique=True, return_indices=True)
            if len(common) == 0:
                continue
            X, keep, _ = triangulate_two_view(
                xk[ib],
                x_f[new][ia],
                self.T[kf],
                self.T[f],
                self.K,
                c["triangulation_max_error"],
                c["new_point_parallax_deg"],
            )
            self.X[common[keep]] = X[keep]
            new = ~np.isfinite(self.X[ids_f, 0])
        self.keyframes.append(f)
        self.bundle_adjust()
        window = self.keyframes[-c["window"] :]
        for g in range(window[-2] if len(window) >= 2 else f, f + 1):  # re-place the frames since the last keyframe
            if g not in window and self.tracked[g]:
                self.replace(g)

    def replace(self, f: int) -> None:
        """Frame f by PnP once more, on the points as they are now (later keyframes triangulate many of the
        tracks it sees); kept unless it turns the camera by more than the rotation guard."""
        r = self.solve_pnp(f)
        if (
            r["ok"]
            and two_view.rotation_angle_deg((r["T"] @ np.linalg.inv(self.T[f]))[:3, :3]) < self.c["guard_rotation_deg"]
        ):
            self.T[f] = r["T"]

    def observation_table(self, frames: list[int], weighted: bool = False) -> tuple[np.ndarray, Observations]:
        """(track ids (m,), their observations) of the tracks with a 3D point that at least two of the N
        ``frames`` see: the points of ``bundle_adjust`` are those ids in order, its cameras the frames'. With
        ``weighted`` (and keypoint sizes), each observation's standard deviation: max(1, its keypoint's size /
        ``observation_size_px``) px."""
        obs_ids = [self.observed(f) for f in frames]
        track = np.concatenate([t for t, _ in obs_ids])
        camera = np.concatenate([np.full(len(t), n) for n, (t, _) in enumerate(obs_ids)])
        uv = np.concatenate([x for _, x in obs_ids]).reshape(-1, 2)
        mapped = np.isfinite(self.X[track, 0])
        ids, point = np.unique(track[mapped], return_inverse=True)
        sigma = None
        if weighted and self.sizes is not None and self.c["observation_size_px"] > 0:
            size = np.concatenate([self.sizes[f][self.tracks.track_of[f] >= 0] for f in frames])
            sigma = np.maximum(1.0, size[mapped] / self.c["observation_size_px"])
        obs = Observations(point, camera[mapped], uv[mapped], sigma)
        multi = np.nonzero(obs.per_point(len(ids)) >= 2)[0]
        return ids[multi], obs.of_points(multi)

    def bundle_adjust(self, frames: list[int] | None = None, iterations: int | None = None) -> None:
        """Bundle adjustment of the last ``window`` keyframes (the newest ``window_free`` move) and their
        points, at most ``max_points_per_window`` of them; or, with ``frames``, of those keyframes and all
        their points, all but the first two moving, for ``iterations``."""
        c = self.c
        window = self.keyframes[-c["window"] :] if frames is None else frames
        N = len(window)
        ids, obs = self.observation_table(window, weighted=frames is None)
        cap = c["max_points_per_window"] if frames is None else len(ids)
        if len(ids) > cap:  # keep the longest-observed points
            order = np.argsort(-obs.per_point(len(ids)), kind="stable")[:cap]
            order.sort()
            ids, obs = ids[order], obs.of_points(order)
        if len(ids) == 0:
            return
        fixed = np.arange(N) < (max(2, N - c["window_free"]) if frames is None else 2)
        T, X, info = bundle_adjust(
            self.T[window],
            self.X[ids],
            obs,
            self.K,
            fixed,
            # the final adjustment of all keyframes as the self-calibrating one: point steps, gain-ratio damping
            dict(
                huber_px=c["huber_px"],
                max_iterations=c["ba_iterations"] if iterations is None else iterations,
                point_iterations=0 if frames is None else 1,
                gain_ratio_damping=frames is not None,
            ),
        )
        self.ba_iterations += info["iterations"]
        self.ba_runs += 1
        self._store_adjusted(window, ids, T, X, obs)

    def _store_adjusted(self, frames, ids, T, X, obs: Observations) -> None:
        """An adjustment's poses of ``frames`` and points ``ids`` into the map, the points with an observation
        farther off than ``outlier_px`` (or behind its camera) dropped (obs: the pixels the adjustment fitted)."""
        self.T[frames] = T
        err = reprojection_errors(T, X, obs, self.K)
        X[np.bincount(obs.point[err > self.c["outlier_px"]], minlength=len(X)) > 0] = np.nan
        self.X[ids] = X

    def unhealthy_map(self, observations: int) -> str:
        """Why the map is too weak to calibrate a camera from (empty if it is not): fewer keyframes than
        ``radial_min_keyframes``, fewer global-adjustment observations than ``radial_min_observations``, or a
        smaller share of the frames placed on the map (not bridged by a fallback) than
        ``radial_min_tracked_share``; a lost map's k1 fits its errors, not the lens."""
        c = self.c
        tracked = float(np.mean([m not in ("constant_velocity", "skip_pair") for m in self.method[1:]]))
        if len(self.keyframes) < c["radial_min_keyframes"]:
            return f"{len(self.keyframes)} keyframes, fewer than radial_min_keyframes {c['radial_min_keyframes']}"
        if observations < c["radial_min_observations"]:
            return f"{observations} observations, fewer than radial_min_observations {c['radial_min_observations']}"
        if tracked < c["radial_min_tracked_share"]:
            return f"{100 * tracked:.0f} % of the frames on the map, below radial_min_tracked_share"
        return ""

    def calibrate_radial(self) -> None:
        """The final global bundle adjustment of all keyframes but the first two and all their points, with
        self-calibration of a radial distortion k1 (``radial.py``) where the images ask for one: first with k1
        as one more unknown (``radial_iterations`` at most), and k1 is kept when it is significant, its Wald
        statistic (k1 / its standard deviation)^2 above ``radial_min_chi2`` (``k1_wald_statistic``; the
        default 100 asks for a 10-sigma k1: the nominal 10.8 of p = 0.001 assumes independent keypoint errors,
        and the embedded set's undistorted renders reach 1-10, the KITTI sample about 8000); else the pinhole
        adjustment from the VO's poses (``global_ba_iterations``) replaces it. With k1, every frame's keypoints
        are undistorted for what follows (the other frames' placement)."""
        c = self.c
        kfs = self.keyframes
        ids, obs = self.observation_table(kfs)
        self.global_size = dict(points=len(ids), observations=len(obs.point))
        if len(ids) == 0:
            return
        fixed = np.arange(len(kfs)) < 2
        self.calibration = {}
        unhealthy = self.unhealthy_map(len(obs.point))
        if unhealthy:
            self.calibration = dict(skipped=unhealthy)
            if self.log:
                self.log.warning("no radial self-calibration: %s", unhealthy)
        if c["radial_iterations"] > 0 and not unhealthy:
            # embedded point iterations (11 iterations instead of 31 on the KITTI sample, the same optimum) and
            # the gain-ratio damping (16 trials instead of 38 on the sample's later caches); the windowed
            # adjustments run without either: there they cost more time than they save
            conf = dict(
                huber_px=c["huber_px"],
                max_iterations=c["radial_iterations"],
                point_iterations=1,
                gain_ratio_damping=True,
            )
            T, X, info = bundle_adjust(self.T[kfs], self.X[ids], obs, self.K, fixed, conf, k1=0.0)
            self.ba_iterations += info["iterations"]
            self.ba_runs += 1
            obs_u = obs.with_uv(radial.undistort(obs.uv, self.K, info["k1"]))
            chi2, sigma = k1_wald_statistic(T, X, obs_u, self.K, fixed, info)
            self.calibration = dict(
                k1=info["k1"], k1_sigma=float(sigma), chi2=round(float(chi2), 1), iterations=info["iterations"]
            )
            if chi2 > c["radial_min_chi2"]:
                self.radial_k1 = float(info["k1"])
                flat = radial.undistort(np.concatenate(self.kp), self.K, self.radial_k1).astype(np.float32)
                self.kp = np.split(flat, np.cumsum([len(k) for k in self.kp])[:-1])
                self._store_adjusted(kfs, ids, T, X, obs_u)
                return
        if c["global_ba_iterations"] > 0:
            self.bundle_adjust(kfs, c["global_ba_iterations"])

    # ---- the sequence
    def run(self) -> dict | None:
        """Poses of all frames, or None when no initial pair was found (the caller falls back)."""
        f0 = 0
        k = None
        while f0 < min(self.n - 1, 10):
            k = self.initialise(f0)
            if k is not None:
                break
            f0 += 1
        if k is None:
            return None
        for f in range(f0):  # frames before the map: the first mapped pose
            self.T[f] = self.T[f0]
            self.reason[f] = "before the initial pair"
        for f in range(k + 1, self.n):
            p = self.pm[f - 1]
            if p.get("static"):
                self.T[f], self.tracked[f], self.method[f] = self.T[f - 1], self.tracked[f - 1], "static"
                continue
            if self.track(f, reinit=True):
                if self.method[f] == "reinit":
                    continue  # a keyframe already
                if self.search_map_points(f) and self.method[f] == "pnp":
                    self.replace(f)  # placed again with the points found
                if not self.tracked[f - 1] and f >= 2 and self.tracked[f - 2] and self.method[f - 1] != "static":
                    # one untracked frame between two tracked ones: half-way between them
                    self.T[f - 1] = interpolate_half(self.T[f] @ np.linalg.inv(self.T[f - 2])) @ self.T[f - 2]
                    self.method[f - 1] = "skip_pair"
                if self.needs_keyframe(f):
                    self.add_keyframe(f)
        if len(self.keyframes) > 2:
            self.calibrate_radial()
        # the frames that are not keyframes, once more on the final points (later keyframes triangulated many
        # of the tracks they see)
        kfs = set(self.keyframes)
        for f in range(f0, self.n):
            if self.tracked[f] and f not in kfs and self.method[f] != "static":
                self.replace(f)
        # the frames whose pose follows from their neighbours', from the neighbours as they ended: a static
        # frame is its predecessor's pose, a bridged frame (skip_pair) half-way between its two neighbours
        for f in range(f0 + 1, self.n):
            if self.method[f] == "static":
                self.T[f] = self.T[f - 1]
            elif self.method[f] == "skip_pair" and f + 1 < self.n:
                self.T[f] = interpolate_half(self.T[f + 1] @ np.linalg.inv(self.T[f - 1])) @ self.T[f - 1]
        # world = the first frame's camera
        T0inv = np.linalg.inv(self.T[0])
        T_cw = self.T @ T0inv
        absolute = np.linalg.inv(T_cw)
        relative = np.stack([T_cw[i + 1] @ absolute[i] for i in range(self.n - 1)])
        return dict(
            absolute=absolute,
            relative=relative,
            frame_method=self.method,
            frame_reason=self.reason,
            tracked=self.tracked.copy(),
            points=self.points,
            inliers=self.inliers,
            keyframes=list(self.keyframes),
            ba_runs=self.ba_runs,
            ba_iterations=self.ba_iterations,
            initial_pair=(f0, k),
            search_found=self.found,
            reinits=self.reinits,
            radial_k1=self.radial_k1,
            radial_calibration=self.calibration,
            global_ba=self.global_size,
        )
