# Shared helpers of the workflow (config and manifest validation, sequence lists, code versions) and the
# input / parameter functions of the data, geometry, weak-pose and training rules (in that order).
import hashlib
import json
import os
import re
import sys
from pathlib import Path

from snakemake.exceptions import WorkflowError
from snakemake.utils import validate

from preprocess.data.datasets import segment_source
from preprocess.data.manifest import declared_weak_pose_source, load_manifest
from preprocess.utils.code_version import code_version as module_code_version
from preprocess.utils.conf import non_finite_keys
from preprocess.utils.errors import DataError
from preprocess.utils.outputs import WRITABLE_FOLDERS, check_output_path
from train.options import VARIANTS, Options

validate(config, schema="../../preprocess/schemas/config.schema.yaml")  # package data, beside the manifest schema
_non_finite = non_finite_keys(config)  # the schema's number type lets NaN and infinity through
if _non_finite:
    raise WorkflowError(f"config: {', '.join(_non_finite)}: not a finite number")

try:
    MANIFEST = load_manifest(config["manifest"])
except DataError as err:
    raise WorkflowError(str(err)) from None

MANIFEST_PATH = str(Path(config["manifest"]).resolve())
PY = sys.executable

_unknown = [d for d in config.get("datasets") or [] if d not in MANIFEST["datasets"]]
if _unknown:
    raise WorkflowError(f"config datasets: {_unknown} not in {config['manifest']}")
DATASETS = config.get("datasets") or list(MANIFEST["datasets"])
SEQUENCES = [(d, s) for d in DATASETS for s in MANIFEST["datasets"][d]["sequences"]]
SYNTHETIC = {d: MANIFEST["datasets"][d] for d in DATASETS if MANIFEST["datasets"][d]["format"] == "synthetic"}
for _name, _ds in SYNTHETIC.items():  # the workflow renders these roots: they must lie in its own folders
    try:
        check_output_path(_ds["root"])
    except DataError:
        raise WorkflowError(
            f"{config['manifest']}: datasets.{_name}.root: {_ds['root']} is rendered by the workflow, so it must lie "
            f"inside {', '.join(f'{f}/' for f in WRITABLE_FOLDERS)} of {Path.cwd()}"
        ) from None



def results(dataset, sequence, name):
    return f"results/{dataset}/{sequence}/{name}"


def code_version(*modules):
    """The code version of stage modules (``preprocess.utils.code_version``: each module and every project module
    it imports), read from the packages beside this Snakefile, which the rules' ``python -m`` runs."""
    return module_code_version(*modules, root=Path(workflow.basedir))


def logged(command):
    """Shell command writing stdout and stderr to the rule's log; on failure the log's tail (the error line that
    names the file and the problem) is also printed to the terminal."""
    return f"({command}) > {{log:q}} 2>&1 || {{{{ tail -n 5 {{log:q}} >&2; exit 1; }}}}"


def as_json(obj):
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def dataset_entry(wildcards):
    """The manifest entry of a dataset, as JSON: a change to it reruns that dataset's jobs. Its training size
    (``cache``) is left out: build_cache has it as a parameter of its own, so changing it reruns the caches and
    what follows them, not the features and matches; so are its splits, which the training jobs' inputs name."""
    entry = {k: v for k, v in MANIFEST["datasets"][wildcards.dataset].items() if k not in ("cache", "splits")}
    return as_json(entry)


def synthetic_previews():
    return [f"{ds['root']}/preview.png" for ds in SYNTHETIC.values()]


# ---- data (data.smk)

SYNTH_ROOT_TO_NAME = {ds["root"]: name for name, ds in SYNTHETIC.items()}


def synthetic_conf(wildcards):
    return as_json(SYNTHETIC[SYNTH_ROOT_TO_NAME[wildcards.synroot]]["synthetic"])


def sequence_sources(wildcards):
    """Files a sequence's check depends on: the rendered data for synthetic sets; real data is read in place."""
    ds = MANIFEST["datasets"][wildcards.dataset]
    if ds["format"] == "synthetic":
        return [f"{ds['root']}/sequences/{wildcards.sequence}", f"{ds['root']}/poses/{wildcards.sequence}.txt"]
    return []


