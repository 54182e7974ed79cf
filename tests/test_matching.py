"""Descriptor matching against OpenCV's brute-force matcher, and the feature stage on real images."""

import cv2
import numpy as np
import pytest
from helpers import KITTI_SAMPLE, needs_kitti_sample

from preprocess.geometry.matching import match_descriptors
from preprocess.stages.features import extract, make_sift


def sift_descriptors(seed, n=1500):
    """SIFT-like uint8 descriptors: a shared set seen twice with noise plus unrelated ones."""
    rng = np.random.default_rng(seed)
    base = rng.gamma(0.6, 30, (n, 128))
    a = base + rng.normal(0, 4, base.shape)
    b = np.r_[base[: n // 2] + rng.normal(0, 4, (n // 2, 128)), rng.gamma(0.6, 30, (n - n // 2, 128))]
    b = b[rng.permutation(n)]
    return np.clip(a, 0, 255).astype(np.uint8), np.clip(b, 0, 255).astype(np.uint8)


def opencv_reference(da, db, ratio, mutual):
    bf = cv2.BFMatcher(cv2.NORM_L2)
    knn = bf.knnMatch(da.astype(np.float32), db.astype(np.float32), k=2)
    fwd = {m[0].queryIdx: m[0].trainIdx for m in knn if m[0].distance < ratio * m[1].distance}
    if mutual:
        back = {m.queryIdx: m.trainIdx for m in bf.match(db.astype(np.float32), da.astype(np.float32))}
        fwd = {a: b for a, b in fwd.items() if back.get(b) == a}
    return set(fwd.items())


@pytest.mark.parametrize("mutual", [True, False])
@pytest.mark.parametrize("block_rows", [64, 4096])
def test_matches_equal_opencv_bruteforce(mutual, block_rows):
    da, db = sift_descriptors(1)
    ours, ratios = match_descriptors(da, db, ratio=0.8, mutual=mutual, block_rows=block_rows)
    ref = opencv_reference(da, db, 0.8, mutual)
    got = set(map(tuple, ours.tolist()))
    assert len(ref) > 500
    assert len(got ^ ref) <= 0.001 * len(ref)  # float32 ties at the ratio boundary only
    assert np.all(ratios < 0.8)


def test_empty_and_tiny_inputs():
    d = np.zeros((0, 128), np.uint8)
    m, r = match_descriptors(d, np.ones((5, 128), np.uint8))
    assert m.shape == (0, 2)
    m, r = match_descriptors(np.ones((5, 128), np.uint8), np.ones((1, 128), np.uint8))
    assert m.shape == (0, 2)


@needs_kitti_sample
def test_sift_on_real_frame():
    img = cv2.imread(str(KITTI_SAMPLE / "sequences" / "07" / "image_0" / "000010.png"), cv2.IMREAD_GRAYSCALE)
    f = extract(make_sift({}), img)
    assert f["descriptors"].dtype == np.uint8 and f["descriptors"].shape[1] == 128
    assert 2000 < len(f["keypoints"]) <= 8000
    assert f["keypoints"][:, 0].max() < img.shape[1] and f["keypoints"][:, 1].max() < img.shape[0]
    g = extract(make_sift({}), img)
    np.testing.assert_array_equal(f["keypoints"], g["keypoints"])  # deterministic


def assert_same_matching(da, db, **kw):
    ref_m, ref_r = match_descriptors(da, db, precision="fp32", **kw)
    got_m, got_r = match_descriptors(da, db, precision="int8", **kw)
    np.testing.assert_array_equal(got_m, ref_m)
    np.testing.assert_array_equal(got_r, ref_r)
    return len(ref_m)


@pytest.mark.parametrize("mutual", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_int8_matching_is_identical_to_fp32(seed, mutual):
    """The int8 product: the same index pairs and ratios, bit for bit, on SIFT-like descriptors, on
    near-duplicates (many candidates a squared distance of a few apart), and on descriptors at the uint8
    range's extremes (where the offset terms are largest)."""
    da, db = sift_descriptors(seed)
    assert assert_same_matching(da, db, mutual=mutual, block_rows=256) > 500
    rng = np.random.default_rng(seed)
    near = np.clip(da[:300, None, :].astype(int) + rng.integers(-1, 2, (300, 8, 128)), 0, 255).reshape(-1, 128)
    assert_same_matching(da[:400], near.astype(np.uint8), mutual=mutual, block_rows=64)
    wide = rng.integers(0, 256, (700, 128)).astype(np.uint8)
    assert_same_matching(wide, np.r_[wide[:300], rng.integers(0, 256, (400, 128)).astype(np.uint8)], mutual=mutual)


@pytest.mark.parametrize("mutual", [True, False])
def test_int8_matching_exact_on_bright_near_copies(mutual):
    """Bright descriptors (|a . b| ~ 5e6, the int32 sums' largest) with 20 copies each at squared distances
    1..20 apart: only exact integer distances order the copies right."""
    rng = np.random.default_rng(5)
    a = rng.integers(150, 256, (60, 128))
    copies = []
    for row in a:
        for d in rng.permutation(20) + 1:
            c = row.copy()
            idx = rng.choice(128, d, replace=False)
            c[idx] += np.where(c[idx] < 255, 1, -1)  # d coordinates off by one: squared distance d
            copies.append(c)
    b = np.array(copies)[rng.permutation(len(copies))].astype(np.uint8)
    assert assert_same_matching(a.astype(np.uint8), b, mutual=mutual, ratio=0.99) > 10
    assert assert_same_matching(b, a.astype(np.uint8), mutual=mutual, ratio=0.99) > 10  # the columns' turn


def test_int8_matching_refuses_non_integer_descriptors():
    with pytest.raises(ValueError, match="integer descriptors"):
        match_descriptors(np.full((10, 128), 0.5, np.float32), np.ones((10, 128), np.float32), precision="int8")
    with pytest.raises(ValueError, match="precision must be one of"):
        match_descriptors(np.ones((10, 128), np.uint8), np.ones((10, 128), np.uint8), precision="fp16")


@needs_kitti_sample
def test_int8_matching_identical_on_real_frames():
    sift = make_sift({})
    frames = [
        cv2.imread(str(KITTI_SAMPLE / "sequences" / "07" / "image_0" / f"{t:06d}.png"), cv2.IMREAD_GRAYSCALE)
        for t in (10, 11, 13)
    ]
    feats = [extract(sift, im)["descriptors"] for im in frames]
    assert min(assert_same_matching(feats[0], f) for f in feats[1:]) > 500


def test_int8_matching_identical_on_embedded_frames(tmp_path):
    from preprocess.data import synthetic

    synthetic.generate_sequence(tmp_path, "00", dict(seed=2, width=832, height=256, num_frames=3))
    sift = make_sift({})
    feats = [
        extract(sift, cv2.imread(str(p), cv2.IMREAD_GRAYSCALE))["descriptors"]
        for p in sorted((tmp_path / "sequences" / "00" / "image_2").glob("*.png"))
    ]
    assert min(assert_same_matching(feats[0], f) for f in feats[1:]) > 200


def test_auto_precision_is_int8_only_where_the_cpu_has_int8_units(monkeypatch):
    from preprocess.geometry import matching
    from preprocess.utils import hardware

    monkeypatch.setattr(hardware, "cpu_has_int8", lambda: True)
    assert matching.resolve_matching_precision("auto") == "int8"
    monkeypatch.setattr(hardware, "cpu_has_int8", lambda: False)
    assert matching.resolve_matching_precision("auto") == "fp32"
    assert matching.resolve_matching_precision("int8") == "int8"  # asked for: a slower product, same matches
    da, db = sift_descriptors(0)
    m_auto, r_auto = match_descriptors(da, db)  # the default conf is auto
    m32, r32 = match_descriptors(da, db, precision="fp32")
    np.testing.assert_array_equal(m_auto, m32)
    np.testing.assert_array_equal(r_auto, r32)


def test_matrix_units_count_only_under_the_onednn_isa_cap(monkeypatch):
    import torch

    from preprocess.utils import hardware
    from train.trainer import resolve_precision

    monkeypatch.setattr(hardware, "cpu_flags", lambda: frozenset({"avx2", "avx512_vnni", "avx512_bf16"}))
    expected = {  # cap: (bf16 units usable, int8 units usable)
        None: (True, True),
        "ALL": (True, True),
        "AVX2": (False, False),
        "avx2_vnni": (False, False),  # the CPU has no VEX avx_vnni
        "AVX512_CORE": (False, False),
        "AVX512_CORE_VNNI": (False, True),
        "AVX512_CORE_BF16": (True, True),
        "AVX512_CORE_AMX": (True, True),
    }
    for cap, (bf16, int8) in expected.items():
        monkeypatch.delenv("DNNL_MAX_CPU_ISA", raising=False)
        if cap is None:
            monkeypatch.delenv("ONEDNN_MAX_CPU_ISA", raising=False)
        else:
            monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", cap)
        assert (hardware.cpu_has_bf16(), hardware.cpu_has_int8()) == (bf16, int8), cap
        assert resolve_precision("auto", torch.device("cpu")) == ("bf16" if bf16 else "fp32"), cap
    monkeypatch.delenv("ONEDNN_MAX_CPU_ISA")
    monkeypatch.setenv("DNNL_MAX_CPU_ISA", "AVX2")  # the older name
    assert not hardware.cpu_has_bf16()


def test_isa_cap_agrees_with_the_isa_onednn_reports():
    """The cap as oneDNN itself applies it on this machine: its verbose log names the ISA it dispatches to."""
    import os
    import subprocess
    import sys

    probe = (
        "import torch; torch.set_num_threads(1); torch.nn.Conv2d(16, 32, 3, padding=1)(torch.randn(4, 16, 64, 208));"
        "from preprocess.utils.hardware import cpu_has_bf16, cpu_has_int8; print('UNITS', cpu_has_bf16(), cpu_has_int8())"
    )
    for cap in ("", "AVX2", "AVX512_CORE_VNNI", "AVX512_CORE_BF16"):
        env = dict(os.environ, ONEDNN_MAX_CPU_ISA=cap, ONEDNN_VERBOSE="1")
        env.pop("DNNL_MAX_CPU_ISA", None)
        out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, check=True).stdout
        isa = next(line for line in out.splitlines() if ",isa:" in line).split(",isa:")[1]
        units = next(line for line in out.splitlines() if line.startswith("UNITS")).split()[1:]
        assert units[0] == str("bfloat16" in isa or "AMX" in isa), (cap, isa, units)
        assert units[1] == str("DL Boost" in isa or "AMX" in isa), (cap, isa, units)
