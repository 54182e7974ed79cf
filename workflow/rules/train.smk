# Training of the depth and pose networks, inference on the test sequences, and their evaluation.


def split_caches(dataset, split):
    ds = MANIFEST["datasets"][dataset]
    return [results(dataset, s, "train_cache.h5") for s in ds["splits"].get(split, [])]


def trainable(dataset):
    return bool(MANIFEST["datasets"][dataset]["splits"].get("train"))


def train_inputs(wildcards):
    return dict(train=split_caches(wildcards.dataset, "train"), val=split_caches(wildcards.dataset, "val"))


def val_arg(wildcards, input):
    return ("--val-caches " + " ".join(input.val)) if input.val else ""


def test_sequences(dataset):
    ds = MANIFEST["datasets"][dataset]
    return ds["splits"].get("test") or ds["splits"].get("val") or ds["splits"]["train"]


def trained_evaluations(run):
    return [f"results/train/{d}/{run}/eval/{s}.json" for d in DATASETS if trainable(d) for s in test_sequences(d)]


VARIANT_NAMES = "baseline_nomask|baseline_mask|pairwise_matching|prior_weak_pose|direct_weak_pose"


def parse_run(run):
    """A run is a variant, optionally with settings: ``pairwise_matching@mask_percentile=0.95@seed=1``."""
    variant, *overrides = run.split("@")
    return variant, dict(o.split("=", 1) for o in overrides)


def run_flags(wildcards):
    variant, override = parse_run(wildcards.run)
    flags = f"--variant {variant}"
    for k, v in override.items():
        flags += f" --{k.replace('_', '-')} {v}"
    return flags


DEFAULT_SEED = 0  # train.options.Options.seed's default: the seed of a run named without @seed=N


def seeded_runs(run):
    """``run`` with each ablation seed: the name itself for the first seed where that seed is the default one,
    ``run@seed=N`` for the others."""
    seeds = config["ablation"]["seeds"]
    return [run if k == 0 and seed == DEFAULT_SEED else f"{run}@seed={seed}" for k, seed in enumerate(seeds)]


def ablation_runs():
    """Runs of the ablation: every configured variant, plus each sweep value applied to the default variant,
    each trained with every seed of ``ablation.seeds``."""
    runs = list(config["train"]["variants"])
    for key, values in config["ablation"].get("sweeps", {}).items():
        runs += [f"{config['train']['default_variant']}@{key}={v}" for v in values]
    return [seeded for run in runs for seeded in seeded_runs(run)]


TRAINED_DATASETS = [d for d in DATASETS if trainable(d)]
# one ablation report per set of trained datasets: the default and the mono-weak-pose manifests keep their own
ABLATION_NAME = "+".join(TRAINED_DATASETS)
ABLATION_DIR = f"results/ablation/{ABLATION_NAME}"


TRAIN_CODE = code_version(*sorted(str(p.relative_to(REPO)) for p in (REPO / "train").rglob("*.py")
                                  if p.name not in ("evaluate.py", "evaluate_trajectory.py", "report.py", "infer.py")))
PREDICT_CODE = code_version("train/infer.py")
EVAL_CODE = code_version("train/evaluate.py", "preprocess/trajectory.py")
REPORT_CODE = code_version("train/report.py", "train/evaluate_trajectory.py", "train/evaluate.py")


wildcard_constraints:
    run=f"({VARIANT_NAMES})(@[a-z_]+=[0-9.eE+-]+)*",


rule train:
    input:
        unpack(train_inputs),
        setting=config["train"]["setting"],
    output:
        weights="results/train/{dataset}/{run}/weights.pt",
        options="results/train/{dataset}/{run}/options.yaml",
        log_csv="results/train/{dataset}/{run}/log.csv",
    params:
        val=val_arg,
        flags=run_flags,
        code=TRAIN_CODE,
    log:
        "logs/train/{dataset}/{run}.log",
    benchmark:
        "benchmarks/train/{dataset}/{run}.tsv"
    threads: 2
    resources:
        mem_mb=4000,
        runtime=600,
        gpu=1 if config["train"]["gpu"] else 0,
    shell:
        logged(
            "{PY} -m train.trainer --config {input.setting} {params.flags}"
            " --train-caches {input.train} {params.val} --threads {threads}"
            " --out-dir results/train/{wildcards.dataset}/{wildcards.run}"
        )