def _file_stamps(folder, names=None):
    """(name, bytes, mtime_ns) of the files in ``folder`` (only ``names`` where given); none where it is not there."""
    try:
        with os.scandir(folder) as entries:
            stats = [(e.name, e.stat()) for e in entries if e.is_file() and (names is None or e.name in names)]
    except OSError:
        return []
    return sorted((name, st.st_size, st.st_mtime_ns) for name, st in stats)


def input_stamp(wildcards):
    """A digest of the name, size and modification time of every file the check of a real sequence reads in
    place (its frames, calibration, poses and times): an edited, added or renamed frame changes it, so the
    sequence is checked again and every stage after it reruns. Synthetic sequences are inputs of the rule."""
    ds = MANIFEST["datasets"][wildcards.dataset]
    root, seq = Path(ds["root"]), segment_source(ds, wildcards.sequence)[0]  # a segment reads its sequence
    cameras = [c for c in (ds.get("camera"), ds.get("stereo_camera")) if c]
    if ds["format"] == "synthetic":
        return ""
    if ds["format"] == "kitti_odometry":
        folders = [(root / "sequences" / seq, None), (root / "poses", {f"{seq}.txt"})]
        folders += [(root / "sequences" / seq / c, None) for c in cameras]
    elif ds["format"] == "kitti_raw":
        date = root / seq[:10]
        folders = [(date, None), (date / seq / "oxts" / "data", None)]
        folders += [(date / seq / c / "data", None) for c in cameras] + [(date / seq / c, None) for c in cameras]
    else:
        folders = [(root / seq, None)]
    stamps = [[str(folder), _file_stamps(folder, names)] for folder, names in folders]
    return hashlib.sha256(json.dumps(stamps).encode()).hexdigest()


# ---- geometry (geometry.smk)

def matching_conf():
    """The match stage's settings: config overrides only (preprocess.geometry.matching.PAIR_CONF holds the
    defaults)."""
    m = dict(config["matching"])
    conf = dict(matching=m, ransac=config["ransac"])
    if "snippet_length" in m:
        conf["snippet_length"] = m.pop("snippet_length")
    return as_json(conf)


def cache_conf(wildcards):
    """The cache stage's settings: the dataset's training size from the manifest, then the config's overrides,
    and the snippet length the matching was given."""
    conf = dict(MANIFEST["datasets"][wildcards.dataset].get("cache", {}), **config["cache"])
    if "snippet_length" in config["matching"]:
        conf["snippet_length"] = config["matching"]["snippet_length"]
    return as_json(conf)


# ---- weak poses and caches (poses.smk)

def weak_pose_source(dataset):
    """The source the manifest decides (``declared_weak_pose_source``, which the stage calls too); None: the stage
    picks depth where ground-truth depth exists, else mono."""
    return declared_weak_pose_source(MANIFEST["datasets"][dataset])


def weak_pose_inputs(wildcards):
    base = f"results/{wildcards.dataset}/{wildcards.sequence}"
    inputs = dict(features=f"{base}/features.h5", matches=f"{base}/matches.h5")
    if weak_pose_source(wildcards.dataset) == "stereo":
        inputs["stereo"] = f"{base}/features_stereo.h5"
    return inputs


def weak_pose_conf(wildcards):
    return as_json(dict(config["weak_poses"], source=weak_pose_source(wildcards.dataset)))


def stereo_features_arg(wildcards, input):
    return ["--stereo-features", input.stereo] if "stereo" in input.keys() else []


def static_frames_file(wildcards):
    """The static-frame list the cache stage reads (a change to it rebuilds the caches), or nothing."""
    f = MANIFEST["datasets"][wildcards.dataset].get("split_files", {}).get("static")
    return [f] if f else []


# ---- training, evaluation and reports (train.smk)

def split_caches(dataset, split):
    ds = MANIFEST["datasets"][dataset]
    return [results(dataset, s, "train_cache.h5") for s in ds["splits"].get(split, [])]


