"""Benchmark: the bundle adjustment's time and peak memory against the number of keyframes, beside pycolmap's.

A synthetic forward drive (keyframes ``--spacing`` m apart, gentle turns, ``--points`` new points per keyframe,
each seen by the next 3-14 keyframes where in the image, 0.5 px noise, the first two keyframes fixed, the others
perturbed by 0.2 deg and 5 cm, the points by 10 cm) is adjusted with a fixed number of Levenberg-Marquardt
iterations by ``bundle_adjustment.bundle_adjust`` with its block-banded reduced system (the default), with the
reduced system dense (``dense_max_cameras`` past the size: how it scaled before), and by pycolmap's Ceres adjuster
(``colmap_bundle_adjustment``: the same Huber loss, fixed cameras and iterations, one thread). Each run is a child
process, so its peak resident memory is its own (``resource.getrusage``). Prints one table: keyframes, points,
observations, solver, seconds, seconds per keyframe and its ratio to the smallest size's, peak memory, and the
cost each reaches, and the mean centre error of the keyframes against the truth (metres).

    python bench/bench_ba_scale.py [--keyframes 100 200 400 800] [--dense-up-to 400]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parent.parent

from preprocess.vo.bundle_adjustment import Observations, bundle_adjust, perturb, project  # noqa: E402

K = np.array([[718.0, 0.0, 607.0], [0.0, 718.0, 185.0], [0.0, 0.0, 1.0]])
SIZE = (1226, 370)


def drive(n: int, spacing: float, per_keyframe: int, seed: int = 0):
    """(true poses T_cw (n, 4, 4), true points (m, 3), observations, start poses, start points)."""
    rng = np.random.default_rng(seed)
    T = np.tile(np.eye(4), (n, 1, 1))
    c, yaw = np.zeros(3), 0.0
    for k in range(n):
        R = cv2.Rodrigues(np.array([0.0, yaw, 0.0]))[0].T
        T[k, :3, :3], T[k, :3, 3] = R, -R @ c
        c = c + R.T @ np.array([0.0, 0.0, spacing])
        yaw += np.radians(2.0) * np.sin(k / 15.0)
    home = np.repeat(np.arange(n), per_keyframe)
    local = np.c_[rng.uniform(-20, 20, len(home)), rng.uniform(-3, 2, len(home)), rng.uniform(10, 60, len(home))]
    X = np.einsum("nji,nj->ni", T[home, :3, :3], local - T[home, :3, 3])
    last = home + rng.integers(3, 15, len(home))
    point, camera, uv = [], [], []
    for k in range(n):  # keyframe k sees the points made at most 14 keyframes before it, where in the image
        p = np.nonzero((home <= k) & (last >= k))[0]
        pix, z, _ = project(T[k][None], X[p], K)
        ok = (z[:, 0] > 1.0) & np.all((pix[:, 0] >= 0) & (pix[:, 0] < SIZE), -1)
        point.append(p[ok])
        camera.append(np.full(ok.sum(), k))
        uv.append(pix[ok, 0])
    point, camera, uv = np.concatenate(point), np.concatenate(camera), np.concatenate(uv)
    seen = np.bincount(point, minlength=len(X)) >= 2
    new = np.cumsum(seen) - 1
    keep = seen[point]
    obs = Observations(new[point[keep]], camera[keep], uv[keep] + rng.normal(0, 0.5, (keep.sum(), 2)))
    X = X[seen]
    step = np.zeros((n, 6))
    step[2:, :3] = rng.normal(0, np.radians(0.2), (n - 2, 3))
    step[2:, 3:] = rng.normal(0, 0.05, (n - 2, 3))
    return T, X, obs, perturb(T, step), X + rng.normal(0, 0.1, X.shape)


def child(n, solver, a) -> dict:
    T, X, obs, T0, X0 = drive(n, a.spacing, a.points)
    fixed = np.arange(n) < 2
    t = time.perf_counter()
    if solver == "pycolmap":
        from preprocess.vo.colmap_bundle_adjustment import bundle_adjust_colmap

        T1, X1, _, _ = bundle_adjust_colmap(T0, X0, obs, K, fixed, huber_px=1.0, max_iterations=a.iterations)
        seconds = time.perf_counter() - t
        cost = bundle_adjust(T1, X1, obs, K, fixed, dict(max_iterations=0))[2]["cost"]
    else:
        conf = dict(max_iterations=a.iterations, min_relative_decrease=0.0)
        if solver == "ours, dense":
            conf["dense_max_cameras"] = n + 1
        T1, X1, info = bundle_adjust(T0, X0, obs, K, fixed, conf)
        seconds, cost = time.perf_counter() - t, info["cost"]
    centre = lambda A: np.einsum("nji,nj->ni", A[:, :3, :3], -A[:, :3, 3])  # noqa: E731
    return dict(
        keyframes=n,
        points=len(X),
        observations=len(obs),
        solver=solver,
        seconds=seconds,
        peak_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
        cost=cost,
        centre_error=float(np.linalg.norm(centre(T1) - centre(T), axis=1).mean()),
    )


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--keyframes", type=int, nargs="+", default=[100, 200, 400, 800], help="problem sizes")
    p.add_argument("--dense-up-to", type=int, default=400, help="largest size the dense reduced system runs at")
    p.add_argument("--spacing", type=float, default=3.0, help="metres between keyframes")
    p.add_argument("--points", type=int, default=290, help="new points per keyframe")
    p.add_argument("--iterations", type=int, default=3, help="Levenberg-Marquardt iterations of every solver")
    p.add_argument("--child", nargs=2, metavar=("KEYFRAMES", "SOLVER"), help=argparse.SUPPRESS)
    a = p.parse_args()
    if a.child:
        print(json.dumps(child(int(a.child[0]), a.child[1], a)))
        return
    rows = []
    print(
        "| keyframes | points | observations | solver | seconds | s per keyframe | ratio | peak MB | cost | centre error m |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    base = {}
    for n in sorted(a.keyframes):
        for solver in ("ours", "ours, dense", "pycolmap"):
            if solver == "ours, dense" and n > a.dense_up_to:
                continue
            args = [sys.executable, __file__, "--child", str(n), solver, "--spacing", str(a.spacing)]
            args += ["--points", str(a.points), "--iterations", str(a.iterations)]
            r = json.loads(subprocess.run(args, capture_output=True, text=True, check=True).stdout.splitlines()[-1])
            rows.append(r)
            per = r["seconds"] / n
            base.setdefault(solver, per)
            print(
                f"| {n} | {r['points']} | {r['observations']} | {solver} | {r['seconds']:.2f} | {per * 1000:.1f} ms |"
                f" {per / base[solver]:.2f}x | {r['peak_mb']:.0f} | {r['cost']:.0f} | {r['centre_error']:.4f} |",
                flush=True,
            )


if __name__ == "__main__":
    main()
