"""The report from tiny hand-made run folders: the reference rows, the grouping over seeds and the claims."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from helpers import REPO

from preprocess.data.kitti import write_poses_file
from preprocess.data.manifest import load_manifest
from preprocess.utils import h5io
from train.evaluation import evaluate, report, report_tables
from train.evaluation.evaluate_trajectory import evaluate as evaluate_traj

N_FRAMES, H, W = 6, 8, 12


def curved_gt(n=N_FRAMES) -> np.ndarray:
    """Camera-to-world poses (n, 4, 4) of a path that turns: forward 1 m per frame, drifting sideways as k^2."""
    poses = np.tile(np.eye(4), (n, 1, 1))
    k = np.arange(n, dtype=float)
    poses[:, 0, 3], poses[:, 2, 3] = 0.1 * k**2, k
    return poses


# the cache keeps every 3-frame window but the one starting at frame 1 (an unverified pair, a static frame)
KEPT_SNIPPETS = np.array([[k, k + 1, k + 2] for k in range(N_FRAMES - 2) if k != 1])


def write_cache(path: Path, gt_poses: np.ndarray) -> None:
    rng = np.random.default_rng(0)
    with h5io.atomic_h5(path, {}, "test", "train_cache") as f:
        f["images"] = rng.integers(0, 255, (N_FRAMES, H, W, 3), dtype=np.uint8)
        f["gt_depth"] = rng.uniform(5.0, 20.0, (N_FRAMES, H, W)).astype(np.float32)
        f["gt_poses"] = gt_poses
        f["snippets"] = KEPT_SNIPPETS


def depth_entry(abs_rel, a1, cap=80.0, **protocol) -> dict:
    return dict(
        images=N_FRAMES,
        cap_m=cap,
        garg_crop=False,
        abs_rel=abs_rel,
        sq_rel=0.5,
        rmse=2.0,
        rmse_log=0.3,
        a1=a1,
        a2=0.9,
        a3=0.95,
        **protocol,
    )


def evaluation(abs_rel, a1, ate, median, pose=True) -> dict:
    """One ``eval/{sequence}.json`` entry (trained or untrained) in the layout train/evaluation/evaluate.py writes."""
    full = {
        # the disparity resize a little worse, so that a table on the wrong protocol shows it
        f"{resize}_resized_cap{cap}": depth_entry(abs_rel + bump, a1, cap, resize=resize, resolution="24x16")
        for resize, bump in (("disparity", 0.005), ("depth", 0.0))
        for cap in (80, 50)
    }
    out = dict(
        depth=depth_entry(abs_rel + 0.01, a1),
        depth_cap50=depth_entry(abs_rel + 0.02, a1, 50.0),
        depth_border=dict(border_px=4, border_abs_rel=abs_rel + 0.1, interior_abs_rel=abs_rel - 0.1),
        constant_depth=depth_entry(0.61, 0.31),
        constant_depth_cap50=depth_entry(0.60, 0.30, 50.0),
        depth_full_resolution=full,
        constant_depth_full_resolution={
            "cap80": depth_entry(0.62, 0.32, resolution="24x16"),
            "cap50": depth_entry(0.63, 0.33, 50.0, resolution="24x16"),
        },
    )
    if pose:
        # every window at ``ate``; the cache's snippets at half of it, so that a table or claim built on the
        # wrong one shows it
        out["snippet_ate_all"] = dict(
            protocol="snippet3", mean=ate, std=0.001, snippets=N_FRAMES - 2, dropped_by_cache=1
        )
        out["snippet_ate"] = dict(protocol="snippet3", mean=ate / 2, std=0.001, snippets=N_FRAMES - 3)
        out["full_trajectory"] = dict(protocol="full", alignment="sim3", median=median, rmse=1.2 * median)
        out["full_trajectory_sources"] = dict(
            rotation=0.25 * median, direction=0.125 * median, length=0.75 * median, length_correlation=median / 4
        )
    return out


def write_run(run_dir: Path, variant: str, seed: int, trained: dict, untrained: dict, pose=True) -> None:
    """weights.pt with the keys ``report_tables.run_info`` reads (empty networks), the test sequence's evaluation and
    predictions."""
    run_dir.mkdir(parents=True)
    torch.save(
        dict(
            encoder={},
            decoder={},
            options=dict(variant=variant, seed=seed, num_layers=18, max_steps=5),
            pose={} if pose else None,
            steps=5,
            device_name="cpu",
        ),
        run_dir / "weights.pt",
    )
    (run_dir / "eval").mkdir()
    (run_dir / "eval" / "03.json").write_text(json.dumps(dict(trained=trained, untrained=untrained)))
    (run_dir / "predictions").mkdir()
    windows = np.array([[k, k + 1, k + 2] for k in range(N_FRAMES - 2)])
    pred = dict(depth=np.ones((N_FRAMES, H, W), np.float16), snippets=KEPT_SNIPPETS)
    if pose:
        step = np.eye(4)  # target-to-source: the source one frame back, one metre behind, turned by 0.05 rad
        step[:3, :3] = cv2.Rodrigues(np.array([0.0, 0.05, 0.0]))[0]
        step[2, 3] = -1.0
        pred["poses"] = np.stack([np.stack([step, np.linalg.inv(step)])] * len(KEPT_SNIPPETS))
        pred["windows"] = windows
        pred["window_poses"] = np.stack([np.stack([step, np.linalg.inv(step)])] * len(windows))
    np.savez(run_dir / "predictions" / "03.npz", **pred)


def build_report(tmp_path, numbers, seeds=(0, 1, 2), ablation=True, blocks=None, choices=()) -> tuple[str, np.ndarray]:
    """numbers: variant -> per-seed lists of (abs_rel, a1, snippet ATE, full median). Returns the report text
    and the ground-truth poses of the test sequence."""
    res = tmp_path / "results"
    gt = curved_gt()
    write_cache(res / "synthetic" / "03" / "train_cache.h5", gt)
    write_poses_file(res / "synthetic" / "03" / "weak_poses.txt", gt)
    (res / "synthetic" / "03" / "weak_poses_eval.json").write_text(json.dumps(dict(source="stereo")))
    runs = []
    for variant, rows in numbers.items():
        for k, (seed, (abs_rel, a1, ate, median)) in enumerate(zip(seeds, rows)):
            name = variant if k == 0 and seed == 0 else f"{variant}@seed={seed}"
            write_run(
                res / "train" / "synthetic" / name,
                variant.split("@")[0],
                seed,
                evaluation(abs_rel, a1, ate, median),
                evaluation(0.9 + 0.01 * seed, 0.1, 0.5, 3.0),
            )
            runs.append(res / "train" / "synthetic" / name)
    text = report.build(
        res / "ablation" / "report.md",
        runs,
        [res / "synthetic" / "03" / "train_cache.h5"],
        [res / "synthetic" / "03" / "weak_poses.txt"],
        {},
        default_run="baseline_mask",
        ablation=ablation,
        blocks=blocks,
        choices=choices,
    )
    return text, gt


MASK_HELPS = {
    "baseline_nomask": [(0.50, 0.60, 0.030, 2.0), (0.52, 0.62, 0.032, 2.1), (0.54, 0.64, 0.034, 2.2)],
    "baseline_mask": [(0.40, 0.70, 0.020, 1.0), (0.43, 0.71, 0.021, 1.1), (0.46, 0.72, 0.022, 1.2)],
}


def row_of(text: str, start: str) -> list[str]:
    """Cells of the first table row whose first cell is ``start``."""
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if line.startswith("|") and cells[0] == start:
            return cells
    raise AssertionError(f"no row {start!r}")


def rows_of(text: str, start: str) -> list[list[str]]:
    return [
        [c.strip() for c in line.strip().strip("|").split("|")]
        for line in text.splitlines()
        if line.startswith(f"| {start} |")
    ]


def test_seed_groups_mean_std_and_per_seed_rows(tmp_path):
    text, _ = build_report(tmp_path, MASK_HELPS)
    section = text.split("## Ablation over seeds")[1].split("## Claims")[0]
    grouped, per_seed = section.split("Per seed:")
    mask = row_of(grouped, "baseline_mask")
    assert mask[1:4] == ["synthetic", "3", "0, 1, 2"]
    assert mask[4:] == ["0.430 ± 0.030", "0.710 ± 0.010", "0.0210 ± 0.0010", "1.100 ± 0.100"]
    assert row_of(grouped, "baseline_nomask")[4] == "0.520 ± 0.020"
    initial = row_of(grouped, f"baseline_mask {report_tables.INITIAL}")
    assert initial[2] == "3" and initial[4] == f"0.910 ± {np.std([0.90, 0.91, 0.92], ddof=1):.3f}"
    assert row_of(grouped, report_tables.CONSTANT_DEPTH)[4:] == ["0.620", "0.320", "-", "-"]
    assert row_of(per_seed, "baseline_mask@seed=2")[1:] == [
        "synthetic",
        "2",
        "5",
        "cpu",
        "0.460",
        "0.720",
        "0.0220",
        "1.200",
    ]
    assert row_of(per_seed, "baseline_mask")[2] == "0"


def welch_reference(a, b):
    """scipy's Welch interval of mean(a) - mean(b) (exact, non-integer degrees of freedom)."""
    stats = pytest.importorskip("scipy.stats")
    ci = stats.ttest_ind(a, b, equal_var=False).confidence_interval(0.95)
    return ci.low, ci.high


