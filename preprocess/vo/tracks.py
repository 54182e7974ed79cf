"""Feature tracks: the connected components of the verified pairwise matches.

A node is (frame, keypoint); every verified inlier match of ``matches.h5`` is an edge; a track is a connected
component. A component that holds two keypoints of one frame (two matches disagreeing about where the point
went) keeps none of them in that frame. No new matching: tracks only chain what the match stage verified.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Tracks:
    """``track_of[f]`` (keypoints of frame f,) track id or -1; ``frames`` / ``keypoints`` (observations,)
    sorted by ``track`` (observations,); ``count`` tracks, each observed in at least two frames."""

    track_of: list
    track: np.ndarray
    frames: np.ndarray
    keypoints: np.ndarray
    count: int

    def observations(self, t: int) -> dict:
        """{frame: keypoint} of track t."""
        lo, hi = np.searchsorted(self.track, [t, t + 1])
        return dict(zip(self.frames[lo:hi].tolist(), self.keypoints[lo:hi].tolist()))

    def lengths(self) -> np.ndarray:
        return np.bincount(self.track, minlength=self.count)


def connected_components(num_nodes: int, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Label (num_nodes,) of the connected components of the graph with edges (a[k], b[k]): each node gets
    the smallest node index of its component (min-label propagation with pointer jumping)."""
    label = np.arange(num_nodes)
    a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
    while True:
        lo = np.minimum(label[a], label[b])
        new = label.copy()
        np.minimum.at(new, a, lo)
        np.minimum.at(new, b, lo)
        while True:  # pointer jumping: every node points at its label's label until that is a root
            jumped = new[new]
            if np.array_equal(jumped, new):
                break
            new = jumped
        if np.array_equal(new, label):
            return label
        label = new


def build_tracks(num_keypoints, edges) -> Tracks:
    """Tracks of a sequence. ``num_keypoints`` (frames,) keypoints per frame; ``edges``: iterable of
    (frame_a, frame_b, matches (M, 2) keypoint indices into a and b)."""
    offsets = np.concatenate([[0], np.cumsum(num_keypoints)]).astype(np.int64)
    ea, eb = [], []
    for fa, fb, m in edges:
        m = np.asarray(m, np.int64).reshape(-1, 2)
        ea.append(offsets[fa] + m[:, 0])
        eb.append(offsets[fb] + m[:, 1])
    n = int(offsets[-1])
    a = np.concatenate(ea) if ea else np.zeros(0, np.int64)
    b = np.concatenate(eb) if eb else np.zeros(0, np.int64)
    label = connected_components(n, a, b)
    frame_of = np.repeat(np.arange(len(num_keypoints)), num_keypoints)
    # drop (component, frame) cells holding more than one keypoint, then components seen in fewer than 2 frames
    cell = label * len(num_keypoints) + frame_of
    _, inv, cnt = np.unique(cell, return_inverse=True, return_counts=True)
    keep = cnt[inv] == 1
    comp_frames = np.bincount(label[keep], minlength=n)
    keep &= comp_frames[label] >= 2
    roots, track_ids = np.unique(label[keep], return_inverse=True)
    track_node = np.full(n, -1, np.int64)
    track_node[np.nonzero(keep)[0]] = track_ids
    nodes = np.nonzero(keep)[0]
    order = np.lexsort((frame_of[nodes], track_node[nodes]))
    nodes = nodes[order]
    return Tracks(
        track_of=[track_node[offsets[f] : offsets[f + 1]] for f in range(len(num_keypoints))],
        track=track_node[nodes],
        frames=frame_of[nodes],
        keypoints=nodes - offsets[frame_of[nodes]],
        count=len(roots),
    )
