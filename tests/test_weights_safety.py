"""Weights and checkpoint files are loaded without running code from them (``weights_only``): a crafted or foreign
file given to any loading CLI ends in one line naming it and exit status 2, and its code never runs."""

from __future__ import annotations

import os
import shlex
import shutil
import subprocess
import sys

import pytest
import torch
from helpers import REPO, call_cli, small_opts, train_tiny_run

from train.trainer import load_model, train
from train.weights_io import load_weights_file, plain_problem, read_weights_file, save_weights_file

WEIGHTS_CLIS = ["infer", "predict_depth", "predict_poses", "evaluate_depth_split", "report"]


class RunsCode:
    """Unpickling this runs ``touch MARKER`` (what weights_only must refuse)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {shlex.quote(self.marker)}",))


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """Two training steps on a 6-frame embedded sequence cached at 64 x 208: the run folder (weights.pt,
    checkpoint.pt), the frames and the cache."""
    root = train_tiny_run(tmp_path_factory.mktemp("weights_safety"))
    return dict(dir=root / "run", cache=root / "train_cache.h5", frames=root / "data" / "sequences" / "00" / "image_2")


def bad_file(kind: str, path, run, marker=None):
    """Write a file that is not a weights file of this project to ``path``."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if kind == "code":
        torch.save({"encoder": RunsCode(marker), "decoder": {}, "options": {}}, path)
    elif kind == "text":
        path.write_text("encoder: not a network\n")
    elif kind == "random":
        path.write_bytes(os.urandom(2048))
    elif kind == "empty":
        path.write_bytes(b"")
    elif kind == "dict":
        torch.save({"a": 1}, path)
    elif kind in ("checkpoint", "weights"):
        shutil.copy(run["dir"] / f"{kind}.pt", path)
    return path


def weights_cli(name: str, weights, run, tmp):
    """(module, argv) of a CLI given ``weights`` (the report reads RUN/weights.pt: it is copied there)."""
    if name == "infer":
        return "train.evaluation.infer", ["--weights", weights, "--cache", run["cache"], "--out", tmp / "p.npz"]
    if name == "predict_depth":
        return "train.evaluation.predict_depth", [weights, run["frames"], "--out", tmp / "d", "--device", "cpu"]
    if name == "predict_poses":
        return "train.evaluation.predict_poses", [weights, run["frames"], "--out", tmp / "t.txt", "--device", "cpu"]
    if name == "evaluate_depth_split":
        argv = ["--weights", weights, "--manifest", tmp / "none.yaml", "--dataset", "d", "--out", tmp / "s.json"]
        return "train.evaluation.evaluate_depth_split", argv
    if name == "report":
        run_dir = tmp / "results" / "train" / "s" / "bad_run"
        run_dir.mkdir(parents=True, exist_ok=True)
        if weights.resolve() != (run_dir / "weights.pt").resolve():
            shutil.copy(weights, run_dir / "weights.pt")
        return "train.evaluation.report", ["--out", tmp / "report.md", "--runs", run_dir]
    raise ValueError(name)


def trainer_cli(out_dir, run):
    argv = ["--train-caches", run["cache"], "--out-dir", out_dir, "--num-layers", "18", "--batch-size", "2"]
    return "train.trainer", argv + ["--max-steps", "2", "--threads", "2"]


def assert_one_line(code, err, path, message):
    errors = [line for line in err.splitlines() if line.startswith("error:")]
    assert code == 2, err[-2000:]
    assert "Traceback" not in err and len(errors) == 1, err[-2000:]
    assert str(path) in errors[0] and message in errors[0], errors[0]
    assert err.rstrip().splitlines()[-1] == errors[0]  # the last thing said


def test_the_crafted_pickle_runs_code_without_weights_only(tmp_path, run):
    """The test's payload is real: loading it the unsafe way creates the marker."""
    marker = tmp_path / "marker"
    path = bad_file("code", tmp_path / "x.pt", run, marker)
    torch.load(path, weights_only=False)
    assert marker.exists()


@pytest.mark.parametrize("cli", WEIGHTS_CLIS + ["trainer"])
def test_crafted_pickle_is_refused_by_every_cli_and_its_code_does_not_run(run, tmp_path, cli):
    marker = tmp_path / "marker"
    if cli == "trainer":
        path = bad_file("code", tmp_path / "out" / "checkpoint.pt", run, marker)
        module, argv = trainer_cli(tmp_path / "out", run)
    else:
        path = bad_file("code", tmp_path / "weights.pt", run, marker)
        module, argv = weights_cli(cli, path, run, tmp_path)
        if cli == "report":
            path = argv[-1] / "weights.pt"
    r = subprocess.run(
        [sys.executable, "-m", module, *map(str, argv)], capture_output=True, text=True, cwd=REPO, timeout=300
    )
    assert_one_line(r.returncode, r.stderr, path, "code or classes weights_only refuses")
    assert "not a weights file of this project" in r.stderr or "not a training checkpoint" in r.stderr
    assert not marker.exists()