def test_claim_holds_with_its_95_percent_interval(tmp_path):
    text, _ = build_report(tmp_path, MASK_HELPS)
    claims = text.split("## Claims")[1]
    abs_rel, ate = rows_of(claims, "runs")[:2]
    assert abs_rel[1:6] == ["(a) the mask helps", "synthetic", "baseline_mask vs baseline_nomask", "Abs Rel", "-0.090"]
    low, high = (float(x) for x in abs_rel[6].strip("[]").split(","))
    ref_low, ref_high = welch_reference([0.40, 0.43, 0.46], [0.50, 0.52, 0.54])
    # the table's degrees of freedom rounded down: a little wider than scipy's, never narrower
    assert low <= ref_low + 5e-4 and high >= ref_high - 5e-4 and (high - low) < 1.25 * (ref_high - ref_low)
    assert high < 0 and abs_rel[7:] == ["3 vs 3", "holds"]
    assert ate[4:6] == ["snippet ATE (m)", "-0.0110"] and ate[-1] == "holds"
    assert "- runs, (a) the mask helps (synthetic): **holds** (Abs Rel: holds, -0.090 [" in claims
    assert (
        "- runs, (b) Pairwise-Matching beats the baseline (synthetic): **not measured** (Abs Rel: not measured; "
        "snippet ATE (m): not measured)."
    ) in claims
    direct = [r for r in rows_of(claims, "runs") if r[1].startswith("(c) Pairwise-Matching beats Direct")]
    assert [r[4] for r in direct] == ["Abs Rel"]  # compared on depth only


