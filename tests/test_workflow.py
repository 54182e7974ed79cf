"""End to end: the Snakemake workflow on a tiny synthetic manifest, and what a settings or code change reruns."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest
import yaml
from helpers import REPO, needs_kitti_sample

from preprocess.utils import h5io

# the variant `all` trains (workflow/config.yaml); the tests read its run folder
RUN = yaml.safe_load((REPO / "workflow" / "config.yaml").read_text())["train"]["default_variant"]

pytestmark = pytest.mark.slow


def snakemake(cwd, *args):
    r = subprocess.run([sys.executable, "-m", "snakemake", *args], cwd=cwd, capture_output=True, text=True)
    return r.returncode, r.stdout + r.stderr


def planned(out):
    """Job counts of a dry run's job-stats table."""
    jobs, on = {}, False
    for line in out.splitlines():
        if line.startswith("job "):
            on = True
            continue
        if on:
            parts = line.split()
            if len(parts) == 2 and parts[1].isdigit():
                jobs[parts[0]] = int(parts[1])
            elif line.startswith("total"):
                break
    return jobs


@pytest.fixture(scope="module")
def workdir(tmp_path_factory):
    wd = tmp_path_factory.mktemp("wf")
    for name in ("Snakefile", "workflow", "preprocess", "train"):
        src = REPO / name
        (shutil.copytree if src.is_dir() else shutil.copy)(src, wd / name)
    manifest = {
        "datasets": {
            "tiny": {
                "format": "synthetic",
                "root": "resources/tiny",
                "sequences": ["00", "01"],
                "camera": "image_2",
                "stereo_camera": "image_3",
                # a validation sequence for the ablation's choices (the train sequence: the plumbing's test)
                "splits": {"train": ["00"], "val": ["00"], "test": ["01"]},
                "synthetic": {"seed": 1, "width": 416, "height": 128, "num_frames": 6},
            }
        }
    }
    (wd / "manifest.yaml").write_text(yaml.safe_dump(manifest))
    (wd / "tiny_train.yaml").write_text(
        "num_layers: 18\nbatch_size: 2\nmax_steps: 3\ncheckpoint_every: 1\nval_every: 0\nlog_every: 1\nthreads: 2\n"
    )
    (wd / "tiny.yaml").write_text("cache: {height: 64, width: 208}\ntrain: {setting: tiny_train.yaml}\n")
    code, out = snakemake(wd, "--cores", "2", "all", *TINY)
    assert code == 0, out[-3000:]
    return wd


TINY = ("--config", "manifest=manifest.yaml", "--configfile", "tiny.yaml")


def test_all_produces_caches(workdir):
    for seq in ("00", "01"):
        d = workdir / "results" / "tiny" / seq
        with h5io.open_cache(d / "features.h5", "features") as f:
            assert h5io.frame_ids(f) == [f"{t:06d}" for t in range(6)]
            kp = h5io.read_frame_features(f, "000003")
            assert kp["descriptors"].dtype == np.uint8 and len(kp["keypoints"]) > 200
            assert kp["image_size"] == (416, 128)
        with h5io.open_cache(d / "matches.h5", "matches") as f:
            assert [f"{a}/{b}" for a, b in h5io.pair_keys(f)] == [
                h5io.pair_key(f"{t:06d}", f"{t + 1:06d}") for t in range(5)
            ]
            p = h5io.read_pair(f, "000002", "000003")
            assert p["verified"] and p["inliers"].sum() > 100 and p["F"].shape == (3, 3)
            assert h5io.settings_of(f)["ransac"]["threshold"] == 1.0
        rows = (d / "matches_summary.tsv").read_text().splitlines()
        assert rows[0].startswith("pair\tputative\tinliers") and len(rows) == 6
        assert (d / "matches_summary.png").stat().st_size > 10000
    assert (workdir / "resources" / "tiny" / "preview.png").is_file()
    assert not list((workdir / "results").rglob("*.tmp*"))
    for seq in ("00", "01"):
        d = workdir / "results" / "tiny" / seq
        assert len((d / "weak_poses.txt").read_text().splitlines()) == 6
        assert json.loads((d / "weak_poses_eval.json").read_text())["source"] == "stereo"
        with h5io.open_cache(d / "train_cache.h5", "train_cache") as f:
            assert f["images"].shape == (6, 64, 208, 3)
    run = workdir / "results" / "train" / "tiny" / RUN
    assert (run / "weights.pt").is_file() and (run / "eval" / "01.json").is_file()
    report = (workdir / "results" / "report.md").read_text()
    assert "Table I" in report and "Table III" in report and RUN in report


