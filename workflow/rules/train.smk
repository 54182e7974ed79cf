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


def trained_evaluations(variant):
    return [f"results/train/{d}/{variant}/eval/{s}.json" for d in DATASETS if trainable(d) for s in test_sequences(d)]


TRAIN_CODE = code_version(*sorted(str(p.relative_to(REPO)) for p in (REPO / "train").rglob("*.py")))


rule train:
    input:
        unpack(train_inputs),
        setting=config["train"]["setting"],
    output:
        weights="results/train/{dataset}/{variant}/weights.pt",
        options="results/train/{dataset}/{variant}/options.yaml",
        log_csv="results/train/{dataset}/{variant}/log.csv",
    wildcard_constraints:
        variant="|".join(config["train"]["variants"]),
    params:
        val=val_arg,
        code=TRAIN_CODE,
    log:
        "logs/train/{dataset}/{variant}.log",
    benchmark:
        "benchmarks/train/{dataset}/{variant}.tsv"
    threads: 2
    resources:
        mem_mb=4000,
        runtime=600,
        gpu=1 if config["train"]["gpu"] else 0,
    shell:
        logged(
            "{PY} -m train.trainer --config {input.setting} --variant {wildcards.variant}"
            " --train-caches {input.train} {params.val} --threads {threads}"
            " --out-dir results/train/{wildcards.dataset}/{wildcards.variant}"
        )


rule predict:
    input:
        weights="results/train/{dataset}/{variant}/weights.pt",
        cache="results/{dataset}/{sequence}/train_cache.h5",
    output:
        trained="results/train/{dataset}/{variant}/predictions/{sequence}.npz",
        untrained="results/train/{dataset}/{variant}/predictions_untrained/{sequence}.npz",
    params:
        code=TRAIN_CODE,
    log:
        "logs/train/{dataset}/{variant}/predict_{sequence}.log",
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
        trained="results/train/{dataset}/{variant}/predictions/{sequence}.npz",
        untrained="results/train/{dataset}/{variant}/predictions_untrained/{sequence}.npz",
    output:
        "results/train/{dataset}/{variant}/eval/{sequence}.json",
    params:
        code=TRAIN_CODE,
    log:
        "logs/train/{dataset}/{variant}/evaluate_{sequence}.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        logged(
            "{PY} -m train.evaluate --cache {input.cache} --pred {input.trained} --pred-untrained {input.untrained}"
            " --out {output}"
        )