def test_claim_does_not_hold_when_one_metric_is_worse(tmp_path):
    numbers = dict(MASK_HELPS, baseline_mask=[(a, d, ate + 0.02, m) for a, d, ate, m in MASK_HELPS["baseline_mask"]])
    text, _ = build_report(tmp_path, numbers)
    claims = text.split("## Claims")[1]
    abs_rel, ate = rows_of(claims, "runs")[:2]
    assert abs_rel[-1] == "holds" and ate[5] == "+0.0090" and ate[-1] == "does not hold"
    assert "- runs, (a) the mask helps (synthetic): **does not hold** (Abs Rel: holds, -0.090" in claims
    assert "snippet ATE (m): does not hold, +0.0090 [" in claims


def test_claim_is_inconclusive_when_its_interval_contains_zero(tmp_path):
    overlap = [(0.47, 0.7, 0.029, 1.0), (0.55, 0.7, 0.035, 1.0), (0.51, 0.7, 0.031, 1.0)]
    text, _ = build_report(tmp_path, dict(MASK_HELPS, baseline_mask=overlap))
    abs_rel, ate = rows_of(text.split("## Claims")[1], "runs")[:2]
    low, high = (float(x) for x in abs_rel[6].strip("[]").split(","))
    assert low < 0 < high and abs_rel[-1] == "inconclusive" and ate[-1] == "inconclusive"
    assert "(a) the mask helps (synthetic): **inconclusive**" in text


def test_one_seed_is_inconclusive(tmp_path):
    text, _ = build_report(tmp_path, {v: rows[:1] for v, rows in MASK_HELPS.items()}, seeds=(0,))
    assert row_of(text.split("## Ablation over seeds")[1], "baseline_mask")[4] == "0.400 (n=1, no std)"
    abs_rel, _ = rows_of(text.split("## Claims")[1], "runs")[:2]
    assert abs_rel[5:] == ["-0.100", "no interval (one seed)", "1 vs 1", "inconclusive"]