def trainable(dataset):
    return bool(MANIFEST["datasets"][dataset]["splits"].get("train"))


def train_inputs(wildcards):
    """The caches of a run's train and val splits, and the weights it starts from (``init_weights``), so that a
    run is redone when they change."""
    inputs = dict(train=split_caches(wildcards.dataset, "train"), val=split_caches(wildcards.dataset, "val"))
    init = run_options(wildcards).get("init_weights")
    if init:
        inputs["init"] = init
    return inputs


def val_arg(wildcards, input):
    return ["--val-caches", *input.val] if input.val else []


def test_sequences(dataset):
    """The sequences whose poses (and cached depth) are evaluated: the test split, else val, else train; none
    where a test split file is given without a test split of sequences (the file is then the test set)."""
    ds = MANIFEST["datasets"][dataset]
    if ds.get("split_files", {}).get("test") and not ds["splits"].get("test"):
        return []
    return ds["splits"].get("test") or ds["splits"].get("val") or ds["splits"]["train"]


def split_name(dataset):
    """The name of a dataset's test split file (test_files_eigen), or None where it has none."""
    f = MANIFEST["datasets"][dataset].get("split_files", {}).get("test")
    return Path(f).stem if f else None


def split_evaluations(run, tree="train"):
    """The depth evaluations on the datasets' test split files (the Eigen split of KITTI raw)."""
    return [
        f"results/{tree}/{d}/{run}/split_eval/{split_name(d)}.json" for d in DATASETS if trainable(d) and split_name(d)
    ]


def trained_evaluations(run, tree="train"):
    return [
        f"results/{tree}/{d}/{run}/eval/{s}.json" for d in DATASETS if trainable(d) for s in test_sequences(d)
    ] + split_evaluations(run, tree)


VARIANT_NAMES = "|".join(VARIANTS)
# the two run trees: `all`'s runs, and the ablation's, which train with ablation.options on top (their own steps)
TREES = ("train", "ablation/train")


def parse_run(run):
    """A run is a variant, optionally with settings: ``pairwise_matching@mask_percentile=0.95@seed=1``."""
    variant, *overrides = run.split("@")
    return variant, dict(o.split("=", 1) for o in overrides)


def option_flag(key, value):
    """One trainer flag and its value: ``max_steps, 1000`` -> ``["--max-steps", "1000"]`` (booleans as true /
    false; the rule's shell command quotes each)."""
    if isinstance(value, bool):
        value = str(value).lower()
    return [f"--{key.replace('_', '-')}", str(value)]


_OPTION_NAMES = set(Options().to_dict())
for _where, _options in (
    ("train.options", config["train"].get("options", {})),
    ("ablation.options", config["ablation"].get("options", {})),
    ("ablation.paper", config["ablation"].get("paper", {})),
    *((f"ablation.sweeps.{v}", sw) for v, sw in config["ablation"].get("sweeps", {}).items()),
):
    _bad_options = sorted(set(_options) - _OPTION_NAMES)
    if _bad_options:
        raise WorkflowError(f"config {_where}: unknown training options {_bad_options} (see train/options.py)")
    # a start from another run's networks: a file that exists, or the weights of a run of this manifest's datasets
    _init = _options.get("init_weights")
    if isinstance(_init, str) and _init and not Path(_init).is_file():
        _made_by = re.fullmatch(r"results/(?:ablation/)?train/([^/]+)/[^/]+/weights\.pt", _init)
        if not (_made_by and _made_by.group(1) in MANIFEST["datasets"]):
            raise WorkflowError(
                f"config {_where}.init_weights: {_init} not found, and no dataset of {config['manifest']} trains "
                "it: train that run first (workflow/kitti07_held_out.yaml gives the command for its start)"
            )


def train_threads(wildcards):
    """Threads of a training job: 2 for `all`'s runs; ablation.threads for the ablation's, so that with --cores 2
    two of its runs train side by side (more steps per second in all than one run on both cores)."""
    return 2 if wildcards.tree == "train" else ABLATION.get("threads", 1)


