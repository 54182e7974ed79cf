"""Probe of the monocular VO's map scale against ground truth, keyframe by keyframe.

Runs the ``mono`` weak-pose source (the stage's own code, with ``--conf`` on top of its defaults) on cached
features and matches, keeps the VO's final map, and for each keyframe compares the depth of the points it sees
(VO units, over the VO's median step length / the true one after frame ``--ref-from``) with the depth of the
same tracks triangulated from their first and last observation with the ground-truth poses (metres; tracks
whose true triangulation angle is under 0.5 deg are left out). A ratio of 1 is a map at the scale of the
trajectory's reference part; its drift over keyframes is the VO's scale drift, which no Sim(3) alignment
removes.

    python bench/vo_scale_probe.py --manifest workflow/manifests/kitti07_sample.yaml --dataset kitti07 \\
        --sequence 07 --features results/kitti07/07/features.h5 --matches results/kitti07/07/matches.h5
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from preprocess.data.datasets import resolve_sequence  # noqa: E402
from preprocess.geometry.two_view import triangulate_two_view  # noqa: E402
from preprocess.stages import weak_poses  # noqa: E402
from preprocess.vo import monocular  # noqa: E402


def run_vo(a) -> monocular.MonocularVO:
    """The stage's mono source on the caches; returns the VO object as it ended."""
    kept = {}
    original = monocular.MonocularVO.run

    def run(self):
        kept["vo"] = self
        return original(self)

    monocular.MonocularVO.run = run
    try:
        with tempfile.TemporaryDirectory() as tmp:
            weak_poses.main(
                {"source": "mono", **json.loads(a.conf)},
                a.manifest,
                a.dataset,
                a.sequence,
                a.features,
                a.matches,
                Path(tmp) / "w.h5",
                Path(tmp) / "w.txt",
            )
    finally:
        monocular.MonocularVO.run = original
    if "vo" not in kept:
        raise SystemExit("the VO did not run (no initial pair: the stage fell back to pairwise chaining)")
    return kept["vo"]


def sequence_and_vo(a):
    """The sequence of the parsed arguments (ground-truth poses required) and the VO as it ended on it."""
    _, seq = resolve_sequence(a.manifest, a.dataset, a.sequence)
    if seq.poses is None:
        raise SystemExit(f"{a.dataset}/{a.sequence}: no ground-truth poses")
    return seq, run_vo(a)


def vo_arguments(description: str) -> argparse.ArgumentParser:
    """The probes' common arguments: the sequence, its caches and the weak-pose settings."""
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--manifest", required=True)
    p.add_argument("--dataset", required=True)
    p.add_argument("--sequence", required=True)
    p.add_argument("--features", type=Path, required=True, help="features.h5 of the sequence")
    p.add_argument("--matches", type=Path, required=True, help="matches.h5 of the sequence")
    p.add_argument("--conf", default="{}", help="weak-pose settings as JSON, on top of the stage's defaults")
    return p


def main():
    p = vo_arguments(__doc__.splitlines()[0])
    p.add_argument("--ref-from", type=int, default=60, help="first frame of the part whose step scale is 1")
    p.add_argument("--points", type=int, default=400, help="points checked per keyframe")
    a = p.parse_args()
    seq, vo = sequence_and_vo(a)
    G = np.asarray(seq.poses, np.float64)  # camera-to-world
    Gcw = np.linalg.inv(G)
    est_steps = np.linalg.norm(np.diff(np.linalg.inv(vo.T)[:, :3, 3], axis=0), axis=1)
    gt_steps = np.linalg.norm(np.diff(G[:, :3, 3], axis=0), axis=1)
    moving = gt_steps[a.ref_from :] > 1e-3
    unit = np.median(est_steps[a.ref_from :][moving] / gt_steps[a.ref_from :][moving])
    print("| keyframe | true speed (m/frame) | points | checked | VO / true depth, median | 25-75 % |")
    print("|---|---|---|---|---|---|")
    for kf in vo.keyframes:
        ids, Xw, _ = vo.map_observations(kf)
        z_vo = (Xw @ vo.T[kf][:3, :3].T + vo.T[kf][:3, 3])[:, 2] / unit
        ratios = []
        for tid, z in zip(ids[: a.points], z_vo[: a.points]):
            obs = vo.tracks.observations(int(tid))
            f0, f1 = min(obs), max(obs)
            if f0 == f1:
                continue
            xa = vo.kp[f0][obs[f0]][None].astype(np.float64)
            xb = vo.kp[f1][obs[f1]][None].astype(np.float64)
            X, keep, angle = triangulate_two_view(xa, xb, Gcw[f0], Gcw[f1], vo.K, 1e9, 0.0)
            if not keep[0] or angle[0] < 0.5:
                continue
            z_gt = (Gcw[kf][:3, :3] @ X[0] + Gcw[kf][:3, 3])[2]
            if z_gt > 0:
                ratios.append(z / z_gt)
        if ratios:
            r = np.array(ratios)
            speed = gt_steps[min(kf, len(gt_steps) - 1)]
            print(
                f"| {kf} | {speed:.2f} | {len(ids)} | {len(r)} | {np.median(r):.3f} | "
                f"{np.percentile(r, 25):.2f}-{np.percentile(r, 75):.2f} |"
            )


if __name__ == "__main__":
    main()