def test_blocks_compare_the_runs_they_name(tmp_path):
    """An ablation block maps each variant to its run (a chosen weight, the paper's settings): the claims
    compare those groups, and a block whose runs are missing says not measured."""
    numbers = {
        "baseline_nomask": MASK_HELPS["baseline_nomask"],
        "baseline_mask@mask_percentile=0.95": MASK_HELPS["baseline_mask"],
    }
    blocks = [
        dict(
            name="chosen",
            groups={"baseline_nomask": "baseline_nomask", "baseline_mask": "baseline_mask@mask_percentile=0.95"},
        ),
        dict(
            name="paper",
            groups={"baseline_nomask": "baseline_nomask@w_rot=1.0", "baseline_mask": "baseline_mask@w_rot=1.0"},
        ),
    ]
    text, _ = build_report(tmp_path, numbers, blocks=blocks)
    claims = text.split("## Claims")[1]
    chosen = rows_of(claims, "chosen")[0]
    assert chosen[3] == "baseline_mask@mask_percentile=0.95 vs baseline_nomask" and chosen[-1] == "holds"
    assert all(r[-1] == "not measured" for r in rows_of(claims, "paper"))


def test_selection_table_lists_every_trial_and_the_choice(tmp_path):
    from train.evaluation.choose_setting import choose

    def val(ate):
        return {"04": dict(trained=evaluation(0.3, 0.6, ate, 1.0))}

    choice = choose(
        "pairwise_matching",
        "snippet_ate",
        {"pairwise_matching@w_geo=0.001": val(0.03), "pairwise_matching@w_geo=0.01": val(0.02)},
    )
    assert choice["chosen"] == "pairwise_matching@w_geo=0.01" and choice["better"] == "lower"
    assert [c["value"] for c in choice["candidates"]] == pytest.approx([0.03, 0.02])  # every window's ATE
    text, _ = build_report(tmp_path, MASK_HELPS, choices=[choice])
    section = text.split("## Settings chosen on validation")[1].split("## Claims")[0]
    rows = rows_of(section, "pairwise_matching")
    assert [r[1] for r in rows] == ["pairwise_matching@w_geo=0.001", "pairwise_matching@w_geo=0.01"]
    assert [r[-1] for r in rows] == ["", "**yes**"] and rows[0][2] == "04"
    tie = choose("pairwise_matching", "a1", {"first": val(0.03), "second": val(0.02)})
    assert tie["chosen"] == "first" and tie["better"] == "higher"  # equal δ<1.25: the first listed


