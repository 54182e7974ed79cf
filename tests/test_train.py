"""Training: warping, losses, variants, resume and failure handling (small images, few steps)."""

import cv2
import numpy as np
import pytest
import torch
import yaml
from helpers import REPO, call_cli, small_opts, synthetic_pipeline

from preprocess.utils.errors import DataError
from train import losses
from train.data import SnippetDataset
from train.geometry import (
    epipolar_distance,
    euler_to_matrix,
    fundamental_from_pose,
    inverse_warp,
    matrix_to_euler,
    pose_vec_to_matrix,
)
from train.model import DepthPoseModel, batch_losses, terms_to_floats
from train.options import VARIANTS, Options, parse_options
from train.trainer import TrainingError, collate, train


@pytest.fixture(scope="module")
def small_cache(tmp_path_factory):
    """An embedded sequence of 10 frames, cached at 64 x 208."""
    root, _ = synthetic_pipeline(
        tmp_path_factory.mktemp("train"),
        dict(seed=6, width=416, height=128, num_frames=10, moving_objects=False),
        cache_conf=dict(height=64, width=208),
    )
    return root / "train_cache.h5"


def test_euler_round_trip_and_convention():
    a = torch.tensor([[0.1, -0.2, 0.3], [0.0, 0.5, -1.0]], dtype=torch.float64)
    np.testing.assert_allclose(matrix_to_euler(euler_to_matrix(a)).numpy(), a.numpy(), atol=1e-12)
    R = euler_to_matrix(a[:1])[0].numpy()
    Rx = cv2.Rodrigues(np.array([0.1, 0, 0]))[0]
    Ry = cv2.Rodrigues(np.array([0, -0.2, 0]))[0]
    Rz = cv2.Rodrigues(np.array([0, 0, 0.3]))[0]
    np.testing.assert_allclose(R, Rx @ Ry @ Rz, atol=1e-12)


def test_identity_warp_returns_target():
    img = torch.rand(2, 3, 24, 40)
    K = torch.tensor([[30.0, 0, 19.5], [0, 30.0, 11.5], [0, 0, 1]]).expand(2, 3, 3)
    warped, valid = inverse_warp(img, torch.full((2, 1, 24, 40), 5.0), torch.eye(4).expand(2, 4, 4), K)
    assert valid.all()
    torch.testing.assert_close(warped, img, atol=1e-5, rtol=0)  # align_corners=False: pixel centres map exactly


def test_warp_with_gt_reconstructs_target(small_cache):
    ds = SnippetDataset([small_cache])
    it = collate([ds[3]])
    depth = it["depth"].clone()
    known = depth > 0
    warped, valid = inverse_warp(it["sources"][:, 1], depth.clamp(min=0.1), it["gt_pose"][:, 1], it["K"])
    m = (valid * known).bool().expand(-1, 3, -1, -1)
    err = (warped - it["target"]).abs()[m]
    shifted = (it["sources"][:, 1] - it["target"]).abs()[m]
    assert err.median() < 0.03 and err.mean() < 0.5 * shifted.mean()


def test_fundamental_from_pose_zero_on_exact_matches_and_equals_opencv():
    rng = np.random.default_rng(0)
    K = torch.tensor([[200.0, 0, 104.0], [0, 200.0, 32.0], [0, 0, 1]], dtype=torch.float64)
    T = pose_vec_to_matrix(torch.tensor([0.05, -0.01, 0.9, 0.01, 0.05, -0.02], dtype=torch.float64))
    X = np.c_[rng.uniform(-5, 5, 50), rng.uniform(-1, 1, 50), rng.uniform(4, 30, 50)]
    p = X @ K.numpy().T
    p = p[:, :2] / p[:, 2:]
    Xs = X @ T[:3, :3].numpy().T + T[:3, 3].numpy()
    q = Xs @ K.numpy().T
    q = q[:, :2] / q[:, 2:]
    F_ = fundamental_from_pose(T, K)
    d = epipolar_distance(F_, torch.from_numpy(p), torch.from_numpy(q))
    assert d.max() < 1e-8
    F_cv, _ = cv2.findFundamentalMat(p, q, cv2.FM_8POINT)
    a, b = F_.numpy() / np.linalg.norm(F_.numpy()), F_cv / np.linalg.norm(F_cv)
    assert min(np.abs(a - b).max(), np.abs(a + b).max()) < 1e-6
    # the released code's E = R [t]x is wrong for a rotation not aligned with t
    wrong = (
        torch.linalg.inv(K).T @ T[:3, :3] @ torch.tensor(np.cross(np.eye(3), T[:3, 3].numpy()).T) @ torch.linalg.inv(K)
    )
    assert epipolar_distance(wrong, torch.from_numpy(p), torch.from_numpy(q)).max() > 0.1


def test_percentile_mask_removes_exactly_the_top_percent():
    torch.manual_seed(0)
    loss = torch.rand(2, 1, 50, 40)
    valid = torch.ones_like(loss)
    valid[1, :, :10] = 0
    m = losses.percentile_mask(loss, valid, 0.99)
    assert m[0].sum().item() == 1980  # 2000 valid pixels, 20 dropped
    assert m[1].sum().item() == round(0.99 * 1600) and (m[1] * (1 - valid[1])).sum() == 0
    assert loss[0][m[0] == 0].min() > loss[0][m[0] == 1].max()


def test_every_loss_has_finite_gradients(small_cache):
    ds = SnippetDataset([small_cache])
    batch = collate([ds[0], ds[1]])
    for variant in VARIANTS:
        opts = small_opts(small_cache, "unused", variant=variant, w_pose=0.1, w_geo=0.001)
        model = DepthPoseModel(opts)
        loss, terms = batch_losses(model, batch, opts)
        loss.backward()
        grads = [p.grad for p in model.parameters() if p.grad is not None]
        assert grads and all(torch.isfinite(g).all() for g in grads), variant
        assert np.isfinite(list(terms_to_floats(terms).values())).all()


def fixed_batch_loss(weights_or_none, opts, batch):
    """Loss on a fixed batch (batch-norm in training mode, no gradient): the trained or the initial model."""
    torch.manual_seed(opts.seed)
    model = DepthPoseModel(opts)
    if weights_or_none is not None:
        w = torch.load(weights_or_none, weights_only=True)
        model.encoder.load_state_dict(w["encoder"])
        model.decoder.load_state_dict(w["decoder"])
        if w["pose"] is not None:
            model.pose.load_state_dict(w["pose"])
    with torch.no_grad():
        return batch_losses(model, batch, opts)[1]["total"]


