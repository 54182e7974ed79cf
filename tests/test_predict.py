"""Using a trained model without the workflow: train.evaluation.predict_depth and predict_poses on the embedded set."""

from __future__ import annotations

import subprocess
import sys

import cv2
import numpy as np
import pytest
import torch
from helpers import REPO, train_tiny_run, write_image

from preprocess.data.kitti import read_poses_file
from train.evaluation.evaluate import chain_snippets
from train.evaluation.evaluate_trajectory import read_tum
from train.evaluation.infer import predict
from train.trainer import load_model


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """Two steps of training on a 6-frame embedded sequence cached at 64 x 208; returns (weights, frames folder,
    cache)."""
    root = train_tiny_run(tmp_path_factory.mktemp("predict"))
    return root / "run" / "weights.pt", root / "data" / "sequences" / "00" / "image_2", root / "train_cache.h5"


def run(module, *args):
    return subprocess.run(
        [sys.executable, "-m", f"train.evaluation.{module}", *map(str, args)], capture_output=True, text=True, cwd=REPO
    )


def test_weights_record_the_training_size(trained):
    assert tuple(torch.load(trained[0], weights_only=True)["image_size"]) == (208, 64)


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


def test_mirrored_prediction_is_the_networks_on_the_mirrored_images_mapped_back(trained, tmp_path):
    """``predict(mirror=True)`` on a copy of the cache whose images are flipped left to right feeds the networks
    the original images: its depth is the original's flipped back and each motion T comes back as S T S."""
    import shutil

    import h5py

    weights, _, cache = trained
    model = load_model(weights)
    copy = tmp_path / "mirrored.h5"
    shutil.copy(cache, copy)
    with h5py.File(copy, "r+") as f:
        f["images"][...] = f["images"][()][:, :, ::-1]  # (N, H, W, C): the width axis
    plain, mirrored = predict(model, cache), predict(model, copy, mirror=True)
    S = np.diag([-1.0, 1.0, 1.0, 1.0])
    assert np.abs(plain["window_poses"][..., 0, 1:3]).max() > 1e-4  # motions a mirror changes
    np.testing.assert_allclose(mirrored["window_poses"], S @ plain["window_poses"] @ S, atol=1e-6)
    np.testing.assert_allclose(mirrored["poses"], S @ plain["poses"] @ S, atol=1e-6)
    np.testing.assert_array_equal(mirrored["depth"], plain["depth"][:, :, ::-1])
    assert not np.array_equal(plain["depth"], plain["depth"][:, :, ::-1])


@pytest.mark.parametrize("cx", [103.5, 101.7, 106.2])
def test_the_mirror_puts_each_point_at_twice_the_principal_point_minus_its_x(cx):
    """``mirror_through_camera``: a bright point at x (sub-pixel, a Gaussian blob) lands at 2 c_x - x, and twice
    mirrored the image comes back away from the shifted-in band: the mirrored world seen through the same K."""
    from train.evaluation.infer import mirror_through_camera

    h, w = 16, 208
    xs = np.arange(w, dtype=np.float64)
    rng = np.random.default_rng(0)
    for x0 in rng.uniform(20, w - 20, 5):
        img = np.exp(-0.5 * ((xs - x0) / 1.5) ** 2)[None, :, None].repeat(h, 0)[None].astype(np.float32)
        row = mirror_through_camera(img, cx)[0, 8, :, 0].astype(np.float64)
        assert abs((row * xs).sum() / row.sum() - (2 * cx - x0)) < 0.02
    phase = rng.uniform(0, 2 * np.pi, (2, 1, 1, 3))  # smooth images: a bilinear shift keeps them
    img = (0.5 + 0.5 * np.sin(xs[None, None, :, None] / 9.0 + phase)).repeat(h, 1).astype(np.float32)
    back = mirror_through_camera(mirror_through_camera(img, cx), cx)
    band = int(np.ceil(abs(2 * cx - (w - 1)))) + 1
    np.testing.assert_allclose(back[:, :, band:-band], img[:, :, band:-band], atol=0.01 if band > 1 else 0)
    if band == 1:  # c_x at the centre: the exact flip
        np.testing.assert_array_equal(mirror_through_camera(img, cx), img[:, :, ::-1])