def test_reference_rows_of_depth_and_pose_tables(tmp_path):
    text, gt = build_report(tmp_path, MASK_HELPS, ablation=False)
    assert "## Ablation over seeds" not in text and "## Claims" not in text
    table1 = text.split("## Table I")[1].split("## Table II")[0]
    const = row_of(table1, report_tables.CONSTANT_DEPTH)
    assert const[3] == "median scaling, cap 80 m, full resolution 24x16, 6 images"
    assert const[4:6] == ["-", "-"] and const[6] == "0.620" and const[10] == "0.320"
    initial = row_of(table1, f"baseline_mask@seed=1 {report_tables.INITIAL}")
    assert initial[4:7] == ["0", "-", "0.910"]
    assert row_of(table1, "baseline_mask@seed=1")[6] == "0.430"  # Table I's protocol: the depth resized
    assert "depth resized" in row_of(table1, "baseline_mask@seed=1")[3]
    table2 = text.split("## Table II")[1].split("## Table III")[0]
    consts = rows_of(table2, report_tables.CONSTANT_DEPTH)  # training resolution cap 80, cap 50, then full resolution
    assert [r[6] for r in consts] == ["0.610", "0.600", "0.620", "0.630", "0.620", "0.630"]
    assert [r[3].split(", ")[3] for r in rows_of(table2, "baseline_mask")[2:6]] == [
        "depth resized",
        "depth resized",
        "disparity resized",
        "disparity resized",
    ]
    assert "training resolution" in consts[0][3] and "cap 50 m" in consts[1][3]
    assert (
        row_of(table2, f"baseline_mask {report_tables.INITIAL}")[6] == "0.910"
    )  # the default run's, training resolution
    assert row_of(table2, "baseline_mask")[1:3] == ["synthetic", "test (03)"]
    border = row_of(text.split("Border and interior")[1], "baseline_mask@seed=2")
    assert border[2:] == ["4", "0.560", "0.360"]

    pose = text.split("## Table III")[1]
    zero = "0.0000 ± 0.0000"
    assert row_of(pose, "ground-truth poses")[1:] == [
        "synthetic",
        "03",
        "-",
        "-",
        zero,
        f"{zero} (1)",
        "0.000",
        "0.000",
        zero,
        "-",
    ]
    assert row_of(pose, "weak poses (stereo)")[4:] == [
        "CPU (geometry)",
        zero,
        f"{zero} (1)",
        "0.000",
        "0.000",
        zero,
        "-",
    ]

    def ate(est, windows):
        """Snippet ATE written out: positions in each window's first camera, one clamped scale per window."""
        errs = []
        for w in windows:
            p = (np.linalg.inv(est[w[0]]) @ est[w])[:, :3, 3]
            g = (np.linalg.inv(gt[w[0]]) @ gt[w])[:, :3, 3]
            scale = max((g * p).sum(), 0.0) / max((p * p).sum(), 1e-12)
            errs.append(np.sqrt(((scale * p - g) ** 2).sum()) / len(w))
        return f"{np.mean(errs):.4f} ± {np.std(errs):.4f}"

    every = np.array([[k, k + 1, k + 2] for k in range(N_FRAMES - 2)])
    line, full = evaluate.straight_line(gt), evaluate.straight_line_full(gt)
    assert full["median"] > 0.01  # the ground truth turns, the line does not
    sn5 = evaluate_traj(gt, line, protocol="snippet5")
    assert row_of(pose, "straight line at constant speed")[5:] == [
        ate(line, every),
        f"{ate(line, KEPT_SNIPPETS)} (1)",
        f"{full['median']:.3f}",
        f"{full['rmse']:.3f}",
        f"{sn5['mean']:.4f} ± {sn5['std']:.4f}",
        "-",
    ]
    # mean odometry: every step the mean of the ground truth's steps, each in its own first camera; no rotation
    steps = [(np.linalg.inv(gt[k]) @ gt[k + 1])[:3, 3] for k in range(N_FRAMES - 1)]
    odo = np.repeat(gt[:1], N_FRAMES, axis=0)
    for k in range(1, N_FRAMES):
        odo[k, :3, 3] = odo[k - 1, :3, 3] + gt[0, :3, :3] @ np.mean(steps, axis=0)
    odometry = row_of(pose, "mean odometry (every step the mean step vector, no rotation)")
    assert odometry[5:8] == [ate(odo, every), f"{ate(odo, KEPT_SNIPPETS)} (1)", f"{full['median']:.3f}"]
    still = np.tile(np.eye(4), (N_FRAMES, 1, 1))  # zero motion: the error of each window is its own extent / 3
    centre = np.linalg.norm(gt[:, :3, 3] - gt[:, :3, 3].mean(0), axis=1)
    assert row_of(pose, "zero motion")[5:8] == [
        ate(still, every),
        f"{ate(still, KEPT_SNIPPETS)} (1)",
        f"{np.median(centre):.3f}",
    ]
    assert row_of(pose, f"baseline_mask {report_tables.INITIAL}")[3:] == [
        "0",
        "-",
        "0.5000 ± 0.0010",
        "0.2500 ± 0.0010 (1)",
        "3.000",
        "3.600",
        "-",
        "-",
    ]
    assert (tmp_path / "results" / "ablation" / "report_trajectories.png").stat().st_size > 1000
    assert not list((tmp_path / "results").rglob("*.tmp*"))


def test_straight_line_moves_along_the_mean_direction_at_the_mean_speed():
    gt = curved_gt()
    steps = np.diff(gt[:, :3, 3], axis=0)
    line = evaluate.straight_line(gt)
    moved = np.diff(line[:, :3, 3], axis=0)
    np.testing.assert_allclose(np.linalg.norm(moved, axis=1), np.linalg.norm(steps, axis=1).mean())
    direction = steps.sum(0) / np.linalg.norm(steps.sum(0))  # the net displacement's direction
    np.testing.assert_allclose(
        moved / np.linalg.norm(moved, axis=1, keepdims=True), np.tile(direction, (5, 1)), atol=1e-12
    )
    np.testing.assert_array_equal(line[:, :3, :3], np.tile(gt[0, :3, :3], (N_FRAMES, 1, 1)))  # never turns