@pytest.mark.slow
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_each_variant_trains_and_its_loss_goes_down(small_cache, tmp_path, variant):
    opts = small_opts(small_cache, tmp_path, variant=variant, max_steps=16, batch_size=2)
    train(opts, log=lambda m: None)
    ds = SnippetDataset([small_cache])
    batch = collate([ds[k] for k in range(4)])
    before, after = fixed_batch_loss(None, opts, batch), fixed_batch_loss(tmp_path / "weights.pt", opts, batch)
    assert after < 0.97 * before, (variant, before, after)
    assert (tmp_path / "weights.pt").is_file() and (tmp_path / "options.yaml").is_file()
    assert yaml.safe_load((tmp_path / "options.yaml").read_text())["variant"] == variant


@pytest.mark.slow
@pytest.mark.parametrize("ema_decay", [0.0, 0.9])
def test_resume_gives_the_same_weights(small_cache, tmp_path, ema_decay):
    full = small_opts(small_cache, tmp_path / "full", max_steps=6, ema_decay=ema_decay)
    train(full, log=lambda m: None)
    part = small_opts(small_cache, tmp_path / "part", max_steps=3, ema_decay=ema_decay)
    train(part, log=lambda m: None)  # "killed" after the checkpoint at step 3
    names = ["weights.pt"] + (["weights_raw.pt"] if ema_decay else [])
    for name in names:
        (tmp_path / "part" / name).unlink()
    resumed = small_opts(small_cache, tmp_path / "part", max_steps=6, ema_decay=ema_decay)
    train(resumed, log=lambda m: None)
    for name in names:
        a = torch.load(tmp_path / "full" / name, weights_only=True)
        b = torch.load(tmp_path / "part" / name, weights_only=True)
        for part in ("encoder", "decoder", "pose"):
            assert set(a[part]) == set(b[part]) and a[part]
            for k in a[part]:
                torch.testing.assert_close(a[part][k], b[part][k], rtol=1e-5, atol=1e-6, msg=f"{name} {part}.{k}")


def test_weight_average_follows_its_recursion():
    """The average of a module's float state (a parameter and batch-norm statistics) against the recursion
    a_t = d_t a_(t-1) + (1 - d_t) w_t, d_t = min(decay, (1 + t) / (10 + t)), computed in numpy; the integer
    batch counter is copied, not averaged."""
    from train.trainer import WeightAverage

    rng = np.random.default_rng(3)
    net = torch.nn.Sequential(torch.nn.Linear(3, 4), torch.nn.BatchNorm1d(4)).double()
    average = WeightAverage(net, decay=0.6)
    expect = {k: v.numpy().copy() for k, v in net.state_dict().items() if v.is_floating_point()}
    for t in range(8):
        with torch.no_grad():
            for v in net.state_dict().values():
                if v.is_floating_point():
                    v.copy_(torch.from_numpy(rng.normal(size=tuple(v.shape))))
            net[1].num_batches_tracked.fill_(10 + t)
        average.update(net)
        d = min(0.6, (1 + t) / (10 + t))
        for k in expect:
            expect[k] = d * expect[k] + (1 - d) * net.state_dict()[k].numpy()
    for k, v in expect.items():
        np.testing.assert_allclose(average.state[k].numpy(), v, rtol=1e-12, atol=1e-12, err_msg=k)
    assert int(average.state["1.num_batches_tracked"]) == 17
    own = average.swapped_into(net)
    np.testing.assert_array_equal(net.state_dict()["0.weight"].numpy(), average.state["0.weight"].numpy())
    net.load_state_dict(own)
    assert not np.allclose(net.state_dict()["0.weight"].numpy(), average.state["0.weight"].numpy())


@pytest.mark.slow
def test_the_weight_average_leaves_the_training_as_it_is(small_cache, tmp_path):
    """With ``ema_decay`` the last step's weights (weights_raw.pt) are those of a run without it, bit for bit,
    and weights.pt holds other weights: the average."""
    train(small_opts(small_cache, tmp_path / "plain", max_steps=4), log=lambda m: None)
    train(small_opts(small_cache, tmp_path / "ema", max_steps=4, ema_decay=0.9), log=lambda m: None)
    plain = torch.load(tmp_path / "plain" / "weights.pt", weights_only=True)
    raw = torch.load(tmp_path / "ema" / "weights_raw.pt", weights_only=True)
    average = torch.load(tmp_path / "ema" / "weights.pt", weights_only=True)
    assert not (tmp_path / "plain" / "weights_raw.pt").exists()
    for part in ("encoder", "decoder", "pose"):
        for k in plain[part]:
            assert torch.equal(plain[part][k], raw[part][k]), f"{part}.{k}"
    assert average["options"]["ema_decay"] == 0.9
    assert any(not torch.equal(average["pose"][k], raw["pose"][k]) for k in raw["pose"])


def test_nan_loss_stops_with_a_clear_message(small_cache, tmp_path, monkeypatch):
    import train.trainer as tr

    calls = {"n": 0}
    real = tr.batch_losses

    def poisoned(model, batch, opts):  # the loss turns NaN at the 3rd step (e.g. a depth blow-up)
        calls["n"] += 1
        loss, terms = real(model, batch, opts)
        return (loss * float("nan"), terms) if calls["n"] >= 3 else (loss, terms)

    monkeypatch.setattr(tr, "batch_losses", poisoned)
    opts = small_opts(small_cache, tmp_path, max_steps=4, checkpoint_every=1)
    with pytest.raises(TrainingError, match="between steps 2 and 3 is not finite.*last good checkpoint"):
        train(opts, log=lambda m: None)
    ck = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert ck["step"] == 2 and all(torch.isfinite(v).all() for v in ck["model"].values() if v.is_floating_point())