def test_nothing_to_do_when_unchanged(workdir):
    code, out = snakemake(workdir, "-n", "all", *TINY)
    assert code == 0 and "Nothing to be done" in out, out[-2000:]


def test_matching_setting_change_reruns_matching_only(workdir, tmp_path):
    over = tmp_path / "over.yaml"
    over.write_text("ransac:\n  threshold: 1.5\nmatching:\n  ratio: 0.75\n")
    code, out = snakemake(workdir, "-n", "all", *TINY, str(over))
    jobs = planned(out)
    assert code == 0 and jobs.get("match_pairs") == 2 and "extract_features" not in jobs, out[-2000:]


def test_training_options_of_the_config_rerun_training_only(workdir, tmp_path):
    """``train.options`` (what workflow/ablation_cpu.yaml uses for its 1000 steps) reaches the trainer as flags,
    a run's own @key=value wins over it, and an unknown name is refused before any job runs."""
    over = tmp_path / "over.yaml"
    over.write_text("train:\n  options: {max_steps: 2, flip: true}\n")
    code, out = snakemake(workdir, "-n", "-p", "all", *TINY, str(over))
    jobs = planned(out)
    assert code == 0 and jobs.get("train") == 1 and "build_cache" not in jobs, out[-2000:]
    assert "--max-steps 2 --flip true" in out, out[-2000:]
    code, out = snakemake(workdir, "-n", "-p", f"results/train/tiny/{RUN}@max_steps=4/weights.pt", *TINY, str(over))
    assert code == 0 and "--max-steps 4 --flip true" in out and "--max-steps 2" not in out, out[-2000:]
    over.write_text("train:\n  options: {max_step: 2}\n")
    code, out = snakemake(workdir, "-n", "all", *TINY, str(over))
    assert code != 0 and "unknown training options ['max_step']" in out, out[-2000:]


def test_a_run_started_from_init_weights_depends_on_them(workdir, tmp_path):
    """``train.options.init_weights`` (workflow/kitti07_held_out.yaml's start from an embedded run) is an input of
    the training job: missing and made by no run of the manifest, the config is refused naming the file; missing
    and the weights of a run of the manifest, that run is trained first; replaced, the run is trained again."""
    start = workdir / "pretrained" / "weights.pt"
    over = tmp_path / "over.yaml"
    over.write_text(f"train:\n  options: {{init_weights: {start.relative_to(workdir)}}}\n")
    target = f"results/train/tiny/{RUN}@seed=3/weights.pt"
    code, out = snakemake(workdir, "-n", target, *TINY, str(over))
    assert code != 0 and "init_weights: pretrained/weights.pt not found, and no dataset of" in out, out[-2000:]
    made_here = tmp_path / "made_here.yaml"
    made_here.write_text(f"train:\n  options: {{init_weights: results/train/tiny/{RUN}@seed=4/weights.pt}}\n")
    code, out = snakemake(workdir, "-n", "-p", target, *TINY, str(made_here))
    # the start's own run from scratch, then the target's from it
    assert code == 0 and planned(out).get("train") == 2 and out.count("--init-weights") == 1, out[-3000:]
    start.parent.mkdir()
    shutil.copy(workdir / "results" / "train" / "tiny" / RUN / "weights.pt", start)
    code, out = snakemake(workdir, "--cores", "2", target, *TINY, str(over))
    assert code == 0, out[-3000:]
    log = (workdir / "logs" / "train" / "tiny" / f"{RUN}@seed=3.log").read_text()
    assert "networks initialised from pretrained/weights.pt" in log, log[-2000:]
    code, out = snakemake(workdir, "-n", target, *TINY, str(over))
    assert code == 0 and "Nothing to be done" in out, out[-2000:]
    shutil.copy(workdir / "results" / "train" / "tiny" / f"{RUN}@seed=3" / "weights.pt", start)
    code, out = snakemake(workdir, "-n", target, *TINY, str(over))
    assert code == 0 and planned(out).get("train") == 1, out[-2000:]