rule predict:
    input:
        weights="results/train/{dataset}/{run}/weights.pt",
        cache="results/{dataset}/{sequence}/train_cache.h5",
    output:
        trained="results/train/{dataset}/{run}/predictions/{sequence}.npz",
        untrained="results/train/{dataset}/{run}/predictions_untrained/{sequence}.npz",
    params:
        code=PREDICT_CODE,
    log:
        "logs/train/{dataset}/{run}/predict_{sequence}.log",
    threads: 2
    resources:
        mem_mb=3000,
        runtime=30,
    shell:
        logged(
            "{PY} -m train.infer --weights {input.weights} --cache {input.cache} --out {output.trained} --threads {threads}"
            " && {PY} -m train.infer --weights {input.weights} --cache {input.cache} --out {output.untrained}"
            " --untrained --threads {threads}"
        )


rule evaluate:
    input:
        cache="results/{dataset}/{sequence}/train_cache.h5",
        trained="results/train/{dataset}/{run}/predictions/{sequence}.npz",
        untrained="results/train/{dataset}/{run}/predictions_untrained/{sequence}.npz",
    output:
        "results/train/{dataset}/{run}/eval/{sequence}.json",
    params:
        code=EVAL_CODE,
    log:
        "logs/train/{dataset}/{run}/evaluate_{sequence}.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        logged(
            "{PY} -m train.evaluate --cache {input.cache} --pred {input.trained} --pred-untrained {input.untrained}"
            " --out {output} --manifest {MANIFEST_PATH} --dataset {wildcards.dataset} --sequence {wildcards.sequence}"
        )


def report_inputs(runs):
    def inputs(wildcards):
        out = dict(evals=[], weights=[], caches=[], weak=[], weak_eval=[])
        for d in DATASETS:
            if not trainable(d):
                continue
            for run in runs:
                out["evals"] += [f"results/train/{d}/{run}/eval/{s}.json" for s in test_sequences(d)]
                out["weights"].append(f"results/train/{d}/{run}/weights.pt")  # the report reads steps and options
            out["caches"] += [results(d, s, "train_cache.h5") for s in test_sequences(d)]
            out["weak"] += [results(d, s, "weak_poses.txt") for s in test_sequences(d)]
            out["weak_eval"] += [results(d, s, "weak_poses_eval.json") for s in test_sequences(d)]
        return out

    return inputs


def run_dirs(runs):
    return " ".join(f"results/train/{d}/{r}" for d in DATASETS if trainable(d) for r in runs)


def external_args():
    ext = config.get("report", {}).get("external", {})
    return ("--external " + " ".join(f"{k}={v}" for k, v in ext.items())) if ext else ""


rule report:
    input:
        unpack(report_inputs([config["train"]["default_variant"]])),
    output:
        md="results/report.md",
        traj="results/report_trajectories.png",
        depth="results/report_depth.png",
    params:
        runs=run_dirs([config["train"]["default_variant"]]),
        external=external_args(),
        code=REPORT_CODE,
    log:
        "logs/report.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        logged(
            "{PY} -m train.report --out {output.md} --runs {params.runs} --caches {input.caches}"
            " --weak {input.weak} {params.external} --title 'Report ({config[train][default_variant]}, `snakemake all`)'"
            " --default-run {config[train][default_variant]}"
        )


rule ablation_report:
    input:
        unpack(report_inputs(ablation_runs())),
    output:
        md=f"{ABLATION_DIR}/report.md",
        traj=f"{ABLATION_DIR}/report_trajectories.png",
        depth=f"{ABLATION_DIR}/report_depth.png",
    params:
        runs=run_dirs(ablation_runs()),
        datasets=", ".join(TRAINED_DATASETS),
        external=external_args(),
        code=REPORT_CODE,
    log:
        f"logs/ablation/{ABLATION_NAME}/report.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        logged(
            "{PY} -m train.report --out {output.md} --runs {params.runs} --caches {input.caches}"
            " --weak {input.weak} {params.external} --title 'Ablation report ({params.datasets}, `snakemake ablation`)'"
            " --default-run {config[train][default_variant]} --ablation"
        )


rule ablation:
    input:
        f"{ABLATION_DIR}/report.md",