def test_a_non_finite_step_changes_no_weight_and_no_optimizer_state(small_cache, tmp_path, monkeypatch):
    import copy

    import train.trainer as tr
    from train import distributed

    opts = small_opts(small_cache, tmp_path, max_steps=3)
    t = tr.Trainer(opts, tmp_path, torch.device("cpu"), distributed.Context(), lambda m: None)
    batches = iter(t.make_loader())
    t.train_step(t.model, next(batches))  # a good step first: Adam has moments and a step count
    # the weights (batch-norm statistics move in any forward pass and are not the optimizer's business)
    model0, optim0 = copy.deepcopy(dict(t.model.named_parameters())), copy.deepcopy(t.optim.state_dict())
    real = tr.batch_losses

    def poisoned(model, batch, o):
        loss, terms = real(model, batch, o)
        return loss * float("nan"), terms

    monkeypatch.setattr(tr, "batch_losses", poisoned)
    _, finite = t.train_step(t.model, next(batches))
    assert finite.item() == 0.0
    for k, v in t.model.named_parameters():
        assert torch.equal(v, model0[k]), k
    state0, state1 = optim0["state"], t.optim.state_dict()["state"]
    assert state0.keys() == state1.keys() and state0
    for i in state0:
        for k in ("step", "exp_avg", "exp_avg_sq"):
            assert torch.equal(state0[i][k], state1[i][k]), (i, k)


def test_checkpoint_of_another_variant_is_refused(small_cache, tmp_path):
    train(small_opts(small_cache, tmp_path, max_steps=1, checkpoint_every=1), log=lambda m: None)
    with pytest.raises(TrainingError, match="checkpoint of variant 'pairwise_matching'"):
        train(small_opts(small_cache, tmp_path, variant="baseline_mask", max_steps=2), log=lambda m: None)


def test_options_layering(tmp_path):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("num_layers: 18\nmax_steps: 7\n")
    o = parse_options(["--config", str(cfg), "--variant", "direct_weak_pose", "--max-steps", "9"])
    assert o.num_layers == 18 and o.max_steps == 9 and o.pose_source == "weak" and o.w_geo == 0.0
    d = parse_options([])
    assert (d.learning_rate, d.batch_size, d.num_layers, d.mask_percentile, d.w_smooth) == (1e-4, 4, 50, 0.99, 0.1)
    assert d.w_geo == 0.001 and d.variant == "pairwise_matching"


@pytest.mark.slow
def test_two_processes_match_one_process_with_the_doubled_batch(small_cache, tmp_path):
    """torchrun with 2 CPU processes (gloo, synchronised batch norm), batch 2 each, against one process with
    batch 4: the same weights up to float round-off (difference under 0.1 % of the update itself)."""
    import subprocess
    import sys
    from pathlib import Path

    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        yaml.safe_dump(
            dict(
                num_layers=18,
                max_steps=3,
                log_every=1,
                val_every=0,
                checkpoint_every=3,
                threads=1,
                learning_rate=1e-4,
                seed=0,
                variant="pairwise_matching",
            )
        )
    )
    common = ["--config", str(cfg), "--train-caches", str(small_cache)]
    one = subprocess.run(
        [sys.executable, "-m", "train.trainer", *common, "--batch-size", "4", "--out-dir", str(tmp_path / "one")],
        capture_output=True,
        text=True,
        cwd=Path(__file__).parent.parent,
    )
    assert one.returncode == 0, one.stderr[-2000:]
    two = subprocess.run(
        [
            sys.executable,
            "-m",
            "torch.distributed.run",
            "--nproc_per_node",
            "2",
            "--master_port",
            "29517",
            "-m",
            "train.trainer",
            *common,
            "--batch-size",
            "2",
            "--out-dir",
            str(tmp_path / "two"),
        ],
        capture_output=True,
        text=True,
        cwd=Path(__file__).parent.parent,
    )
    assert two.returncode == 0, two.stderr[-3000:]
    a = torch.load(tmp_path / "one" / "weights.pt", weights_only=True)
    b = torch.load(tmp_path / "two" / "weights.pt", weights_only=True)
    assert b["processes"] == 2
    torch.manual_seed(0)
    init = DepthPoseModel(Options.from_dict(a["options"]))
    for part, module in (("encoder", init.encoder), ("decoder", init.decoder), ("pose", init.pose)):
        start = module.state_dict()
        moved = sum((a[part][k].float() - start[k].float()).abs().sum() for k in start if start[k].is_floating_point())
        diff = sum((a[part][k].float() - b[part][k].float()).abs().sum() for k in start if start[k].is_floating_point())
        assert moved > 0 and diff < 1e-3 * moved, (part, float(diff), float(moved))  # measured: 3e-6 relative


def test_warp_validity_is_defined_by_pixel_centres():
    """A fronto-parallel plane and a sideways translation shift the image by exactly 2.5 px: the valid pixels
    are those whose sample lies between the source's outermost pixel centres, and every valid pixel is an
    interpolation of real pixels only (border padding: no blend with zeros)."""
    H, W, f, Z = 16, 24, 20.0, 4.0
    img = torch.rand(1, 3, H, W, dtype=torch.float64) + 0.5  # no zero pixel: a blend with padding would show
    K = torch.tensor([[f, 0, (W - 1) / 2], [0, f, (H - 1) / 2], [0, 0, 1]], dtype=torch.float64)[None]
    T = torch.eye(4, dtype=torch.float64)[None]
    T[0, 0, 3] = 2.5 * Z / f  # u_s = u_t + 2.5
    warped, valid = inverse_warp(img, torch.full((1, 1, H, W), Z, dtype=torch.float64), T, K)
    us = torch.arange(W, dtype=torch.float64) + 2.5
    expect = ((us >= 0) & (us <= W - 1)).expand(H, W)
    assert torch.equal(valid[0, 0].bool(), expect) and int(expect[0].sum()) == W - 3
    ref = 0.5 * (img[..., 2 : W - 1] + img[..., 3:W])  # u_s = u + 2.5 for u = 0..W-4
    torch.testing.assert_close(warped[..., : W - 3], ref, atol=1e-12, rtol=0)
    # SfMLearner's |grid| <= 1 test would also admit u_s in (W - 1, W - 0.5]: here the column u = W - 3
    assert not valid[0, 0, :, W - 3].any()