@pytest.mark.parametrize(
    "edited, expected",
    [
        # a reader: every job that loads the sequence reruns, and everything downstream
        ("preprocess/data/kitti.py", {"extract_features": 4, "validate_sequence": 2, "match_pairs": 2}),
        ("preprocess/geometry/ransac.py", {"match_pairs": 2, "weak_poses": 2}),
        ("train/evaluation/report.py", {"report": 1, "all": 1}),
    ],
)
def test_code_versions_follow_the_imports(workdir, edited, expected):
    """The rules' code versions come from the import graph: editing a module reruns the stages importing it."""
    src = workdir / edited
    original = src.read_text()
    try:
        src.write_text(original + "\n# edited\n")
        code, out = snakemake(workdir, "-n", "all", *TINY)
    finally:
        src.write_text(original)
    jobs = planned(out)
    assert code == 0, out[-2000:]
    assert all(jobs.get(k) == v for k, v in expected.items()), jobs
    if edited.startswith("train/evaluation/report"):
        assert {k for k, v in jobs.items() if v and k != "total"} == set(expected), jobs  # nothing but the report
    if "ransac" in edited:
        assert "extract_features" not in jobs, jobs


def test_feature_setting_change_reruns_features_and_matching(workdir, tmp_path):
    over = tmp_path / "over.yaml"
    over.write_text("features:\n  contrast_threshold: 0.02\n")
    code, out = snakemake(workdir, "-n", "all", *TINY, str(over))
    jobs = planned(out)
    # both cameras of both sequences (one rule extracts the monocular and the stereo partner's features)
    assert jobs.get("extract_features") == 4 and jobs.get("match_pairs") == 2 and "generate_synthetic" not in jobs


def test_missing_image_fails_with_the_frame_named(workdir, tmp_path):
    """A real-layout dataset with an unreadable frame: the job fails and its log names the file."""
    from helpers import make_odometry

    root = make_odometry(tmp_path / "odom", n=4)
    (root / "sequences" / "00" / "image_0" / "000002.png").write_bytes(b"not a png")
    man = tmp_path / "bad.yaml"
    man.write_text(
        yaml.safe_dump(
            {
                "datasets": {
                    "bad": {
                        "format": "kitti_odometry",
                        "root": str(root),
                        "sequences": ["00"],
                        "camera": "image_0",
                        "splits": {"train": ["00"]},
                    }
                }
            }
        )
    )
    code, out = snakemake(workdir, "--cores", "1", "all", "--config", f"manifest={man}", "--configfile", "tiny.yaml")
    assert code != 0
    assert "000002.png: image file is corrupt" in out
    assert not (workdir / "results" / "bad" / "00" / "sequence.json").exists()


