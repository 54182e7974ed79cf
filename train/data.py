"""PyTorch ``Dataset`` of training snippets over one or many ``train_cache.h5`` files.

Each item is one snippet (target in the middle, sources around it) at the training resolution:

- ``target`` (3, H, W) and ``sources`` (L - 1, 3, H, W) float32 in [0, 1] (gray caches are repeated to 3 channels);
- ``K`` (3, 3) float32 pixels of the training image;
- ``matches`` (L - 1, num_matches, 4) float32 ``x_t, y_t, x_s, y_s``: F-inlier matches between the target and
  each source (target first), sampled afresh every epoch (``set_epoch``) from all the cached inliers of the
  pair; ``match_valid`` (L - 1, num_matches) bool. A pair with fewer than ``num_matches`` inliers uses each
  of them once and fills the remaining slots with repeats marked ``match_valid = False``, so a loss that
  honours the mask sees every real match exactly once (the original code padded with copies of the first
  match and counted them);
- ``weak_pose`` (L - 1, 4, 4) target-to-source weak motion T_s_t (X_s = R X_t + t, metres or the weak
  trajectory's scale) and ``weak_valid`` (L - 1,) bool (every adjacent pair between them valid);
- ``gt_pose`` (L - 1, 4, 4) target-to-source ground truth, ``depth`` (1, H, W) ground truth, where cached;
- ``source_valid`` (L - 1, 1, H, W) float32 in {0, 1}: the source pixels that hold image content (all ones
  unless the yaw or the mount augmentation rotated a source, which leaves a band it has no content for);
  ``target_valid`` (1, H, W) the same for the target (all ones unless the mount augmentation turned it);
- ``index``: the item index.

HDF5 files are opened lazily, read-only, once per worker process (never in ``__init__``, so the dataset
pickles into DataLoader workers).

Augmentations (``Augment``; all off by default, and the geometric ones should stay off for the geometric
variants unless their matches and poses are transformed too, which these are): photometric jitter applied
identically to all frames of a snippet, a random scale-and-crop (SfMLearner's 1.0-1.15) that updates K and
the matches, a horizontal flip that updates K, the matches and mirrors the poses (S T S, S = diag(-1, 1, 1)),
and a yaw augmentation: each source image is re-rendered as if its camera had turned by a further random yaw
dR about its centre, which for a pinhole camera is the homography K dR K^-1 whatever the depth, so the image
stays exact; the source's matches move by the same homography, its target-to-source poses become dR T, and
the band the turned camera sees but the recorded one did not is marked in ``source_valid`` (the losses drop
the pixels that sample it). It decouples the rotation from the scene: on a few sequences whose turns all go one
way, a pose network otherwise learns which scene turns which way instead of reading the turn from the images.
The stride augmentation takes, with its probability, the sources two frames from the target instead of one (the
snippet's frames t - 2, t, t + 2 for three), where the sequence has them: the same scene at twice the speed,
with the weak and ground-truth poses of those pairs and no matches (``match_valid`` false: matches are cached
for adjacent frames only). A pose network trained on few drives otherwise learns each scene's speed rather
than reading the step length from the images.
The standstill augmentation makes, with its probability, every source a copy of the target: a car standing
still, with identity weak and ground-truth motions, the weak ones marked invalid (a standing car's weak pose
gives no direction for the prior) and no matches. Standing still is rare in the cached snippets and belongs to
a few scenes (KITTI's static_frames.txt drops such frames; a pair without a baseline fails the
fundamental-matrix check), so a pose network learns the speed per scene and moves through a test drive's
stops. The other augmentations then apply as to any snippet (the yaw augmentation turns the copies).
The mount augmentation turns the camera of the whole snippet (target and sources) by one random yaw and pitch
dR, as if it were mounted at another angle: every image and both ends of every match move by K dR K^-1, every
target-to-source pose T becomes D T D^-1 (D = dR as a 4 x 4), the ground-truth depth z becomes the turned
camera's z of the same point, and the bands without content are marked in ``target_valid`` and
``source_valid``. The motion is unchanged but its direction in the camera frame turns by dR, so the pose
network cannot learn the direction of travel per scene and must read it from the images (the focus of
expansion).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np
import torch

from preprocess.data.synthetic_scene import rot_x, rot_y
from preprocess.utils.errors import DataError
from preprocess.utils.h5io import open_cache


@dataclass
class Augment:
    photometric: bool = False  # brightness / contrast / colour jitter, the same for all frames of a snippet
    scale_crop: bool = False  # random zoom in [1, max_scale] then crop back to the training size
    flip: bool = False  # horizontal flip with probability 0.5
    max_scale: float = 1.15
    yaw_deg: float = 0.0  # each source turned by a further yaw drawn uniformly from [-yaw_deg, yaw_deg]
    mount_deg: float = 0.0  # the whole snippet's camera turned by a yaw and a pitch, each uniform in +-mount_deg
    stride: float = 0.0  # probability of sources two frames from the target instead of one
    standstill: float = 0.0  # probability of sources that are copies of the target (no motion)


def _through_homography(points, H):
    """Pixel points (..., 2) mapped by the 3 x 3 homography ``H`` (float64)."""
    q = np.concatenate([points, np.ones(points.shape[:-1] + (1,))], -1) @ H.T
    return q[..., :2] / q[..., 2:]


def _content_after_warp(content, H):
    """Where an image warped by ``H`` (``cv2.warpPerspective``, bilinear) holds content: all four bilinear
    neighbours inside the ``content`` mask (H, W) of the recorded image. Float32 in {0, 1}."""
    import cv2

    h, w = content.shape
    cover = cv2.warpPerspective(content, H, (w, h), flags=cv2.INTER_LINEAR, borderValue=0.0)
    return (cover >= 1.0 - 1e-4).astype(np.float32)


def turn_camera(imgs, K, matches, poses, depth, dR):
    """The mount augmentation (see the module docstring) for one rotation ``dR`` (3 x 3, the turned camera's
    axes X' = dR X): ``imgs`` (L, H, W, 3) are resampled through H = K dR K^-1 (pixels, centres at integers);
    ``matches`` (L - 1, N, 4) x_t, y_t, x_s, y_s both ends through H; every target-to-source pose (L - 1, 4, 4)
    T -> D T D^-1; ``depth`` (1, H, W) the target's z in metres, 0 where unknown, resampled (nearest) and made
    the turned camera's z. Returns (images, matches, poses, depth, valid (L, 1, H, W) the pixels with content)."""
    import cv2

    h, w = imgs.shape[1:3]
    Hm = K @ dR @ np.linalg.inv(K)
    out = np.stack(
        [cv2.warpPerspective(im, Hm, (w, h), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) for im in imgs]
    )
    cover = _content_after_warp(np.ones((h, w), np.float32), Hm)
    valid = np.broadcast_to(cover, (len(imgs), 1, h, w)).copy()
    moved = matches.copy()
    for c in (0, 2):
        moved[..., c : c + 2] = _through_homography(matches[..., c : c + 2], Hm)
    D = np.eye(4)
    D[:3, :3] = dR
    turned = {k: (D @ v @ D.T if v.ndim == 3 else v) for k, v in poses.items()}
    if depth is not None:
        z = cv2.warpPerspective(depth[0], Hm, (w, h), flags=cv2.INTER_NEAREST, borderValue=0.0)
        xs, ys = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
        rays = np.stack([xs, ys, np.ones_like(xs)], -1) @ np.linalg.inv(Hm).T  # the recorded pixel, homogeneous
        rays = rays @ np.linalg.inv(K).T  # its ray at z = 1 in the recorded camera
        depth = (z * (rays @ dR.T)[..., 2] / rays[..., 2]).astype(np.float32)[None]
    return out, moved.astype(np.float32), turned, depth, valid


class SnippetDataset(torch.utils.data.Dataset):
    def __init__(self, caches, num_matches: int = 100, augment: Augment | None = None, seed: int = 0):
        self.paths = [str(Path(p)) for p in caches]
        if not self.paths:
            raise ValueError("SnippetDataset needs at least one cache")
        self.num_matches = int(num_matches)
        self.augment = augment or Augment()
        self.seed = int(seed)
        self.epoch = 0
        self.items = []
        self.meta = []
        for c, p in enumerate(self.paths):
            with open_cache(p, "train_cache") as f:
                sn = f["snippets"][()]
                pairs = f["pairs"][()]
                self.meta.append(
                    dict(
                        pair_index={(int(a), int(b)): k for k, (a, b) in enumerate(pairs)},
                        has_depth="gt_depth" in f,
                        has_poses="gt_poses" in f,
                        size=tuple(f["images"].shape[1:3]),
                        frames=int(f["images"].shape[0]),
                    )
                )
                self.items += [(c, k) for k in range(len(sn))]
        sizes = {m["size"] for m in self.meta}
        if len(sizes) > 1:
            raise DataError(self.paths[0], f"caches have different training sizes {sorted(sizes)}")
        self._files: dict[int, h5py.File] = {}
        self._pid = None

    def __len__(self) -> int:
        return len(self.items)

    def set_epoch(self, epoch: int) -> None:
        """Match sampling (and augmentation) depends on (seed, epoch, index): call once per epoch."""
        self.epoch = int(epoch)

    def _file(self, c: int) -> h5py.File:
        if self._pid != os.getpid():  # first use in this process (e.g. a forked DataLoader worker)
            self._files = {}
            self._pid = os.getpid()
        if c not in self._files:
            self._files[c] = h5py.File(self.paths[c], "r")
        return self._files[c]

    def _pair_matches(self, f, meta, t: int, s: int, rng) -> tuple[np.ndarray, np.ndarray]:
        key = (min(t, s), max(t, s))
        p = meta["pair_index"].get(key)
        if p is None:
            raise DataError(f.filename, f"no cached matches for frames {key}")
        lo, hi = f["match_offsets"][p], f["match_offsets"][p + 1]
        m = f["matches"][lo:hi]
        if t > s:  # stored as (lower, higher): put the target first
            m = m[:, [2, 3, 0, 1]]
        n = len(m)
        out = np.zeros((self.num_matches, 4), np.float32)
        valid = np.zeros(self.num_matches, bool)
        if n >= self.num_matches:
            out[:] = m[rng.choice(n, self.num_matches, replace=False)]
            valid[:] = True
        elif n > 0:
            out[:n] = m[rng.permutation(n)]
            out[n:] = m[rng.integers(0, n, self.num_matches - n)]
            valid[:n] = True
        return out, valid

    def __getitem__(self, k: int) -> dict:
        c, s_idx = self.items[k]
        f, meta = self._file(c), self.meta[c]
        frames = [int(i) for i in f["snippets"][s_idx]]
        mid = len(frames) // 2
        t = frames[mid]
        srcs = frames[:mid] + frames[mid + 1 :]
        rng = np.random.default_rng([self.seed, self.epoch, k])
        strided = (
            self.augment.stride > 0
            and rng.random() < self.augment.stride
            and frames[0] - mid >= 0
            and frames[-1] + mid < meta["frames"]
        )
        if strided:
            frames = [t + 2 * (i - t) for i in frames]
            srcs = frames[:mid] + frames[mid + 1 :]
        still = self.augment.standstill > 0 and rng.random() < self.augment.standstill
        imgs = f["images"][frames[0] : frames[-1] + 1].astype(np.float32) / 255.0  # the span: one read
        imgs = imgs[[i - frames[0] for i in frames]]
        if imgs.shape[-1] == 1:
            imgs = np.repeat(imgs, 3, -1)
        K = f["K"][()].astype(np.float64)
        if strided or still:  # matches are cached for adjacent frames only: none for these pairs
            matches = np.zeros((len(srcs), self.num_matches, 4), np.float32)
            valid = np.zeros((len(srcs), self.num_matches), bool)
        else:
            mt, mv = zip(*(self._pair_matches(f, meta, t, s, rng) for s in srcs))
            matches, valid = np.stack(mt), np.stack(mv)
        weak_abs = f["weak_absolute"][frames[0] : frames[-1] + 1]
        wv = f["weak_valid"][()]
        weak = np.stack([np.linalg.inv(weak_abs[s - frames[0]]) @ weak_abs[t - frames[0]] for s in srcs])
        weak_valid = np.array([bool(np.all(wv[min(s, t) : max(s, t)])) for s in srcs])
        out = dict(weak_pose=weak, weak_valid=weak_valid)
        if meta["has_poses"]:
            gt = f["gt_poses"][frames[0] : frames[-1] + 1]
            out["gt_pose"] = np.stack([np.linalg.inv(gt[s - frames[0]]) @ gt[t - frames[0]] for s in srcs])
        if still:
            imgs = np.repeat(imgs[mid : mid + 1], len(frames), 0)
            out = {key: np.repeat(np.eye(4)[None], len(srcs), 0) for key in out if key != "weak_valid"}
            out["weak_valid"] = np.zeros(len(srcs), bool)
        depth = f["gt_depth"][t].astype(np.float32)[None] if meta["has_depth"] else None
        imgs, K, matches, out, depth = self._augment(imgs, K, matches, out, depth, rng)
        valid_px = np.ones((len(frames), 1) + imgs.shape[1:3], np.float32)
        if self.augment.mount_deg > 0:
            yaw, pitch = np.deg2rad(rng.uniform(-self.augment.mount_deg, self.augment.mount_deg, 2))
            dR = rot_y(yaw) @ rot_x(pitch)
            imgs, matches, out, depth, valid_px = turn_camera(imgs, K, matches, out, depth, dR)
        tgt_valid, src_valid = valid_px[mid], np.delete(valid_px, mid, 0)
        if self.augment.yaw_deg > 0:
            imgs, matches, out, src_valid = self._turn_sources(imgs, K, matches, out, mid, src_valid, rng)
        item = dict(
            target=torch.from_numpy(np.ascontiguousarray(imgs[mid].transpose(2, 0, 1))),
            sources=torch.from_numpy(np.ascontiguousarray(np.delete(imgs, mid, 0).transpose(0, 3, 1, 2))),
            K=torch.from_numpy(K.astype(np.float32)),
            matches=torch.from_numpy(matches),
            match_valid=torch.from_numpy(valid),
            source_valid=torch.from_numpy(np.ascontiguousarray(src_valid)),
            target_valid=torch.from_numpy(np.ascontiguousarray(tgt_valid)),
            index=k,
            **{key: torch.from_numpy(np.asarray(v, np.float32 if v.dtype != bool else bool)) for key, v in out.items()},
        )
        if depth is not None:
            item["depth"] = torch.from_numpy(np.ascontiguousarray(depth))
        return item

    def _augment(self, imgs, K, matches, poses, depth, rng):
        a = self.augment
        H, W = imgs.shape[1:3]
        if a.photometric:
            gain = rng.uniform(0.8, 1.2)
            contrast = rng.uniform(0.8, 1.2)
            colour = rng.uniform(0.9, 1.1, 3)
            mean = imgs.mean(axis=(1, 2, 3), keepdims=True)
            imgs = np.clip(((imgs - mean) * contrast + mean) * gain * colour, 0.0, 1.0).astype(np.float32)
        if a.scale_crop:
            import cv2

            s = rng.uniform(1.0, a.max_scale)
            h2, w2 = int(round(H * s)), int(round(W * s))
            y0, x0 = int(rng.integers(0, h2 - H + 1)), int(rng.integers(0, w2 - W + 1))
            sx, sy = w2 / W, h2 / H
            imgs = np.stack(
                [cv2.resize(im, (w2, h2), interpolation=cv2.INTER_LINEAR)[y0 : y0 + H, x0 : x0 + W] for im in imgs]
            )
            A = np.array([[sx, 0, 0.5 * sx - 0.5 - x0], [0, sy, 0.5 * sy - 0.5 - y0], [0, 0, 1.0]])
            K = A @ K
            matches = matches.copy()
            matches[..., [0, 2]] = matches[..., [0, 2]] * sx + (0.5 * sx - 0.5 - x0)
            matches[..., [1, 3]] = matches[..., [1, 3]] * sy + (0.5 * sy - 0.5 - y0)
            if depth is not None:
                d = cv2.resize(depth[0], (w2, h2), interpolation=cv2.INTER_NEAREST)[y0 : y0 + H, x0 : x0 + W]
                depth = d[None]
        if a.flip and rng.random() < 0.5:
            imgs = imgs[:, :, ::-1].copy()
            K = K.copy()
            K[0, 2] = W - 1 - K[0, 2]
            K[0, 1] = -K[0, 1]
            matches = matches.copy()
            matches[..., [0, 2]] = W - 1 - matches[..., [0, 2]]
            S = np.diag([-1.0, 1.0, 1.0, 1.0])
            poses = {k: (S @ v @ S if v.ndim == 3 else v) for k, v in poses.items()}
            if depth is not None:
                depth = depth[:, :, ::-1].copy()
        return imgs, K, matches, poses, depth

    def _turn_sources(self, imgs, K, matches, poses, mid, src_valid, rng):
        """The yaw augmentation (see the module docstring): source j is resampled through H_j = K dR_j K^-1
        (pixels, centres at integers, as ``cv2.warpPerspective`` maps them), dR_j a turn about the camera's y
        axis (down) by an angle uniform in +-``yaw_deg``; matches (x_s, y_s) -> H_j (x_s, y_s); every
        target-to-source pose T -> dR_j T; the content mask ``src_valid`` (L - 1, 1, H, W) moves with the image.
        Returns (images, matches, poses, source_valid)."""
        import cv2

        H_img, W_img = imgs.shape[1:3]
        imgs, matches = imgs.copy(), matches.copy()
        poses = {k: v.copy() for k, v in poses.items()}
        valid = np.empty((len(imgs) - 1, 1, H_img, W_img), np.float32)
        for j, i in enumerate(i for i in range(len(imgs)) if i != mid):
            dR = rot_y(np.deg2rad(rng.uniform(-self.augment.yaw_deg, self.augment.yaw_deg)))
            Hj = K @ dR @ np.linalg.inv(K)
            size = (W_img, H_img)
            imgs[i] = cv2.warpPerspective(imgs[i], Hj, size, flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            valid[j, 0] = _content_after_warp(src_valid[j, 0], Hj)
            matches[j, :, 2:] = _through_homography(matches[j, :, 2:], Hj)
            D = np.eye(4)
            D[:3, :3] = dR
            for k, v in poses.items():
                if v.ndim == 3:
                    poses[k][j] = D @ v[j]
        return imgs, matches, poses, valid

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_files"], state["_pid"] = {}, None  # h5py handles do not pickle; reopened in the worker
        return state