def test_window_valid_erodes_by_one_pixel():
    valid = torch.ones(1, 1, 8, 10)
    valid[..., 3, 4] = 0
    valid[..., :, 9] = 0
    w = losses.window_valid(valid)
    expect = torch.ones(8, 10)
    expect[2:5, 3:6] = 0
    expect[:, 8:] = 0
    assert torch.equal(w[0, 0], expect)  # the image edge itself does not erode (reflection padding in SSIM)


def test_percentile_mask_equals_a_per_image_reference():
    torch.manual_seed(1)
    loss = torch.rand(3, 1, 20, 30)
    valid = (torch.rand(3, 1, 20, 30) > 0.3).float()
    valid[2] = 0  # an image with no valid pixel keeps nothing
    m = losses.percentile_mask(loss, valid, 0.9)
    for b in range(3):
        vals = loss[b][valid[b] > 0]
        if vals.numel() == 0:
            assert m[b].sum() == 0
            continue
        thr = torch.kthvalue(vals, max(1, round(0.9 * vals.numel()))).values
        assert torch.equal(m[b].bool(), (valid[b] > 0) & (loss[b] <= thr))


def test_epipolar_loss_is_invariant_to_the_length_of_t():
    rng = np.random.default_rng(3)
    K = torch.tensor([[240.0, 0, 208.0], [0, 240.0, 64.0], [0, 0, 1]], dtype=torch.float64)[None]
    for trial in range(5):
        vec = torch.tensor(np.r_[rng.normal(0, 0.3, 3), rng.normal(0, 0.02, 3)], dtype=torch.float64)
        m = torch.tensor(rng.uniform([0, 0, 0, 0], [416, 128, 416, 128], (1, 40, 4)), dtype=torch.float64)
        v = torch.ones(1, 40, dtype=torch.bool)
        T1 = pose_vec_to_matrix(vec)[None]
        T100 = T1.clone()
        T100[:, :3, 3] *= 100
        T_small = T1.clone()
        T_small[:, :3, 3] *= 1e-4
        a = losses.geometric_loss(T1, K, m, v)
        assert a > 1.0  # random matches: far from the lines
        for other in (T100, T_small):
            torch.testing.assert_close(losses.geometric_loss(other, K, m, v), a, atol=1e-6, rtol=0)


def test_pose_prior_is_zero_at_the_weak_pose_and_positive_elsewhere():
    vec = torch.tensor([[0.1, -0.05, 0.9, 0.01, -0.02, 0.005], [0.0, 0.0, -1.0, 0.0, 0.03, 0.0]], dtype=torch.float64)
    T = pose_vec_to_matrix(vec)
    valid = torch.ones(2, dtype=torch.bool)
    assert losses.pose_prior_loss(T, T, valid) < 1e-12
    scaled = T.clone()
    scaled[:, :3, 3] *= 7.0  # the prior compares translation directions only
    assert losses.pose_prior_loss(scaled, T, valid) < 1e-12
    off = pose_vec_to_matrix(vec + torch.tensor([0, 0, 0, 0.0, 0.01, 0], dtype=torch.float64))
    assert losses.pose_prior_loss(off, T, valid) == pytest.approx(0.01, rel=1e-6)
    assert losses.pose_prior_loss(off, T, torch.zeros(2, dtype=torch.bool)) == 0


def test_pose_prior_gradients_match_their_closed_form():
    """The pulls bench/prior_balance.py reports: on the Euler angles the Euler term's gradient is the unit
    vector of their difference (norm 1, whatever the factor); on the translation the direction term's is
    (I - u u^T) / |t| times the unit vector of u - w (u, w: the predicted and weak directions)."""
    g = torch.Generator().manual_seed(3)
    vec = torch.randn(16, 6, generator=g, dtype=torch.float64) * torch.tensor([0.3, 0.1, 1.0, 0.05, 0.05, 0.05])
    vec[:, 2] += 1.0
    weak_vec = vec + torch.randn(16, 6, generator=g, dtype=torch.float64) * 0.05
    weak = pose_vec_to_matrix(weak_vec)
    ones = torch.ones(16, dtype=torch.bool)
    x = vec.clone().requires_grad_()
    (grad_euler,) = torch.autograd.grad(losses.pose_prior_loss(pose_vec_to_matrix(x), weak, ones, 1.0, 0.0) * 16, x)
    d = vec[:, 3:] - weak_vec[:, 3:]
    torch.testing.assert_close(grad_euler[:, 3:], d / d.norm(dim=-1, keepdim=True), atol=1e-6, rtol=0)
    assert grad_euler[:, :3].abs().max() == 0
    x = vec.clone().requires_grad_()
    (grad_dir,) = torch.autograd.grad(losses.pose_prior_loss(pose_vec_to_matrix(x), weak, ones, 0.0, 1.0) * 16, x)
    t = vec[:, :3]
    u = t / t.norm(dim=-1, keepdim=True)
    w = weak_vec[:, :3] / weak_vec[:, :3].norm(dim=-1, keepdim=True)
    e = (u - w) / (u - w).norm(dim=-1, keepdim=True)
    expected = (e - u * (u * e).sum(-1, keepdim=True)) / t.norm(dim=-1, keepdim=True)
    torch.testing.assert_close(grad_dir[:, :3], expected, atol=1e-8, rtol=1e-6)
    assert grad_dir[:, 3:].abs().max() == 0