def test_the_learning_curve_scores_a_sequence_and_its_mirror_without_ground_truth_depth(
    trained, tmp_path, odometry_root
):
    """``--score-only --mirror`` on a validation cache without ``gt_depth`` (KITTI odometry has none): a row for
    the sequence, one for its mirror (``predict(mirror=True)``'s snippet ATE), and their mean."""
    import json
    import shutil

    import h5py
    import yaml
    from helpers import odom_entry

    from train.evaluation.evaluate import evaluate_predictions, load_cache_arrays

    weights, _, cache = trained
    copy = tmp_path / "nodepth.h5"
    shutil.copy(cache, copy)
    with h5py.File(copy, "r+") as f:
        del f["gt_depth"]
    man = tmp_path / "m.yaml"  # the cache's dataset s, sequence 00, as a validation sequence
    man.write_text(yaml.safe_dump({"datasets": {"s": odom_entry(odometry_root, splits={"val": ["00"]})}}))
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    shutil.copy(weights, run_dir / "weights.pt")
    argv = ["--out", run_dir, "--score-only", "--mirror", "--score-caches", copy, "--manifest", man]
    r = subprocess.run(
        [sys.executable, REPO / "bench" / "learning_curve.py", *map(str, argv)], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr[-2000:]
    rows = {x["scored"]: x for x in json.loads((run_dir / "score.json").read_text())["rows"] if x["name"] == "trained"}
    assert set(rows) == {"s/00", "s/00 mirrored", "mean"}
    gt = load_cache_arrays(copy)
    model = load_model(weights)
    want = [evaluate_predictions(predict(model, copy, mirror=m), gt)["snippet_ate_all"]["mean"] for m in (0, 1)]
    assert want[0] != want[1]
    np.testing.assert_allclose([rows["s/00"]["ate_all"], rows["s/00 mirrored"]["ate_all"]], want, rtol=1e-6)
    np.testing.assert_allclose(rows["mean"]["ate_all"], np.mean(want), rtol=1e-6)
    assert rows["s/00"]["abs_rel"] is None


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


def predict_depth_cli(argv, capsys) -> tuple[int, str]:
    """``predict_depth`` in this process: its exit status and stderr."""
    from train.evaluation import predict_depth

    capsys.readouterr()
    try:
        predict_depth.main([str(a) for a in argv] + ["--device", "cpu"])
        code = 0
    except SystemExit as e:
        code = e.code
    return code, capsys.readouterr().err


def test_predict_depth_refuses_an_image_smaller_than_the_training_size(trained, tmp_path, capsys):
    weights = trained[0]
    img = tmp_path / "in" / "small.png"
    write_image(img, w=200, h=64, color=True)  # 8 px narrower than the training size 208 x 64
    code, err = predict_depth_cli([weights, img, "--out", tmp_path / "d"], capsys)
    expect = f"error: {img}: 200x64, smaller than the training size 208x64; pass --allow-upscale to resize it up\n"
    assert code == 2 and err == expect, err
    assert not (tmp_path / "d").exists()
    code, err = predict_depth_cli([weights, img, "--out", tmp_path / "d", "--allow-upscale"], capsys)
    assert code == 0 and "warning" not in err, err  # 200 / 64 is 4 % off 208 / 64: no warning
    assert np.load(tmp_path / "d" / "small.npy").shape == (64, 200)


def test_predict_depth_warns_once_per_image_size_of_another_aspect_ratio(trained, tmp_path, capsys):
    weights = trained[0]
    folder = tmp_path / "in"
    write_image(folder / "a.png", w=416, h=256, seed=1)  # aspect 1.6, the training size's 3.25
    write_image(folder / "b.png", w=416, h=256, seed=2)
    write_image(folder / "c.png", w=416, h=128, seed=3)  # the training aspect ratio
    code, err = predict_depth_cli([weights, folder, "--out", tmp_path / "d"], capsys)
    warnings = [line for line in err.splitlines() if line.startswith("warning:")]
    assert code == 0 and len(warnings) == 1, err
    assert warnings[0].startswith(
        f"warning: {folder / 'a.png'}: aspect ratio of 416x256 differs from the training size 208x64"
    )
    for name, shape in (("a", (256, 416)), ("b", (256, 416)), ("c", (128, 416))):
        assert np.load(tmp_path / "d" / f"{name}.npy").shape == shape
    assert not [p for p in (tmp_path / "d").iterdir() if ".tmp" in p.name]


def test_an_output_folder_that_cannot_be_made_is_one_line(trained, tmp_path, capsys):
    weights, frames, _ = trained
    (tmp_path / "file").write_text("")
    code, err = predict_depth_cli([weights, frames, "--out", tmp_path / "file" / "d"], capsys)
    assert code == 2 and err.count("\n") == 1 and f"{tmp_path / 'file' / 'd'}: cannot create the output folder" in err