@needs_kitti_sample
def test_workflow_on_real_kitti_sample(workdir, tmp_path):
    """Integration check on real images: 40 frames of the KITTI sample through validation, SIFT and matching."""
    from helpers import KITTI_SAMPLE

    man = tmp_path / "kitti.yaml"
    man.write_text(
        yaml.safe_dump(
            {
                "datasets": {
                    "kitti07": {
                        "format": "kitti_odometry",
                        "root": str(KITTI_SAMPLE),
                        "sequences": ["07"],
                        "camera": "image_0",
                        "frames": [40, 80],
                        "splits": {"test": ["07"]},
                    }
                }
            }
        )
    )
    code, out = snakemake(workdir, "--cores", "2", "all", "--config", f"manifest={man}", "--configfile", "tiny.yaml")
    assert code == 0, out[-3000:]
    d = workdir / "results" / "kitti07" / "07"
    ev = json.loads((d / "weak_poses_eval.json").read_text())
    assert ev["source"] == "mono" and ev["ate_sim3"]["rmse"] < 1.0  # 40 frames, about 25 m
    with h5io.open_cache(d / "matches.h5", "matches") as f:
        keys = h5io.pair_keys(f)
        assert len(keys) == 39 and keys[0] == ("000040", "000041")
        inl = [h5io.read_pair(f, a, b)["inliers"].sum() for a, b in keys]
        assert all(h5io.read_pair(f, a, b)["verified"] for a, b in keys) and np.median(inl) > 500


def h5_digest(path):
    """Hash of every dataset's bytes in an HDF5 file (attributes such as timestamps aside)."""
    import hashlib

    import h5py

    h = hashlib.sha256()
    with h5py.File(path, "r") as f:

        def visit(name, obj):
            if isinstance(obj, h5py.Dataset):
                h.update(name.encode())
                h.update(np.ascontiguousarray(obj[()]).tobytes())

        f.visititems(visit)
    return h.hexdigest()


def test_cluster_generic_executor_gives_the_same_results(workdir, tmp_path_factory):
    """The same workflow through snakemake-executor-plugin-cluster-generic, jobs as separate processes."""
    pytest.importorskip("snakemake_executor_plugin_cluster_generic")
    wd2 = tmp_path_factory.mktemp("wf_cluster")
    copy_workdir(workdir, wd2)
    code, out = snakemake(wd2, "--workflow-profile", "workflow/profiles/cluster-generic", "all", *TINY)
    assert code == 0, out[-3000:]
    assert_same_results(workdir, wd2, exact=True)


def assert_same_results(ref, other, exact=False):
    """Every HDF5 dataset of every sequence and the trained encoder weights are those of the reference run
    (the weights bit for bit with ``exact``; a resumed run is allowed float round-off)."""
    import torch

    for seq in ("00", "01"):
        for f in ("features.h5", "matches.h5", "weak_poses.h5", "train_cache.h5"):
            assert h5_digest(other / "results/tiny" / seq / f) == h5_digest(ref / "results/tiny" / seq / f), (seq, f)
    a = torch.load(ref / f"results/train/tiny/{RUN}/weights.pt", weights_only=True)
    b = torch.load(other / f"results/train/tiny/{RUN}/weights.pt", weights_only=True)
    for k in a["encoder"]:
        if exact:
            assert torch.equal(a["encoder"][k], b["encoder"][k]), k
        else:
            torch.testing.assert_close(a["encoder"][k], b["encoder"][k], rtol=1e-5, atol=1e-6)


def copy_workdir(src, dst):
    for name in ("Snakefile", "workflow", "preprocess", "train", "manifest.yaml", "tiny_train.yaml", "tiny.yaml"):
        s = src / name
        (shutil.copytree if s.is_dir() else shutil.copy)(s, dst / name)


def wait_for(path, proc, timeout=300):
    import time

    t0 = time.time()
    while not path.exists():
        assert proc.poll() is None, "the run ended before the stage to interrupt"
        assert time.time() - t0 < timeout, f"{path} did not appear"
        time.sleep(0.2)