def test_step_ratio_prior_compares_the_snippets_speed_profile_in_any_unit():
    """step_ratio_loss is zero where the predicted step lengths are the weak ones in another unit (whatever the
    directions), equals |r_pred - r_weak| written out, skips an invalid or standing snippet, and a free pair of
    translations descending it alone reaches the weak poses' ratio."""
    g = torch.Generator().manual_seed(5)
    weak_vec = torch.randn(8, 2, 6, generator=g, dtype=torch.float64) * 0.05
    weak_vec[..., 2] += torch.rand(8, 2, generator=g, dtype=torch.float64) * 1.5 + 0.05
    weak = pose_vec_to_matrix(weak_vec.view(-1, 6)).view(8, 2, 4, 4)
    ones = torch.ones(8, 2, dtype=torch.bool)
    turned = weak.clone()
    turned[..., :3, 3] = 0.07 * torch.flip(weak[..., :3, 3], [-1])  # other directions, the same lengths x 0.07
    assert losses.step_ratio_loss(turned, weak, ones) < 1e-12
    pred_vec = weak_vec.clone()
    pred_vec[..., :3] = torch.randn(8, 2, 3, generator=g, dtype=torch.float64)
    pred = pose_vec_to_matrix(pred_vec.view(-1, 6)).view(8, 2, 4, 4)
    lp, lw = pred_vec[..., :3].norm(dim=-1), weak_vec[..., :3].norm(dim=-1)
    r = ((lp[:, 0] - lp[:, 1]) / lp.sum(-1) - (lw[:, 0] - lw[:, 1]) / lw.sum(-1)).abs()
    torch.testing.assert_close(losses.step_ratio_loss(pred, weak, ones), r.mean(), atol=1e-12, rtol=0)
    skip = ones.clone()
    skip[0, 1] = False  # one weak motion invalid
    standing = weak.clone()
    standing[1, :, :3, 3] *= 0.01 / weak[1, :, :3, 3].norm(dim=-1).sum()  # the car stands: 1 cm in all
    torch.testing.assert_close(losses.step_ratio_loss(pred, standing, skip), r[2:].mean(), atol=1e-12, rtol=0)
    t = torch.tensor([[[0.0, 0.0, 1.0], [0.1, 0.0, 0.5]]], dtype=torch.float64, requires_grad=True)
    target = weak[:1]
    opt = torch.optim.Adam([t], lr=0.02)
    for _ in range(400):
        T = torch.eye(4, dtype=torch.float64).repeat(1, 2, 1, 1)
        T = torch.cat([torch.cat([T[..., :3, :3], t[..., None]], -1), T[..., 3:, :]], -2)
        loss = losses.step_ratio_loss(T, target, ones[:1])
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert loss < 1e-3


def test_direct_weak_pose_skips_invalid_weak_poses(small_cache):
    """A source whose weak pose is a fallback contributes nothing: replacing that pose by garbage leaves the
    loss unchanged, and with no valid weak pose the photometric term is zero."""
    ds = SnippetDataset([small_cache])
    batch = collate([ds[2], ds[3]])
    opts = small_opts(small_cache, "unused", variant="direct_weak_pose")
    torch.manual_seed(0)
    model = DepthPoseModel(opts)
    batch["weak_valid"][:] = True
    batch["weak_valid"][0, 1] = False
    with torch.no_grad():
        base = batch_losses(model, batch, opts)[1]
        garbage = dict(batch, weak_pose=batch["weak_pose"].clone())
        garbage["weak_pose"][0, 1, :3, 3] = torch.tensor([5.0, -3.0, 40.0])
        changed = terms_to_floats(batch_losses(model, garbage, opts)[1])
        for k in ("photometric", "mask_kept", "smoothness", "total"):  # geometric_px is a log of the pose only
            assert changed[k] == float(base[k]), k
        valid_garbage = dict(garbage, weak_valid=torch.ones_like(batch["weak_valid"]))
        assert batch_losses(model, valid_garbage, opts)[1]["photometric"] != base["photometric"]
        none = dict(batch, weak_valid=torch.zeros_like(batch["weak_valid"]))
        assert float(batch_losses(model, none, opts)[1]["photometric"]) == 0.0


def test_direct_weak_pose_starts_at_a_metric_depth(small_cache):
    """Direct-Weak-Pose warps with metric weak poses: its decoder starts near init_depth (10 m) everywhere;
    the pose-network variants warp with a depth whose mean inverse is 1 per image."""
    ds = SnippetDataset([small_cache])
    batch = collate([ds[0], ds[1]])
    opts = small_opts(small_cache, "unused", variant="direct_weak_pose")
    assert opts.init_depth == 10.0 and opts.depth_normalization == "none"
    torch.manual_seed(0)
    with torch.no_grad():
        disp, depth = DepthPoseModel(opts).depth(batch["target"])
    assert 8.0 < depth.median() < 12.5 and depth.min() > 5.0 and depth.max() < 20.0
    po = small_opts(small_cache, "unused", variant="pairwise_matching")
    model = DepthPoseModel(po)
    with torch.no_grad():
        disp, depth = model.depth(batch["target"])
        wd = model.warp_depth(depth)
    torch.testing.assert_close(wd.reciprocal().mean((1, 2, 3)), torch.ones(2), atol=1e-5, rtol=0)


def test_centred_disparity_has_no_free_level(small_cache):
    """With ``centre_disparity`` (mean normalisation) the decoder's logits are centred per image: their level
    gets no gradient from any loss (an offset on the head's bias changes nothing), each image's mean logit is
    the logit of the value asked for, and a head saturated at the sigmoid's bound (the collapse this
    prevents) comes back. Without it (the default) the same head is flat and its bias gets a gradient."""
    ds = SnippetDataset([small_cache])
    x = collate([ds[0], ds[1]])["target"]
    lo, hi = 1 / 100.0, 1 / 0.1
    middle = (np.sqrt(lo * hi) - lo) / (hi - lo)  # the sigmoid value of the inverse depth sqrt(lo hi)
    opts = small_opts(small_cache, "unused", variant="baseline_mask", centre_disparity=middle)
    assert opts.depth_normalization == "mean" and (opts.min_depth, opts.max_depth) == (0.1, 100.0)
    torch.manual_seed(0)
    model = DepthPoseModel(opts)
    weights = torch.rand(2, 1, *x.shape[-2:])
    disp, depth = model.depth(x)
    (disp * weights).sum().backward()
    head = model.decoder.disp[1]
    assert head.bias.grad.abs().item() < 1e-4 * head.weight.grad.abs().max().item()  # float32 rounding
    logits = torch.logit(disp.double())
    torch.testing.assert_close(logits.mean((1, 2, 3)), torch.full((2,), np.log(middle / (1 - middle))).double())
    torch.testing.assert_close(depth.log().mean((1, 2, 3)).exp(), torch.full((2,), 3.16), atol=1.5, rtol=0)
    with torch.no_grad():
        head.bias.add_(15.0)  # every logit far past the sigmoid's bound
        torch.testing.assert_close(model.depth(x)[0], disp.detach(), atol=1e-5, rtol=1e-4)
    free = DepthPoseModel(small_opts(small_cache, "unused", variant="baseline_mask"))
    assert free.opts.centre_disparity == 0 and free.decoder.logit_centre is None
    with torch.no_grad():
        free.decoder.disp[1].bias.add_(15.0)
        flat = free.depth(x)[0]
        free.decoder.disp[1].bias.sub_(15.0)
    assert (flat.amax((1, 2, 3)) - flat.amin((1, 2, 3))).max() < 1e-5 < (disp.amax() - disp.amin()).item()
    (free.depth(x)[0] * weights).sum().backward()
    assert free.decoder.disp[1].bias.grad.abs().item() > 1e-3
    with pytest.raises(ValueError, match="centre_disparity must be 0"):
        small_opts(small_cache, "unused", centre_disparity=1.0)


