"""The learning signals carry what they claim: the epipolar loss alone pins the relative pose of real (rendered,
SIFT + RANSAC verified) matches, the warp and the epipolar distance have exact float64 gradients, the smoothness
term ignores the depth scale, and the weak-pose prior moves the pose network (and only it changes the result)."""

import math

import numpy as np
import pytest
import torch
from helpers import small_opts, synthetic_pipeline

from train import losses
from train.data import SnippetDataset
from train.geometry import epipolar_distance, fundamental_from_pose, inverse_warp, pose_vec_to_matrix
from train.trainer import collate, load_model, train


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """An embedded sequence of 6 frames (4 snippets of 3), rendered at 416 x 128 and cached at 64 x 208."""
    root, _ = synthetic_pipeline(
        tmp_path_factory.mktemp("signals"),
        dict(seed=6, width=416, height=128, num_frames=6, moving_objects=False),
        cache_conf=dict(height=64, width=208),
    )
    return root / "train_cache.h5"


@pytest.fixture
def restore_threads():
    """The trainer sets torch's thread count (a process-wide setting): put it back afterwards."""
    n = torch.get_num_threads()
    yield
    torch.set_num_threads(n)


def rotation_error_deg(R: torch.Tensor, R_ref: torch.Tensor) -> float:
    c = ((R.transpose(-1, -2) @ R_ref).diagonal().sum().item() - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def direction_error_deg(t: torch.Tensor, t_ref: torch.Tensor) -> float:
    c = float(t @ t_ref / (t.norm() * t_ref.norm()))
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def test_geometric_loss_alone_recovers_the_relative_pose(cache):
    """A free 6-DoF pose (the project's (t, Euler) vector) optimised with L-BFGS in float64 on the geometric loss
    of one pair's verified matches, and nothing else, lands on the ground-truth motion: rotation within 0.1 deg,
    translation direction within 1 deg (the loss does not see the length of t). It starts 2.3 deg and 10 deg off.
    Measured: 0.06 deg and 0.58 deg (a detached loss stays at the start, a negated one runs to 90 deg, and the
    released code's F = K^-T R [t]x K^-1 ends 0.17 deg / 4.2 deg off)."""
    ds = SnippetDataset([cache], num_matches=2000)  # more slots than inliers: every verified match, each once
    item = ds[3]
    s = 0  # the source before the target: the camera drove forward, so t_z > 0
    matches = item["matches"][None, s].double()
    valid = item["match_valid"][None, s]
    K = item["K"][None].double()
    gt = item["gt_pose"][s].double()
    assert valid.sum() > 200 and gt[2, 3] > 0.5
    assert rotation_error_deg(torch.eye(3, dtype=torch.float64), gt[:3, :3]) > 1.0  # a rotation to find

    vec = torch.tensor([0.15, -0.1, 1.0, 0.03, -0.04, 0.02], dtype=torch.float64, requires_grad=True)
    start = pose_vec_to_matrix(vec.detach())
    assert rotation_error_deg(start[:3, :3], gt[:3, :3]) > 2.0
    assert direction_error_deg(start[:3, 3], gt[:3, 3]) > 8.0
    opt = torch.optim.LBFGS(
        [vec], lr=1.0, max_iter=100, tolerance_grad=1e-12, tolerance_change=1e-14, line_search_fn="strong_wolfe"
    )

    def closure():
        opt.zero_grad()
        loss = losses.geometric_loss(pose_vec_to_matrix(vec)[None], K, matches, valid)
        loss.backward()
        return loss

    for _ in range(3):
        opt.step(closure)
    T = pose_vec_to_matrix(vec.detach())
    rot, direction = rotation_error_deg(T[:3, :3], gt[:3, :3]), direction_error_deg(T[:3, 3], gt[:3, 3])
    assert rot < 0.1 and direction < 1.0, (rot, direction)
    # the optimum is no worse than the ground truth on these (noisy) matches: the optimiser did converge
    with torch.no_grad():
        at_gt = losses.geometric_loss(gt[None], K, matches, valid)
        assert losses.geometric_loss(T[None], K, matches, valid) <= at_gt + 1e-9
        assert at_gt < 0.1  # pixels: the verified matches sit on the true epipolar lines


def small_warp_problem():
    g = torch.Generator().manual_seed(0)
    H, W = 6, 8
    source = torch.rand(1, 3, H, W, generator=g, dtype=torch.float64)
    depth = 2.0 + 8.0 * torch.rand(1, 1, H, W, generator=g, dtype=torch.float64)
    vec = torch.cat([0.1 * torch.randn(3, generator=g), 0.02 * torch.randn(3, generator=g)]).double()
    K = torch.tensor([[6.0, 0.0, 3.5], [0.0, 6.0, 2.5], [0.0, 0.0, 1.0]], dtype=torch.float64)
    return source, depth, vec, K


def test_inverse_warp_gradients_are_exact_in_float64():
    """gradcheck of the warp in image, depth, pose vector (through ``pose_vec_to_matrix``) and K."""
    source, depth, vec, K = small_warp_problem()

    def warp(src, dep, v, k):
        return inverse_warp(src, dep, pose_vec_to_matrix(v)[None], k[None])[0]

    warped, valid = inverse_warp(source, depth, pose_vec_to_matrix(vec)[None], K[None])
    assert warped.dtype == torch.float64 and valid.mean() > 0.5  # most samples interpolate inside the source
    assert (warped - source).abs().max() > 0.05  # the pose moves the image (not the identity warp)
    inputs = tuple(x.clone().requires_grad_() for x in (source, depth, vec, K))
    assert torch.autograd.gradcheck(warp, inputs, eps=1e-6, atol=1e-7, rtol=1e-5)


def test_epipolar_distance_gradients_are_exact_in_float64():
    """gradcheck of the epipolar distance in the pose vector, K and both points, and of the masked geometric loss
    in the pose vector."""
    g = torch.Generator().manual_seed(1)
    p = torch.rand(1, 12, 2, generator=g, dtype=torch.float64) * torch.tensor([208.0, 64.0], dtype=torch.float64)
    q = p + 3.0 * torch.randn(1, 12, 2, generator=g, dtype=torch.float64)  # off the lines: |d| is smooth there
    vec = torch.tensor([0.05, -0.02, 0.9, 0.01, 0.03, -0.02], dtype=torch.float64)
    K = torch.tensor([[120.0, 0.0, 103.5], [0.0, 120.0, 31.1], [0.0, 0.0, 1.0]], dtype=torch.float64)

    def dist(v, k, a, b):
        return epipolar_distance(fundamental_from_pose(pose_vec_to_matrix(v)[None], k[None]), a, b)

    d = dist(vec, K, p, q)
    assert d.dtype == torch.float64 and d.min() > 1e-3
    inputs = tuple(x.clone().requires_grad_() for x in (vec, K, p, q))
    assert torch.autograd.gradcheck(dist, inputs, eps=1e-6, atol=1e-7, rtol=1e-5)

    valid = torch.ones(1, 12, dtype=torch.bool)
    valid[0, 8:] = False
    m = torch.cat([p, q], -1)

    def geo(v):
        return losses.geometric_loss(pose_vec_to_matrix(v)[None], K[None], m, valid)

    assert torch.autograd.gradcheck(geo, (vec.clone().requires_grad_(),), eps=1e-6, atol=1e-7, rtol=1e-5)


def test_smoothness_is_invariant_to_the_scale_of_the_disparity():
    """Mean-normalised disparity: scaling the disparity (per image, as a depth network's scale drifts) leaves
    the edge-aware smoothness unchanged; another disparity shape changes it."""
    g = torch.Generator().manual_seed(2)
    image = torch.rand(2, 3, 16, 24, generator=g)
    disp = 0.1 + torch.nn.functional.interpolate(torch.rand(2, 1, 4, 6, generator=g), size=(16, 24), mode="bilinear")
    base = losses.smoothness_loss(disp, image)
    assert base > 1e-3
    torch.testing.assert_close(losses.smoothness_loss(7.3 * disp, image), base, rtol=1e-5, atol=0)
    per_image = torch.tensor([7.3, 0.02]).view(2, 1, 1, 1)
    torch.testing.assert_close(losses.smoothness_loss(per_image * disp, image), base, rtol=1e-5, atol=0)
    other = disp.clone()
    other[..., 8:, :] += 0.5  # a step in the disparity
    assert abs(float(losses.smoothness_loss(other, image)) - float(base)) > 0.02 * float(base)
    assert abs(float(losses.smoothness_loss(disp**2, image)) - float(base)) > 0.02 * float(base)


def trained_poses(cache, out, batch, **kw):
    """Target-to-source poses of ``batch`` by the pose network of a 2-step Prior-Weak-Pose training, and their
    pose-prior loss against the batch's weak poses."""
    opts = small_opts(
        cache,
        out,
        variant="prior_weak_pose",
        batch_size=1,
        max_steps=2,
        threads=1,  # one thread: the shared CPU runs it several times faster than two, and bit-reproducibly
        log_every=2,
        checkpoint_every=2,
        **kw,
    )
    train(opts, log=lambda m: None)
    model = load_model(out / "weights.pt")
    with torch.no_grad():
        T = model.poses(batch["target"], batch["sources"])
    prior = sum(
        losses.pose_prior_loss(T[:, s], batch["weak_pose"][:, s], batch["weak_valid"][:, s]) for s in range(T.shape[1])
    )
    return T, float(prior)


def test_weak_pose_prior_reaches_the_pose_network(cache, tmp_path, restore_threads):
    """Two training steps with the variant's w_p = 0.1 against w_p = 0: the pose networks differ afterwards, and the
    one trained with the prior predicts poses nearer the weak poses; two runs with the same settings agree bit for
    bit, so the difference is the prior's. Measured: prior loss 1.11 with w_p = 0.1, 2.56 with w_p = 0."""
    ds = SnippetDataset([cache])
    batch = collate([ds[k] for k in range(len(ds))])
    assert batch["weak_valid"].all()
    assert small_opts(cache, tmp_path, variant="prior_weak_pose").w_pose == 0.1
    with_prior, prior_a = trained_poses(cache, tmp_path / "a", batch)
    again, prior_b = trained_poses(cache, tmp_path / "b", batch)
    without, prior_0 = trained_poses(cache, tmp_path / "none", batch, w_pose=0.0)
    assert torch.equal(with_prior, again) and prior_a == prior_b  # determinism control
    assert (with_prior - without).abs().max() > 1e-3
    assert prior_a < 0.8 * prior_0, (prior_a, prior_0)
    np.testing.assert_array_equal(with_prior.isfinite().numpy(), True)