def run_flags(wildcards):
    """The trainer's flags of a run: its variant, then ``train.options`` of the config (on top of the setting
    file), then ``ablation.options`` for the ablation's runs, then the run's own ``@key=value`` settings, which
    win."""
    variant = parse_run(wildcards.run)[0]
    return ["--variant", variant] + [word for k, v in run_options(wildcards).items() for word in option_flag(k, v)]


def run_options(wildcards):
    """The training options of a run on top of the setting file, in run_flags' order of precedence. The run whose
    weights ``init_weights`` names starts from scratch: a start cannot be the run itself (one manifest can so train
    drive A, then drive B from A's networks)."""
    options = dict(config["train"].get("options", {}))
    if wildcards.tree != "train":
        options.update(config["ablation"].get("options", {}))
    options.update(parse_run(wildcards.run)[1])
    own = f"results/{wildcards.tree}/{wildcards.dataset}/{wildcards.run}/weights.pt"
    if options.get("init_weights") and os.path.normpath(str(options["init_weights"])) == own:
        del options["init_weights"]
    return options


DEFAULT_SEED = Options().seed  # the seed of a run named without @seed=N


def seeded(run, seeds):
    """``run`` with each seed: the name itself where the seed is the default one, ``run@seed=N`` otherwise."""
    return [run if seed == DEFAULT_SEED else f"{run}@seed={seed}" for seed in seeds]


def run_name(variant, settings):
    """A run's name: the variant, then each setting as @key=value in the order of the keys (``settings``: a
    mapping; sorted, so that a name does not depend on how config files were merged)."""
    return "@".join([variant, *(f"{k}={settings[k]}" for k in sorted(settings))])


# ---- the ablation (`snakemake ablation`): two blocks, each choice made on the validation sequences
ABLATION = config["ablation"]
ABLATION_VARIANTS = list(config["train"]["variants"])
_unknown_sweeps = sorted(set(ABLATION.get("sweeps", {})) - set(VARIANTS))
if _unknown_sweeps:
    raise WorkflowError(f"config ablation.sweeps: unknown variants {_unknown_sweeps} (see train/options.py)")
# the sweeps of the trained variants (a config file that trains fewer variants keeps the others' entries)
_sweeps = {v: sw for v, sw in ABLATION.get("sweeps", {}).items() if v in ABLATION_VARIANTS}
_trials = {v: len(next(iter(sw.values()))) for v, sw in _sweeps.items()}
if len(set(_trials.values())) > 1:
    raise WorkflowError(
        f"config ablation.sweeps: every swept variant needs the same number of trials, got {_trials}"
    )
TRAINED_DATASETS = [d for d in DATASETS if trainable(d)]
_no_val = [d for d in TRAINED_DATASETS if not MANIFEST["datasets"][d]["splits"].get("val")]
# one ablation report per set of trained datasets: the default and the mono-weak-pose manifests keep their own
ABLATION_NAME = "+".join(TRAINED_DATASETS)
ABLATION_DIR = f"results/ablation/{ABLATION_NAME}"


def ablation_seeds(variant):
    """The test seeds of a variant: ablation.central_seeds for the central comparison, ablation.seeds else."""
    return ABLATION["central_seeds"] if variant in ABLATION.get("central", []) else ABLATION["seeds"]


def sweep_candidates(variant):
    """The runs of a variant's sweep on validation (its own weight, one value each, the first seed)."""
    (key, values), = _sweeps[variant].items()
    return [run_name(variant, {key: v}) for v in values]


def validation_evaluations(tree, run):
    return [
        f"results/{tree}/{d}/{run}/validation/eval/{s}.json"
        for d in TRAINED_DATASETS
        for s in MANIFEST["datasets"][d]["splits"]["val"]
    ]


def choice_inputs(wildcards):
    if _no_val:
        raise WorkflowError(f"the ablation's sweeps choose on validation sequences: {_no_val} have no val split")
    runs = sweep_candidates(wildcards.variant)
    return {f"candidate{k}": validation_evaluations("ablation/train", run) for k, run in enumerate(runs)}