@pytest.mark.slow
def test_a_flat_disparity_is_reported_once(small_cache, tmp_path):
    """A run whose disparity saturates (here: the head's bias pushed far past the sigmoid's bound before
    training) is warned about once, at the first logged step, and its summary names that step."""
    import train.trainer as trainer_module

    opts = small_opts(small_cache, tmp_path, variant="baseline_mask", max_steps=4)
    real = trainer_module.DepthPoseModel

    class Saturated(real):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            with torch.no_grad():
                self.decoder.disp[1].bias.fill_(40.0)

    messages = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(trainer_module, "DepthPoseModel", Saturated)
        out = train(opts, log=messages.append)
    flat = [m for m in messages if "disparity is flat" in m]
    assert len(flat) == 1 and "at step 1 " in flat[0] and out["flat_disparity_from_step"] == 1, messages
    healthy = train(small_opts(small_cache, tmp_path / "h", variant="baseline_mask", max_steps=2), log=messages.append)
    assert healthy["flat_disparity_from_step"] is None and len([m for m in messages if "is flat" in m]) == 1


def test_weights_saved_without_the_centring_load_with_the_free_level(small_cache, tmp_path):
    """Weights whose options predate ``centre_disparity`` were trained with the free level and load so; a
    run that pinned it loads pinned."""
    from train.trainer import load_model
    from train.weights_io import save_weights_file

    opts = small_opts(small_cache, "unused", variant="baseline_mask", centre_disparity=0.5)
    model = DepthPoseModel(opts)
    saved = {k: v for k, v in opts.to_dict().items() if k != "centre_disparity"}
    obj = dict(encoder=model.encoder.state_dict(), decoder=model.decoder.state_dict(), pose=model.pose.state_dict())
    save_weights_file(dict(obj, options=saved, num_sources=2), tmp_path / "old.pt")
    assert load_model(tmp_path / "old.pt").decoder.logit_centre is None
    save_weights_file(dict(obj, options=opts.to_dict(), num_sources=2), tmp_path / "new.pt")
    assert load_model(tmp_path / "new.pt").decoder.logit_centre == 0.0


def test_snippet_ate_scores_a_reversed_trajectory_badly():
    from train.evaluation.evaluate import snippet_errors

    rng = np.random.default_rng(0)
    gt = np.tile(np.eye(4), (6, 1, 1))
    gt[:, :3, 3] = np.cumsum(np.c_[rng.normal(0, 0.05, 6), rng.normal(0, 0.02, 6), np.ones(6)], 0)
    sn = np.array([[0, 1, 2], [2, 3, 4], [3, 4, 5]])
    rel = np.stack([np.linalg.inv(gt[i[0]]) @ gt[i] for i in sn])
    good = snippet_errors(rel, gt, sn)
    rev = rel.copy()
    rev[:, :, :3, 3] *= -1
    still = rel.copy()
    still[:, :, :3, 3] = 0
    assert good.max() < 1e-12
    bad, none = snippet_errors(rev, gt, sn), snippet_errors(still, gt, sn)
    np.testing.assert_allclose(bad, none)  # no better than predicting no motion at all
    assert bad.min() > 0.3


@pytest.mark.slow
def test_short_training_beats_a_constant_depth(small_cache, tmp_path):
    """Learning, not only a falling loss: after a short training the predicted depth of the sequence is closer
    to the ground truth (Abs Rel after per-image median scaling) than a constant depth, and than the
    initial networks; the outer 4 pixels learn like the interior (the border-validity defect made them 10x worse)."""
    from train.evaluation.evaluate import border_interior_abs_rel, constant_depth_metrics, depth_metrics
    from train.evaluation.infer import predict
    from train.trainer import load_model

    opts = small_opts(
        small_cache, tmp_path, max_steps=60, batch_size=4, learning_rate=3e-4, log_every=10, checkpoint_every=60
    )
    train(opts, log=lambda m: None)
    gt = load_cache_arrays_for_test(small_cache)
    trained = predict(load_model(tmp_path / "weights.pt"), small_cache)["depth"].astype(np.float32)
    torch.manual_seed(opts.seed)
    initial = predict(DepthPoseModel(opts).eval(), small_cache)["depth"].astype(np.float32)
    const = constant_depth_metrics(gt)["abs_rel"]
    got = depth_metrics(trained, gt)["abs_rel"]
    assert got < 0.8 * const and got < 0.8 * depth_metrics(initial, gt)["abs_rel"], (got, const)
    b = border_interior_abs_rel(trained, gt)
    assert b["border_abs_rel"] < 2.0 * b["interior_abs_rel"], b


def load_cache_arrays_for_test(cache):
    import h5py

    with h5py.File(cache, "r") as f:
        return f["gt_depth"][()]


def test_checkpoint_of_other_training_code_is_set_aside(small_cache, tmp_path, monkeypatch):
    """The workflow reruns training when its code changes; the trainer must then not resume the old code's
    checkpoint (it would return the old weights)."""
    import train.trainer as tr

    train(small_opts(small_cache, tmp_path, max_steps=2, checkpoint_every=1), log=lambda m: None)
    monkeypatch.setattr(tr, "code_fingerprint", lambda: "edited")
    said = []
    train(small_opts(small_cache, tmp_path, max_steps=2, checkpoint_every=1), log=said.append)
    assert any("training code" in m and "from scratch" in m for m in said), said
    assert (tmp_path / "checkpoint.pt.stale").exists()
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["code"] == "edited"


