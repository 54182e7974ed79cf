"""Using a trained model without the workflow: train.evaluation.predict_depth and predict_poses on the embedded set."""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch
from helpers import REPO, small_opts, synthetic_pipeline

from preprocess.data.kitti import read_poses_file
from train.evaluation.evaluate import chain_snippets
from train.evaluation.evaluate_trajectory import read_tum
from train.evaluation.infer import predict
from train.trainer import load_model, train


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Two steps of training on a 6-frame embedded sequence cached at 64 x 208; returns (weights, frames folder,
    cache)."""
    root = tmp_path_factory.mktemp("predict")
    synthetic_pipeline(
        root,
        dict(seed=4, width=416, height=128, num_frames=6, moving_objects=False),
        cache_conf=dict(height=64, width=208),
    )
    opts = small_opts(root / "train_cache.h5", root / "run", max_steps=2, checkpoint_every=2, learning_rate=1e-4)
    train(opts, log=lambda m: None)
    return root / "run" / "weights.pt", root / "data" / "sequences" / "00" / "image_2", root / "train_cache.h5"


def run(module, *args):
    return subprocess.run(
        [sys.executable, "-m", f"train.evaluation.{module}", *map(str, args)], capture_output=True, text=True, cwd=REPO
    )


def test_weights_record_the_training_size(trained):
    assert tuple(torch.load(trained[0], weights_only=False)["image_size"]) == (208, 64)


def test_predict_depth_writes_kitti_png_npy_and_picture_at_the_image_size(trained, tmp_path):
    weights, frames, cache = trained
    r = run("predict_depth", weights, frames, "--out", tmp_path / "d", "--device", "cpu")
    assert r.returncode == 0, r.stderr[-2000:]
    names = sorted(p.stem for p in frames.glob("*.png"))
    depth = np.load(tmp_path / "d" / f"{names[2]}.npy")
    png = cv2.imread(str(tmp_path / "d" / f"{names[2]}.png"), cv2.IMREAD_UNCHANGED)
    assert depth.shape == (128, 416) and png.dtype == np.uint16 and png.shape == (128, 416)
    np.testing.assert_allclose(png / 256.0, depth, atol=0.5 / 256 + 1e-6)  # the KITTI convention, metres x 256
    assert (tmp_path / "d" / f"{names[2]}_disp.jpg").stat().st_size > 1000
    # the same network output as the workflow's inference on the cache (same frames, same resize)
    model = load_model(weights)
    ref = predict(model, cache)["depth"][2].astype(np.float32)  # training resolution
    small = cv2.resize(1.0 / depth, (208, 64), interpolation=cv2.INTER_AREA)
    np.testing.assert_allclose(small, 1.0 / ref, rtol=0.02)


def test_predict_poses_chains_the_pose_network_like_the_evaluation(trained, tmp_path):
    weights, frames, cache = trained
    r = run("predict_poses", weights, frames, "--out", tmp_path / "t.txt", "--device", "cpu")
    assert r.returncode == 0, r.stderr[-2000:]
    traj = read_poses_file(tmp_path / "t.txt")
    model = load_model(weights)
    pr = predict(model, cache)
    ref = chain_snippets(pr["poses"], pr["snippets"], 6)
    assert traj.shape == (6, 4, 4) and np.allclose(traj[0], np.eye(4))
    np.testing.assert_allclose(traj, ref, atol=1e-5)
    r = run("predict_poses", weights, frames, "--out", tmp_path / "t.tum", "--format", "tum", "--fps", "5")
    stamps, tum = read_tum(tmp_path / "t.tum")
    assert r.returncode == 0 and np.allclose(stamps, np.arange(6) / 5) and np.allclose(tum, traj, atol=1e-6)


@pytest.mark.parametrize(
    "args, message",
    [
        (["{frames}_missing", "--out", "{tmp}/t.txt"], "frame folder not found"),
        (["{frames}", "--out", "{tmp}/t.txt", "--distortion=-0.3,0.1,0,0"], "--distortion needs --intrinsics"),
        (["{frames}", "--out", "{tmp}/t.txt", "--intrinsics", "1,2,3"], "--intrinsics: expected 4 numbers, got 3"),
    ],
)
def test_predict_poses_names_bad_input(trained, tmp_path, args, message):
    weights, frames, _ = trained
    args = [a.format(frames=frames, tmp=tmp_path) for a in args]
    r = run("predict_poses", weights, *args)
    assert r.returncode != 0 and message in r.stderr, r.stderr[-1000:]
    r = run("predict_depth", tmp_path / "nope.pt", frames, "--out", tmp_path / "d")
    assert r.returncode == 2 and "weights file not found" in r.stderr