def choice_flags(wildcards, input):
    runs = sweep_candidates(wildcards.variant)
    return [w for k, run in enumerate(runs) for w in ("--candidate", run, *input[f"candidate{k}"])]


def validation_cache(wildcards):
    """The cache of a validation sequence; any other sequence is refused (validation scores choose settings)."""
    if wildcards.sequence not in MANIFEST["datasets"][wildcards.dataset]["splits"].get("val", []):
        raise WorkflowError(f"{wildcards.dataset}/{wildcards.sequence} is not a validation sequence")
    return results(wildcards.dataset, wildcards.sequence, "train_cache.h5")


def ablation_blocks():
    """The ablation's blocks: (name, variant -> the run name it trains, without @seed=N). The first trains
    every variant in the setting file with its own weight chosen on validation (the chosen run read from the
    checkpoint's choice file); the second with the paper's weights unchanged (ablation.paper on top)."""
    tuned = {}
    for v in ABLATION_VARIANTS:
        if v in _sweeps:
            with open(checkpoints.choose_setting.get(variant=v).output[0]) as fh:
                tuned[v] = json.load(fh)["chosen"]
        else:
            tuned[v] = v
    blocks = [("own weight chosen on validation", tuned)]
    if ABLATION.get("paper"):
        blocks.append(("paper weights", {v: run_name(v, ABLATION["paper"]) for v in ABLATION_VARIANTS}))
    return blocks


def ablation_runs():
    """Every run of the ablation's blocks with its test seeds (each name once)."""
    return list(dict.fromkeys(r for _, groups in ablation_blocks() for v, run in groups.items() for r in seeded(run, ablation_seeds(v))))


# code versions (preprocess.utils.code_version): each module and every project module it imports
TRAIN_CODE = code_version("train.trainer")
PREDICT_CODE = code_version("train.evaluation.infer")
EVAL_CODE = code_version("train.evaluation.evaluate")
SPLIT_EVAL_CODE = code_version("train.evaluation.evaluate_depth_split")
REPORT_CODE = code_version("train.evaluation.report")
CHOOSE_CODE = code_version("train.evaluation.choose_setting")


def report_inputs(runs, tree):
    out = dict(evals=[], weights=[], caches=[], weak=[], weak_eval=[])
    for run in runs:
        out["evals"] += trained_evaluations(run, tree)
    for d in TRAINED_DATASETS:
        out["weights"] += [f"results/{tree}/{d}/{run}/weights.pt" for run in runs]  # the report reads the options
        out["caches"] += [results(d, s, "train_cache.h5") for s in test_sequences(d)]
        out["weak"] += [results(d, s, "weak_poses.txt") for s in test_sequences(d)]
        out["weak_eval"] += [results(d, s, "weak_poses_eval.json") for s in test_sequences(d)]
    return out


def ablation_report_inputs(wildcards):
    out = report_inputs(ablation_runs(), "ablation/train")
    out["choices"] = [f"{ABLATION_DIR}/choices/{v}.json" for v in ABLATION_VARIANTS if v in _sweeps]
    return out


def report_flags(wildcards, input):
    """The report's input flags: the run folders (from the weights inputs), the test caches and weak poses, and
    for the ablation its choice files and blocks. While a checkpoint before the ablation report is pending its
    inputs are not known yet, and neither are these flags (the job waits)."""
    if not hasattr(input, "weights"):
        return []
    flags = ["--runs", *(str(Path(w).parent) for w in input.weights), "--caches", *input.caches, "--weak", *input.weak]
    if hasattr(input, "choices"):
        flags += ["--ablation", "--choices", *input.choices]
        flags += [w for name, groups in ablation_blocks() for w in ("--block", name, *(f"{v}={r}" for v, r in groups.items()))]
    return flags


def external_args():
    ext = config.get("report", {}).get("external", {})
    return ["--external", *(f"{k}={v}" for k, v in ext.items())] if ext else []