def test_a_checkpoint_of_a_cache_rebuilt_with_other_weak_poses_is_set_aside(small_cache, tmp_path):
    """A cache rebuilt with other weak poses keeps its size, settings and code version (the weak-pose stage's
    code is not build_cache's); the trainer must still see other data and not resume the old checkpoint."""
    import shutil

    import h5py

    cache = tmp_path / "cache.h5"
    shutil.copy(small_cache, cache)
    run = tmp_path / "run"
    train(small_opts(cache, run, max_steps=2, checkpoint_every=1), log=lambda m: None)
    size = cache.stat().st_size
    with h5py.File(cache, "r+") as f:
        f["weak_absolute"][3, 0, 3] += 0.01  # one weak position, 1 cm
    assert cache.stat().st_size == size
    said = []
    train(small_opts(cache, run, max_steps=2, checkpoint_every=1), log=said.append)
    assert any("training data" in m and "from scratch" in m for m in said), said
    assert (run / "checkpoint.pt.stale").exists()


def test_paper_setting_parses_to_the_defaults_and_trains_two_steps(small_cache, tmp_path):
    """train/configs/paper_kitti.yaml is the paper's setting (the Options defaults) and runs: two steps of
    ResNet-50 on the CPU (at the small cache's 64 x 208)."""
    paper = REPO / "train" / "configs" / "paper_kitti.yaml"
    opts = parse_options(["--config", str(paper), "--train-caches", str(small_cache)])
    defaults = Options().apply_variant()
    for key in (
        "num_layers",
        "batch_size",
        "learning_rate",
        "lr_schedule",
        "beta1",
        "beta2",
        "max_steps",
        "alpha",
        "mask_percentile",
        "w_smooth",
        "w_geo",
        "w_pose",
        "num_matches",
    ):
        assert getattr(opts, key) == getattr(defaults, key), key
    assert (opts.num_layers, opts.max_steps, opts.batch_size, opts.learning_rate) == (50, 200000, 4, 1e-4)
    opts = parse_options(
        [
            "--config",
            str(paper),
            "--train-caches",
            str(small_cache),
            "--max-steps",
            "2",
            "--batch-size",
            "2",
            "--num-workers",
            "0",
            "--threads",
            "2",
            "--out-dir",
            str(tmp_path),
        ]
    )
    res = train(opts, log=lambda m: None)
    w = torch.load(tmp_path / "weights.pt", weights_only=True)
    assert res["step"] == 2 and w["options"]["num_layers"] == 50 and np.isfinite(res["last"]["total"])


def cli_modules() -> list[tuple[str, str]]:
    """(module, entry function) of every module under train/ that runs as ``python -m``."""
    import re

    out = []
    for p in sorted((REPO / "train").rglob("*.py")):
        m = re.search(r'^if __name__ == "__main__":\n\s+(\w+)\(\)', p.read_text(), re.M)
        if m:
            out.append((".".join(p.relative_to(REPO).with_suffix("").parts), m.group(1)))
    return out


CLI_MODULES = cli_modules()


def test_every_cli_module_is_found():
    names = {m for m, _ in CLI_MODULES}
    assert {"train.trainer", "train.evaluation.infer", "train.evaluation.report"} <= names and len(names) >= 8


@pytest.mark.parametrize("module, entry", CLI_MODULES)
def test_help_of_every_cli_exits_0(module, entry, capsys):
    import importlib

    with pytest.raises(SystemExit) as e:
        getattr(importlib.import_module(module), entry)(["--help"])
    assert e.value.code == 0 and "usage:" in capsys.readouterr().out


@pytest.mark.parametrize(
    "module, argv, flag",
    [
        (
            "train.evaluation.predict_poses",
            ["w.pt", "f", "--out", "t.txt", "--intrinsics", "nan,700,200,60"],
            "--intrinsics",
        ),
        (
            "train.evaluation.predict_poses",
            ["w.pt", "f", "--out", "t.txt", "--intrinsics", "700,700,inf,60"],
            "--intrinsics",
        ),
        ("train.evaluation.predict_poses", ["w.pt", "f", "--out", "t.txt", "--distortion=0.1,inf,0,0"], "--distortion"),
        ("train.evaluation.predict_poses", ["w.pt", "f", "--out", "t.txt", "--fps", "inf"], "--fps"),
        ("train.evaluation.predict_depth", ["w.pt", "f", "--out", "d", "--size", "200xnan"], "--size"),
        ("train.evaluation.evaluate", ["--cache", "c", "--pred", "p", "--out", "o", "--cap", "nan"], "--cap"),
        ("train.evaluation.evaluate_trajectory", ["gt", "pred", "--max-diff", "-inf"], "--max-diff"),
        ("train.trainer", ["--learning-rate", "nan"], "--learning-rate"),
        ("train.trainer", ["--w-geo", "inf"], "--w-geo"),
        ("train.trainer", ["--mask-percentile", "NaN"], "--mask-percentile"),
        ("train.trainer", ["--augment", "maybe"], "--augment"),
    ],
)
def test_clis_refuse_non_finite_numbers_naming_the_flag(tmp_path, capsys, module, argv, flag):
    code, err = call_cli(module, [tmp_path / a if a in ("w.pt", "f", "t.txt", "d", "o") else a for a in argv], capsys)
    assert code == 2 and f"argument {flag}:" in err and "Traceback" not in err, err
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    "text, message",
    [
        ("learning_rate: .nan\n", "learning_rate: nan is not a finite number"),
        ("w_smooth: -.inf\n", "w_smooth: -inf is not a finite number"),
        ("w_geo: lots\n", "w_geo: 'lots' is not a number"),
        ("max_steps: 1.5\n", "max_steps: 1.5 is not an integer"),
        ("flip: 1\n", "flip: 1 is not true or false"),
        ("variant: best\n", "variant: 'best' is not one of ['baseline_nomask',"),
        ("learnig_rate: 0.1\n", "unknown training options ['learnig_rate']"),
        ("[1, 2]\n", "not a mapping of training options"),
        ("a: [\n", "not valid YAML"),
    ],
)
def test_a_bad_setting_file_is_one_line_naming_the_file_and_key(tmp_path, capsys, text, message):
    cfg = tmp_path / "c.yaml"
    cfg.write_text(text)
    code, err = call_cli("train.trainer", ["--config", cfg, "--train-caches", tmp_path / "x.h5"], capsys)
    assert code == 2 and err.count("\n") == 1 and err.startswith(f"error: {cfg}: {message}"), err