def test_straight_line_full_error_is_the_best_sim3_alignment():
    """The closed-form line fit equals Umeyama's Sim(3) alignment of a line bent just enough to be defined."""
    gt = curved_gt(12)
    bent = evaluate.straight_line(gt)
    bent[:, 1, 3] += 1e-6 * np.arange(12) ** 2
    umeyama = evaluate_traj(gt, bent, align="sim3", protocol="full")
    line = evaluate.straight_line_full(gt)
    assert line["median"] == pytest.approx(umeyama["median"], abs=1e-5)
    assert line["rmse"] == pytest.approx(umeyama["rmse"], abs=1e-5)


def test_constant_depth_of_two_depths_per_image():
    """Half the pixels at 10 m, half at 20 m: the median-scaled constant is 15 m, Abs Rel (5/10 + 5/20) / 2."""
    gt = np.concatenate([np.full((3, 4, 8), 10.0), np.full((3, 4, 8), 20.0)], axis=1)

    class Seq:
        image_size = (8, 8)

        def __len__(self):
            return 3

        def depth(self, k):
            return gt[k]

    out = evaluate.full_resolution_constant_depth(Seq(), garg_crop=False)
    assert set(out) == {"cap80", "cap50"} and out["cap80"]["resolution"] == "8x8"
    assert out["cap80"]["abs_rel"] == pytest.approx(0.375) and out["cap50"]["a1"] == 0.0
    arrays = dict(gt_depth=gt.astype(np.float32))
    ev = evaluate.evaluate_predictions(dict(depth=np.ones_like(gt)), arrays)
    assert report_tables.constant_key("depth") in ev and report_tables.constant_key("depth_cap50") in ev
    assert ev["constant_depth"]["abs_rel"] == pytest.approx(0.375)
    assert report_tables.constant_key(report_tables.TABLE1_KEY) == ("constant_depth_full_resolution", "cap80")


def test_mono_manifest_renders_the_same_synthetic_frames():
    """The mono-weak-pose manifest names the default dataset's folder and generator settings: the workflow reuses
    the rendered frames instead of rendering (or overwriting) them with other settings."""
    default = load_manifest(REPO / "data_manifest.yaml")["datasets"]["synthetic"]
    mono = load_manifest(REPO / "workflow" / "manifests" / "synthetic_mono.yaml")["datasets"]["synthetic_mono"]
    assert mono["root"] == default["root"] and mono["synthetic"] == default["synthetic"]
    assert mono["sequences"] == default["sequences"] and mono["splits"] == default["splits"]
    assert mono["weak_pose_source"] == "mono" and "stereo_camera" not in mono


@pytest.mark.parametrize("name, added_drives", [("synthetic_8_drives", 4), ("synthetic_16_drives", 12)])
def test_more_drives_manifests_add_training_drives_to_the_default_frames(name, added_drives):
    """The eight- and sixteen-drive manifests render into the default's folder with its generator settings (00-07
    reused, never re-rendered with others), add only training drives, and keep the default's validation and test
    drives."""
    default = load_manifest(REPO / "data_manifest.yaml")["datasets"]["synthetic"]
    more = load_manifest(REPO / "workflow" / "manifests" / f"{name}.yaml")["datasets"][name]
    assert more["root"] == default["root"] and more["synthetic"] == default["synthetic"]
    assert more["cache"] == default["cache"] and more["stereo_camera"] == default["stereo_camera"]
    added = [s for s in more["sequences"] if s not in default["sequences"]]
    assert more["sequences"][: len(default["sequences"])] == default["sequences"] and len(added) == added_drives
    assert more["splits"]["train"] == default["splits"]["train"] + added
    assert {k: more["splits"][k] for k in ("val", "test")} == {k: default["splits"][k] for k in ("val", "test")}


def test_constant_forward_motion_is_exact_on_a_straight_drive_and_not_on_a_turn():
    from train.evaluation.evaluate_trajectory import evaluate as evaluate_traj

    n = 12
    straight = evaluate.constant_forward_motion(n)
    straight[:, 2, 3] *= 0.9  # any speed: each window fits its own scale
    assert evaluate_traj(straight, evaluate.constant_forward_motion(n), protocol="snippet3")["mean"] < 1e-12
    turn = np.tile(np.eye(4), (n, 1, 1))
    yaw = np.deg2rad(3.0) * np.arange(n)
    turn[:, 0, 0], turn[:, 0, 2], turn[:, 2, 0], turn[:, 2, 2] = np.cos(yaw), np.sin(yaw), -np.sin(yaw), np.cos(yaw)
    turn[:, :3, 3] = np.cumsum(turn[:, :3, 2], axis=0)  # one metre per frame along the turning optical axis
    assert evaluate_traj(turn, evaluate.constant_forward_motion(n), protocol="snippet3")["mean"] > 1e-3


