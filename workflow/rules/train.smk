# Training of the depth and pose networks, inference on the test sequences, and their evaluation.
# Helpers are in common.smk.


rule train:
    input:
        unpack(train_inputs),
        setting=config["train"]["setting"],
    output:
        weights="results/train/{dataset}/{run}/weights.pt",
        options="results/train/{dataset}/{run}/options.yaml",
        log_csv="results/train/{dataset}/{run}/log.csv",
    params:
        py=PY,
        val=val_arg,
        flags=run_flags,
        out_dir=lambda wildcards: f"results/train/{wildcards.dataset}/{wildcards.run}",
        code=TRAIN_CODE,
    log:
        "logs/train/{dataset}/{run}.log",
    benchmark:
        "benchmarks/train/{dataset}/{run}.tsv"
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 2
    resources:
        mem_mb=4000,
        runtime=600,
        gpu=1 if config["train"]["gpu"] else 0,
    shell:
        logged(
            "{params.py:q} -m train.trainer --config {input.setting:q} {params.flags:q}"
            " --train-caches {input.train:q} {params.val:q} --threads {threads}"
            " --out-dir {params.out_dir:q}"
        )


rule predict:
    input:
        weights="results/train/{dataset}/{run}/weights.pt",
        cache="results/{dataset}/{sequence}/train_cache.h5",
    output:
        trained="results/train/{dataset}/{run}/predictions/{sequence}.npz",
        untrained="results/train/{dataset}/{run}/predictions_untrained/{sequence}.npz",
    params:
        py=PY,
        code=PREDICT_CODE,
    log:
        "logs/train/{dataset}/{run}/predict_{sequence}.log",
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 2
    resources:
        mem_mb=3000,
        runtime=30,
    shell:
        logged(
            "{params.py:q} -m train.evaluation.infer --weights {input.weights:q} --cache {input.cache:q} --out {output.trained:q} --threads {threads}"
            " && {params.py:q} -m train.evaluation.infer --weights {input.weights:q} --cache {input.cache:q} --out {output.untrained:q}"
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
        py=PY,
        manifest=MANIFEST_PATH,
        code=EVAL_CODE,
    log:
        "logs/train/{dataset}/{run}/evaluate_{sequence}.log",
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        logged(
            "{params.py:q} -m train.evaluation.evaluate --cache {input.cache:q} --pred {input.trained:q} --pred-untrained {input.untrained:q}"
            " --out {output:q} --manifest {params.manifest:q} --dataset {wildcards.dataset:q} --sequence {wildcards.sequence:q}"
        )


rule evaluate_split:
    input:
        weights="results/train/{dataset}/{run}/weights.pt",
        split=lambda wildcards: MANIFEST["datasets"][wildcards.dataset]["split_files"]["test"],
    output:
        "results/train/{dataset}/{run}/split_eval/{split}.json",
    params:
        py=PY,
        manifest=MANIFEST_PATH,
        code=SPLIT_EVAL_CODE,
        entry=dataset_entry,
    log:
        "logs/train/{dataset}/{run}/evaluate_split_{split}.log",
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 2
    resources:
        mem_mb=4000,
        runtime=30,
    shell:
        logged(
            "{params.py:q} -m train.evaluation.evaluate_depth_split --weights {input.weights:q} --manifest {params.manifest:q}"
            " --dataset {wildcards.dataset:q} --out {output:q} --threads {threads}"
        )


rule report:
    input:
        unpack(lambda wildcards: report_inputs(REPORTS[wildcards.report_dir]["runs"])(wildcards)),
    output:
        md="{report_dir}/report.md",
        traj="{report_dir}/report_trajectories.png",
        depth="{report_dir}/report_depth.png",
    wildcard_constraints:
        report_dir="|".join(re.escape(d) for d in REPORTS),
    params:
        py=PY,
        default_run=config["train"]["default_variant"],
        runs=lambda wildcards: run_dirs(REPORTS[wildcards.report_dir]["runs"]),
        title=lambda wildcards: REPORTS[wildcards.report_dir]["title"],
        ablation=lambda wildcards: "--ablation" if REPORTS[wildcards.report_dir]["ablation"] else "",
        external=external_args(),
        code=REPORT_CODE,
    log:
        "logs/{report_dir}/report.log",
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        logged(
            "{params.py:q} -m train.evaluation.report --out {output.md:q} --runs {params.runs:q} --caches {input.caches:q}"
            " --weak {input.weak:q} {params.external:q} --title {params.title:q}"
            " --default-run {params.default_run:q} {params.ablation:q}"
        )


rule ablation:
    input:
        f"{ABLATION_DIR}/report.md",