def test_setting_values_checked_after_merging_are_one_line(tmp_path, capsys):
    cfg = tmp_path / "c.yaml"
    cfg.write_text("mask_percentile: 2.0\nlearning_rate: 1e-4\n")  # YAML 1.1 reads 1e-4 as a string
    code, err = call_cli("train.trainer", ["--config", cfg, "--train-caches", tmp_path / "x.h5"], capsys)
    assert code == 2 and err == "error: training options: mask_percentile must be in (0, 1]\n", err
    cfg.write_text("learning_rate: 1e-4\ninit_depth: 10\n")
    o = parse_options(["--config", str(cfg)])
    assert o.learning_rate == 1e-4 and isinstance(o.init_depth, float)
    with pytest.raises(ValueError, match="learning_rate must be a finite number"):
        Options.from_dict(dict(Options().to_dict(), learning_rate=float("inf")))
    for name, value in (("ema_decay", 1.0), ("standstill_augment", 1.5), ("stride_augment", -0.1)):
        with pytest.raises(ValueError, match=f"{name} must be"):
            Options.from_dict(dict(Options().to_dict(), **{name: value}))


@pytest.mark.parametrize(
    "module, argv, message",
    [
        ("train.trainer", ["--max-steps", "2"], "error: --train-caches: missing"),
        ("train.trainer", ["--config", "{tmp}/none.yaml"], "error: {tmp}/none.yaml: no such file or folder"),
        (
            "train.evaluation.evaluate",
            ["--cache", "{tmp}/c.h5", "--pred", "{tmp}/p.npz", "--out", "{tmp}/o.json"],
            "{tmp}/c.h5",
        ),
        ("train.evaluation.evaluate_trajectory", ["{tmp}/gt.txt", "{tmp}/est.txt"], "{tmp}/gt.txt"),
        (
            "train.evaluation.infer",
            ["--weights", "{tmp}/w.pt", "--cache", "c", "--out", "o"],
            "{tmp}/w.pt: weights file not found",
        ),
    ],
)
def test_missing_inputs_are_one_line_and_exit_2(tmp_path, capsys, module, argv, message):
    code, err = call_cli(module, [a.format(tmp=tmp_path) for a in argv], capsys)
    assert code == 2 and err.count("\n") == 1 and err.startswith("error: ") and message.format(tmp=tmp_path) in err, err


def test_image_loss_reads_only_target_pixels_with_content(small_cache):
    """``target_valid`` (the mount augmentation's band) masks target pixels out of the image term: all ones is
    the batch without it, all zeros leaves no image term, and a band changes it while the other terms stay."""
    ds = SnippetDataset([small_cache])
    batch = collate([ds[0], ds[1]])
    opts = small_opts(small_cache, "unused", variant="baseline_mask")
    torch.manual_seed(0)
    model = DepthPoseModel(opts)
    ones = torch.ones_like(batch["target"][:, :1])
    with torch.no_grad():
        base = terms_to_floats(batch_losses(model, batch, opts)[1])
        assert terms_to_floats(batch_losses(model, dict(batch, target_valid=ones), opts)[1]) == base
        none = terms_to_floats(batch_losses(model, dict(batch, target_valid=torch.zeros_like(ones)), opts)[1])
        assert none["photometric"] == 0.0 and none["smoothness"] == base["smoothness"]
        band = ones.clone()
        band[..., : band.shape[-1] // 4] = 0
        banded = terms_to_floats(batch_losses(model, dict(batch, target_valid=band), opts)[1])
        assert banded["photometric"] != base["photometric"] and banded["smoothness"] == base["smoothness"]


def test_a_run_starts_from_the_networks_of_init_weights_and_refuses_other_networks(small_cache, tmp_path):
    from train import distributed
    from train.trainer import Trainer

    train(small_opts(small_cache, tmp_path / "a", max_steps=2, variant="prior_weak_pose"), log=lambda m: None)
    start = tmp_path / "a" / "weights.pt"
    saved = torch.load(start, weights_only=True)
    ctx, cpu = distributed.Context(), torch.device("cpu")
    said = []
    opts = small_opts(small_cache, tmp_path / "b", variant="prior_weak_pose", seed=5, init_weights=str(start))
    model = Trainer(opts, tmp_path / "b", cpu, ctx, said.append).model
    for part in ("encoder", "decoder", "pose"):
        ours = getattr(model, part).state_dict()
        assert set(ours) == set(saved[part])
        for k, v in saved[part].items():
            assert torch.equal(ours[k], v), f"{part}.{k}"
    assert any("initialised from" in m and "2 steps" in m for m in said), said
    # the same seed without it: other weights, so the comparison above could fail
    fresh = Trainer(opts.__class__.from_dict({**opts.to_dict(), "init_weights": ""}), tmp_path / "c", cpu, ctx, print)
    fresh_pose = fresh.model.pose.state_dict()
    assert sum(not torch.equal(v, saved["pose"][k]) for k, v in fresh_pose.items() if v.is_floating_point()) > 10
    # a run whose networks differ: no pose network (Direct-Weak-Pose), or ResNet-34
    for kw, words in [
        (dict(variant="direct_weak_pose"), "pose network"),
        (dict(num_layers=34), "ResNet-18 encoder, this run.s is ResNet-34"),
    ]:
        bad = small_opts(small_cache, tmp_path / "d", **{"variant": "prior_weak_pose", **kw}, init_weights=str(start))
        with pytest.raises(DataError, match=words) as err:
            Trainer(bad, tmp_path / "d", cpu, ctx, print)
        assert str(start) in str(err.value) and "init_weights" in str(err.value)


def test_a_checkpoint_started_from_other_init_weights_is_set_aside(small_cache, tmp_path):
    for name, seed in (("a", 1), ("b", 2)):
        train(small_opts(small_cache, tmp_path / name, max_steps=1, seed=seed), log=lambda m: None)
    start = tmp_path / "a" / "weights.pt"
    opts = small_opts(small_cache, tmp_path / "run", max_steps=2, checkpoint_every=1, init_weights=str(start))
    train(opts, log=lambda m: None)
    said = []
    train(opts, log=said.append)
    assert any("resumed" in m for m in said), said
    # the same path holding other weights is another start
    (tmp_path / "b" / "weights.pt").replace(start)
    said = []
    train(opts, log=said.append)
    assert any("training data" in m and "from scratch" in m for m in said), said