def test_a_test_split_without_ground_truth_depth_or_poses_says_so_in_one_line(tmp_path):
    res = tmp_path / "results"
    write_cache(res / "cam" / "03" / "train_cache.h5", curved_gt())
    run = res / "train" / "cam" / "pairwise_matching"
    write_run(run, "pairwise_matching", 0, {}, {})  # evaluate.py writes no depth / pose entries without ground truth
    text = report.build(res / "report.md", [run], [res / "cam" / "03" / "train_cache.h5"], [], {})
    assert "No ground-truth depth in the test split of cam: depth is not evaluated." in text
    assert "No ground-truth poses in the test split of cam: poses are not evaluated." in text
    assert "| run | dataset |" not in text and "| trajectory |" not in text  # no empty tables


def test_choose_setting_cli_writes_the_choice_and_refuses_what_it_cannot_score(tmp_path, monkeypatch, capsys):
    from train.evaluation import choose_setting

    monkeypatch.chdir(tmp_path)
    files = {}
    for run, ate in (("baseline_mask@mask_percentile=0.95", 0.04), ("baseline_mask@mask_percentile=0.99", 0.03)):
        f = tmp_path / "results" / run / "04.json"
        f.parent.mkdir(parents=True)
        f.write_text(json.dumps(dict(trained=evaluation(0.3, 0.6, ate, 1.0))))
        files[run] = f
    out = tmp_path / "results" / "choices" / "baseline_mask.json"
    args = ["--variant", "baseline_mask", "--out", str(out)]
    for run, f in files.items():
        args += ["--candidate", run, str(f)]
    choose_setting.main(args)
    choice = report.read_choice(out)
    assert choice["chosen"] == "baseline_mask@mask_percentile=0.99" and choice["metric"] == "snippet_ate"
    assert "<- chosen" in capsys.readouterr().out
    # a validation sequence without poses cannot score the snippet ATE: one line naming the file, exit 2
    no_pose = tmp_path / "results" / "no_pose" / "04.json"
    no_pose.parent.mkdir(parents=True)
    no_pose.write_text(json.dumps(dict(trained=evaluation(0.3, 0.6, 0.02, 1.0, pose=False))))
    with pytest.raises(SystemExit) as e:
        choose_setting.main(["--variant", "baseline_mask", "--out", str(out), "--candidate", "x", str(no_pose)])
    assert e.value.code == 2 and "snippet ATE (m) is not measured" in capsys.readouterr().err
    assert report.read_choice(out)["chosen"] == "baseline_mask@mask_percentile=0.99"  # the earlier choice intact
    with pytest.raises(SystemExit) as e:
        choose_setting.main(
            ["--variant", "baseline_mask", "--out", str(tmp_path / "elsewhere.json"), "--candidate", "x", str(no_pose)]
        )
    assert e.value.code == 2
    with pytest.raises(SystemExit):
        choose_setting.main(["--variant", "baseline_mask", "--out", str(out), "--candidate", "x"])  # no files
    bad = tmp_path / "results" / "bad.json"
    bad.write_text(json.dumps(dict(candidates=[], chosen="y")))
    with pytest.raises(report.DataError, match="not a choice file"):
        report.read_choice(bad)


def test_full_trajectory_sources_table_of_each_trained_run(tmp_path):
    """The report says where each trained run's full-trajectory error comes from, beside the straight line's
    median on the same sequence; the initial networks are not in it."""
    text, gt = build_report(tmp_path, MASK_HELPS, ablation=False)
    part = text.split("Where the full trajectory's error comes from")[1].split("![")[0]
    line = f"{evaluate.straight_line_full(gt)['median']:.3f}"
    assert row_of(part, "baseline_mask@seed=1")[1:] == [
        "synthetic",
        "03",
        "1.100",
        "0.275",
        "0.138",
        "0.825",
        "0.28",
        line,
    ]
    assert row_of(part, "baseline_nomask")[3:] == ["2.000", "0.500", "0.250", "1.500", "0.50", line]
    assert len(rows_of(part, "baseline_mask")) == 1 and not rows_of(part, f"baseline_mask {report_tables.INITIAL}")