@pytest.mark.parametrize(
    "sig, stage_file",
    [
        ("SIGINT", "results/tiny/00/features.h5"),  # during matching / stereo SIFT of the first sequence
        ("SIGKILL", f"results/train/tiny/{RUN}/checkpoint.pt"),  # during training
    ],
)
def test_interrupted_run_completes_to_identical_results(workdir, tmp_path_factory, sig, stage_file):
    """Kill the whole run (process group) mid-stage, rerun `all`: every output equals the uninterrupted run's.
    A second run started while the first holds the folder is refused by Snakemake's lock and changes nothing."""
    import os
    import signal

    wd = tmp_path_factory.mktemp(f"wf_{sig}")
    copy_workdir(workdir, wd)
    proc = subprocess.Popen(
        [sys.executable, "-m", "snakemake", "--cores", "2", "all", *TINY],
        cwd=wd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        wait_for(wd / stage_file, proc)
        if sig == "SIGINT":
            code, out = snakemake(wd, "--cores", "1", "all", *TINY)  # concurrent run, same folder
            # refused: by the lock, or (when it first sees the running job's outputs) as incomplete files
            assert code != 0 and ("cannot be locked" in out or "IncompleteFilesException" in out), out[-1500:]
        os.killpg(proc.pid, getattr(signal, sig))
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert not any(p.suffix == ".h5" and not h5_complete(p) for p in (wd / "results").rglob("*.h5"))
    snakemake(wd, "--unlock", *TINY)
    code, out = snakemake(wd, "--cores", "2", "all", "--rerun-incomplete", *TINY)
    assert code == 0, out[-3000:]
    assert_same_results(workdir, wd)


def h5_complete(path):
    """A finished cache: opens and carries complete=True (what every reader checks)."""
    try:
        with h5io.open_cache(path, __import__("h5py").File(path, "r").attrs["kind"]):
            return True
    except Exception:
        return False


def test_eigen_split_target_on_a_raw_fixture(workdir, tmp_path_factory):
    """A KITTI raw manifest with split_files: the test drive is held out of training, the static frame's snippets
    are not cached, and `all` predicts and evaluates the split's images (the report's Eigen-split table)."""
    from helpers import RAW_TEST_DRIVE, RAW_TRAIN_DRIVE, make_raw_from_synthetic, raw_entry

    wd = tmp_path_factory.mktemp("eigen")
    copy_workdir(workdir, wd)
    train_drive, test_drive = RAW_TRAIN_DRIVE, RAW_TEST_DRIVE
    make_raw_from_synthetic(wd / "raw", {train_drive: 3, test_drive: 4}, dict(width=416, height=128, num_frames=6))
    (wd / "eigen.txt").write_text("".join(f"2011_09_26/{test_drive}/image_02/data/{k:010d}.png\n" for k in (1, 3, 4)))
    (wd / "static.txt").write_text(f"2011_09_26 {train_drive} 0000000005\n")
    entry = raw_entry(split_files={"test": "eigen.txt", "static": "static.txt"})
    (wd / "raw.yaml").write_text(yaml.safe_dump({"datasets": {"raw": entry}}))
    args = ("--config", "manifest=raw.yaml", "--configfile", "tiny.yaml")
    code, out = snakemake(wd, "--cores", "2", "all", *args)
    assert code == 0, out[-3000:]
    opts = yaml.safe_load((wd / f"results/train/raw/{RUN}/options.yaml").read_text())
    assert opts["train_caches"] == [f"results/raw/{train_drive}/train_cache.h5"]
    with h5io.open_cache(wd / f"results/raw/{train_drive}/train_cache.h5", "train_cache") as f:
        assert f["snippets"].shape[0] == 3  # of 4: the window around frame 5 holds the static frame
    ev = json.loads((wd / f"results/train/raw/{RUN}/split_eval/eigen.json").read_text())
    assert ev["images"] == 3 and ev["trained"]["disparity_resized_cap80"]["images"] == 3
    report = (wd / "results/report.md").read_text()
    assert "## Depth on the test split files (KITTI Eigen split)" in report and "| eigen (3) |" in report
    # editing the static list rebuilds that cache (the list is an input of the cache stage)
    (wd / "static.txt").write_text(f"2011_09_26 {train_drive} 0000000004\n")
    code, out = snakemake(wd, "-n", "all", *args)
    assert code == 0 and planned(out).get("build_cache") == 2, out[-2000:]


# a space, quotes, a command substitution and non-ASCII letters: each must reach the stages as one argument
ODD = "dir ü 'q' \"d\" $(touch INJECTED)"


def test_odd_characters_in_every_path_reach_no_shell(workdir, tmp_path_factory):
    """The clone's folder, the manifest's folder and file name, and the dataset root all hold a space, quotes,
    ``$(...)`` and non-ASCII letters: the stages run to the training cache, and no command ran."""
    from preprocess.data.synthetic import generate_sequence

    base = tmp_path_factory.mktemp("odd")
    wd = base / f"clone {ODD}"
    wd.mkdir()
    copy_workdir(workdir, wd)
    root = base / f"data {ODD}" / "odom"
    generate_sequence(root, "00", dict(seed=3, width=416, height=128, num_frames=4))
    man = wd / f"manifests {ODD}" / f"m {ODD}.yaml"
    man.parent.mkdir()
    entry = dict(format="kitti_odometry", root=str(root), sequences=["00"], camera="image_2", stereo_camera="image_3")
    man.write_text(yaml.safe_dump({"datasets": {"odd": dict(entry, splits={"train": ["00"]})}}, allow_unicode=True))
    targets = [f"results/odd/00/{f}" for f in ("train_cache.h5", "matches_summary.tsv", "weak_poses.txt")]
    code, out = snakemake(wd, "--cores", "2", *targets, "--configfile", "tiny.yaml", "--config", f"manifest={man}")
    assert code == 0, out[-3000:]
    assert not list(base.rglob("INJECTED")) and not list(REPO.glob("INJECTED"))
    with h5io.open_cache(wd / "results" / "odd" / "00" / "train_cache.h5", "train_cache") as f:
        assert f["images"].shape == (4, 64, 208, 3)
    assert len((wd / "results" / "odd" / "00" / "weak_poses.txt").read_text().splitlines()) == 4
    config = ("--configfile", "tiny.yaml", "--config", f"manifest={man}")
    code, out = snakemake(wd, "-n", *targets, *config)
    assert code == 0 and "Nothing to be done" in out, out[-2000:]
    # a frame edited in place (the images are read where they are, not workflow inputs): every stage reruns
    frame = root / "sequences" / "00" / "image_2" / "000002.png"
    frame.write_bytes(frame.read_bytes())
    code, out = snakemake(wd, "-n", *targets, *config)
    jobs = planned(out)
    assert code == 0 and jobs.get("validate_sequence") == 1 and jobs.get("match_pairs") == 1, out[-2000:]
    assert jobs.get("build_cache") == 1, out[-2000:]


def test_a_rendered_root_outside_the_workflow_folders_is_refused(workdir, tmp_path):
    """The workflow renders a synthetic root itself: one outside results/, resources/ ... is refused before any
    job runs, naming the manifest and the key."""
    man = tmp_path / "m.yaml"
    entry = yaml.safe_load((workdir / "manifest.yaml").read_text())["datasets"]["tiny"]
    man.write_text(yaml.safe_dump({"datasets": {"tiny": dict(entry, root=str(tmp_path / "elsewhere"))}}))
    code, out = snakemake(workdir, "-n", "all", "--configfile", "tiny.yaml", "--config", f"manifest={man}")
    assert code != 0 and "datasets.tiny.root" in out and "must lie" in out, out[-2000:]
    assert not (tmp_path / "elsewhere").exists()


ABLATION_CONFIG = """
train:
  variants: [baseline_mask, pairwise_matching]
ablation:
  options: {max_steps: 2}
  selection_metric: snippet_ate
  sweeps:
    baseline_mask: {mask_percentile: [0.9, 0.99]}
    pairwise_matching: {w_geo: [0.001, 0.01]}
  central: [pairwise_matching]
  central_seeds: [0, 1]
  seeds: [0]
  paper: {yaw_augment_deg: 0.0, w_rot: 1.0, w_trans: 1.0, pose_learning_rate: 0.0}
"""
PAPER_RUN = "@pose_learning_rate=0.0@w_rot=1.0@w_trans=1.0@yaw_augment_deg=0.0"  # run_name's sorted settings


def test_ablation_chooses_on_validation_and_scores_the_choice_on_test(workdir, tmp_path):
    """`snakemake ablation`: each variant's sweep trains with seed 0 and is scored on the validation sequences
    only; the chosen setting trains with its test seeds and is scored on the test sequences; a second block
    trains the paper's settings; the report lists the trials, the choice and every claim per block."""
    (workdir / "ablation_tiny.yaml").write_text(ABLATION_CONFIG)
    code, out = snakemake(workdir, "--cores", "2", "ablation", *TINY, "ablation_tiny.yaml")
    assert code == 0, out[-3000:]
    assert "rule build_cache" not in out  # the data stages are `all`'s
    runs = workdir / "results" / "ablation" / "train" / "tiny"
    choices = {
        v: json.loads((workdir / "results" / "ablation" / "tiny" / "choices" / f"{v}.json").read_text())
        for v in ("baseline_mask", "pairwise_matching")
    }
    for variant, choice in choices.items():
        trials = [c["run"] for c in choice["candidates"]]
        assert (
            len(trials) == 2
            and choice["chosen"] in trials
            and all(c["sequences"] == ["00"] for c in choice["candidates"])
        )
        for trial in trials:
            assert (runs / trial / "validation" / "eval" / "00.json").is_file()
            # a test sequence is scored only for the chosen setting
            assert (runs / trial / "eval" / "01.json").is_file() == (trial == choice["chosen"]), trial
        opts = yaml.safe_load((runs / trials[0] / "options.yaml").read_text())
        assert opts["max_steps"] == 2 and opts["variant"] == variant  # ablation.options on top of the setting
    chosen = choices["pairwise_matching"]["chosen"]
    assert (runs / f"{chosen}@seed=1" / "eval" / "01.json").is_file()  # the central variant: two test seeds
    assert not (runs / f"{choices['baseline_mask']['chosen']}@seed=1").exists()
    for variant in ("baseline_mask", "pairwise_matching"):
        paper = yaml.safe_load((runs / f"{variant}{PAPER_RUN}" / "options.yaml").read_text())
        assert paper["w_rot"] == 1.0 and paper["yaw_augment_deg"] == 0.0 and paper["pose_learning_rate"] == 0.0
    report = (workdir / "results" / "ablation" / "tiny" / "report.md").read_text()
    selection = report.split("## Settings chosen on validation")[1].split("## Claims")[0]
    assert selection.count("**yes**") == 2
    claims = report.split("## Claims")[1]
    assert (
        f"| own weight chosen on validation | (b) Pairwise-Matching beats the baseline | tiny | {chosen} vs " in claims
    )
    assert (
        f"| paper weights | (b) Pairwise-Matching beats the baseline | tiny | pairwise_matching{PAPER_RUN} vs "
        f"baseline_mask{PAPER_RUN} |" in claims
    )
    assert not (workdir / "results" / "train" / "tiny" / "baseline_mask").exists()  # nothing in `all`'s runs


def test_ablation_refuses_unequal_trials_and_unknown_options(workdir, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(ABLATION_CONFIG.replace("[0.001, 0.01]", "[0.001, 0.01, 0.1]"))
    code, out = snakemake(workdir, "-n", "ablation", *TINY, str(bad))
    assert code != 0 and "every swept variant needs the same number of trials" in out, out[-2000:]
    assert ABLATION_CONFIG.count("w_trans: 1.0,") == 1  # the paper block's key, misspelt below
    bad.write_text(ABLATION_CONFIG.replace("w_trans: 1.0,", "w_tran: 1.0,"))
    code, out = snakemake(workdir, "-n", "ablation", *TINY, str(bad))
    assert code != 0 and "ablation.paper: unknown training options ['w_tran']" in out, out[-2000:]
    # a test sequence is never scored as a validation one (validation scores choose the settings)
    target = "results/ablation/train/tiny/baseline_mask/validation/eval/01.json"
    code, out = snakemake(workdir, "-n", target, *TINY)
    assert code != 0 and "tiny/01 is not a validation sequence" in out, out[-2000:]