@pytest.mark.parametrize(
    "kind, message",
    [
        ("text", "not a weights file of this project (not a PyTorch file)"),
        ("random", "not a weights file of this project (not a PyTorch file)"),
        ("empty", "not a weights file of this project (not a PyTorch file)"),
        ("dict", "not a weights file of this project (a dict without the keys encoder, decoder, options)"),
        ("checkpoint", "not a weights file of this project (a training checkpoint: use weights.pt)"),
    ],
)
@pytest.mark.parametrize("cli", WEIGHTS_CLIS)
def test_a_file_that_is_not_weights_is_one_line_and_exit_2(run, tmp_path, capsys, cli, kind, message):
    path = bad_file(kind, tmp_path / "weights.pt", run)
    module, argv = weights_cli(cli, path, run, tmp_path)
    if cli == "report":
        path = argv[-1] / "weights.pt"
    code, err = call_cli(module, argv, capsys)
    assert_one_line(code, err, path, message)


@pytest.mark.parametrize(
    "kind, message",
    [
        ("code", "(a pickle with code or classes weights_only refuses: posix.system)"),
        ("text", "not a training checkpoint of this project (not a PyTorch file)"),
        ("random", "not a training checkpoint of this project (not a PyTorch file)"),
        ("dict", "(a dict without the keys model, optimizer, step, options)"),
        ("weights", "(the networks of a finished run, weights.pt)"),
    ],
)
def test_trainer_refuses_a_checkpoint_that_is_not_one(run, tmp_path, capsys, kind, message):
    marker = tmp_path / "marker"
    path = bad_file(kind, tmp_path / "out" / "checkpoint.pt", run, marker)
    module, argv = trainer_cli(tmp_path / "out", run)
    code, err = call_cli(module, argv, capsys)
    assert_one_line(code, err, path, message)
    assert path.exists() and not marker.exists()  # left for the user to look at
    assert not (tmp_path / "out" / "weights.pt").exists()


def test_what_the_trainer_saves_loads_with_weights_only(run):
    for name, keys in (("weights.pt", ("encoder", "decoder", "pose", "options")), ("checkpoint.pt", ("model",))):
        d = torch.load(run["dir"] / name, map_location="cpu", weights_only=True)
        assert plain_problem(d) is None and all(k in d for k in keys), name
        assert isinstance(d["options"], dict) and d["options"]["num_layers"] == 18
    w = load_weights_file(run["dir"] / "weights.pt")
    assert tuple(w["image_size"]) == (208, 64)
    model = load_model(run["dir"] / "weights.pt")
    assert model.image_size == (208, 64) and model.num_sources == 2 and model.pose is not None
    assert load_weights_file(run["dir"] / "checkpoint.pt", "checkpoint")["step"] == 2


def test_the_digest_names_the_bytes_that_were_loaded(run, tmp_path):
    """init_weights enters the data fingerprint as the sha256 of the bytes its networks were loaded from."""
    import hashlib

    from train.model import DepthPoseModel
    from train.options import Options
    from train.trainer import init_networks

    path = tmp_path / "weights.pt"
    shutil.copy(run["dir"] / "weights.pt", path)
    w, digest = read_weights_file(path)
    assert digest == hashlib.sha256(path.read_bytes()).hexdigest() and "encoder" in w
    model = DepthPoseModel(Options.from_dict(w["options"]))
    assert init_networks(model, path, 2) == dict(sha256=digest[:16], steps=2)
    # other weights at the same path: another digest
    save_weights_file({**w, "steps": 3}, path)
    assert init_networks(model, path, 2)["sha256"] != digest[:16]


def test_the_report_reads_a_real_run(run):
    from train.evaluation.report_tables import run_info

    info = run_info(run["dir"])
    assert (info["steps"], info["encoder"], info["has_pose"]) == (2, "ResNet-18", True)


def test_resume_reads_the_checkpoint_with_weights_only(run, tmp_path):
    """A finished run resumed (same options) continues from its checkpoint and writes the same weights."""
    out = tmp_path / "run"
    shutil.copytree(run["dir"], out)
    said = []
    opts = small_opts(run["cache"], out, max_steps=2, checkpoint_every=2, learning_rate=1e-4)
    assert train(opts, log=said.append)["step"] == 2
    assert any("resumed from" in m and "at step 2" in m for m in said), said
    a = torch.load(run["dir"] / "weights.pt", weights_only=True)
    b = torch.load(out / "weights.pt", weights_only=True)
    for part in ("encoder", "decoder", "pose"):
        for k in a[part]:
            assert torch.equal(a[part][k], b[part][k]), (part, k)


def test_save_refuses_what_weights_only_would_not_load(tmp_path):
    import numpy as np

    with pytest.raises(TypeError, match=r"x\[1\]: numpy.ndarray"):
        save_weights_file(dict(x=[1, np.zeros(3)]), tmp_path / "w.pt")
    assert not list(tmp_path.iterdir())
    save_weights_file(dict(x=torch.zeros(2), y=(1, 2.5, "s", None), z={"a": [True]}), tmp_path / "w.pt")
    assert [p.name for p in tmp_path.iterdir()] == ["w.pt"]  # no temporary name left


def test_weights_of_a_variant_they_do_not_fit_are_one_line(run, tmp_path, capsys):
    """A dict with the right keys whose networks do not fit its options (a foreign or edited file)."""
    w = torch.load(run["dir"] / "weights.pt", weights_only=True)
    w["options"]["num_layers"] = 50
    torch.save(w, tmp_path / "weights.pt")
    module, argv = weights_cli("infer", tmp_path / "weights.pt", run, tmp_path)
    code, err = call_cli(module, argv, capsys)
    assert_one_line(code, err, tmp_path / "weights.pt", "its networks or options do not load")
