# Training of the depth and pose networks, inference on the test sequences, and their evaluation.
# Helpers are in common.smk.


rule train:
    input:
        unpack(train_inputs),
        setting=config["train"]["setting"],
    output:
        weights="results/{tree}/{dataset}/{run}/weights.pt",
        options="results/{tree}/{dataset}/{run}/options.yaml",
        log_csv="results/{tree}/{dataset}/{run}/log.csv",
    params:
        py=PY,
        val=val_arg,
        flags=run_flags,
        out_dir=lambda wildcards: f"results/{wildcards.tree}/{wildcards.dataset}/{wildcards.run}",
        code=TRAIN_CODE,
    log:
        "logs/{tree}/{dataset}/{run}.log",
    benchmark:
        "benchmarks/{tree}/{dataset}/{run}.tsv"
    conda:
        "../envs/deepmatchvo.yaml"
    threads: train_threads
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
        weights="results/{tree}/{dataset}/{run}/weights.pt",
        cache="results/{dataset}/{sequence}/train_cache.h5",
    output:
        trained="results/{tree}/{dataset}/{run}/predictions/{sequence}.npz",
        untrained="results/{tree}/{dataset}/{run}/predictions_untrained/{sequence}.npz",
    params:
        py=PY,
        code=PREDICT_CODE,
    log:
        "logs/{tree}/{dataset}/{run}/predict_{sequence}.log",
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
        trained="results/{tree}/{dataset}/{run}/predictions/{sequence}.npz",
        untrained="results/{tree}/{dataset}/{run}/predictions_untrained/{sequence}.npz",
    output:
        "results/{tree}/{dataset}/{run}/eval/{sequence}.json",
    params:
        py=PY,
        manifest=MANIFEST_PATH,
        code=EVAL_CODE,
    log:
        "logs/{tree}/{dataset}/{run}/evaluate_{sequence}.log",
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
        weights="results/{tree}/{dataset}/{run}/weights.pt",
        split=lambda wildcards: MANIFEST["datasets"][wildcards.dataset]["split_files"]["test"],
    output:
        "results/{tree}/{dataset}/{run}/split_eval/{split}.json",
    params:
        py=PY,
        manifest=MANIFEST_PATH,
        code=SPLIT_EVAL_CODE,
        entry=dataset_entry,
    log:
        "logs/{tree}/{dataset}/{run}/evaluate_split_{split}.log",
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


rule predict_validation:
    input:
        weights="results/{tree}/{dataset}/{run}/weights.pt",
        cache=validation_cache,
    output:
        "results/{tree}/{dataset}/{run}/validation/predictions/{sequence}.npz",
    params:
        py=PY,
        code=PREDICT_CODE,
    log:
        "logs/{tree}/{dataset}/{run}/predict_validation_{sequence}.log",
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 2
    resources:
        mem_mb=3000,
        runtime=30,
    shell:
        logged(
            "{params.py:q} -m train.evaluation.infer --weights {input.weights:q} --cache {input.cache:q} --out {output:q} --threads {threads}"
        )


rule evaluate_validation:
    input:
        cache=validation_cache,
        trained="results/{tree}/{dataset}/{run}/validation/predictions/{sequence}.npz",
    output:
        "results/{tree}/{dataset}/{run}/validation/eval/{sequence}.json",
    params:
        py=PY,
        manifest=MANIFEST_PATH,
        code=EVAL_CODE,
    log:
        "logs/{tree}/{dataset}/{run}/evaluate_validation_{sequence}.log",
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        logged(
            "{params.py:q} -m train.evaluation.evaluate --cache {input.cache:q} --pred {input.trained:q}"
            " --out {output:q} --manifest {params.manifest:q} --dataset {wildcards.dataset:q} --sequence {wildcards.sequence:q}"
        )


checkpoint choose_setting:
    input:
        unpack(choice_inputs),
    output:
        f"{ABLATION_DIR}/choices/{{variant}}.json",
    params:
        py=PY,
        metric=ABLATION["selection_metric"],
        candidates=choice_flags,
        code=CHOOSE_CODE,
    log:
        f"logs/{ABLATION_DIR}/choose_{{variant}}.log",
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=5,
    shell:
        logged(
            "{params.py:q} -m train.evaluation.choose_setting --variant {wildcards.variant:q} --metric {params.metric:q}"
            " {params.candidates:q} --out {output:q}"
        )


rule report:
    input:
        unpack(lambda wildcards: report_inputs([config["train"]["default_variant"]], "train")),
    output:
        md="results/report.md",
        traj="results/report_trajectories.png",
        depth="results/report_depth.png",
    params:
        py=PY,
        default_run=config["train"]["default_variant"],
        inputs=report_flags,
        title=f"Report ({config['train']['default_variant']}, `snakemake all`)",
        external=external_args(),
        code=REPORT_CODE,
    log:
        "logs/results/report.log",
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        logged(
            "{params.py:q} -m train.evaluation.report --out {output.md:q} {params.inputs:q} {params.external:q}"
            " --title {params.title:q} --default-run {params.default_run:q}"
        )


rule ablation_report:
    input:
        unpack(ablation_report_inputs),
    output:
        md=f"{ABLATION_DIR}/report.md",
        traj=f"{ABLATION_DIR}/report_trajectories.png",
        depth=f"{ABLATION_DIR}/report_depth.png",
    params:
        py=PY,
        default_run=config["train"]["default_variant"],
        inputs=report_flags,
        title=f"Ablation report ({', '.join(TRAINED_DATASETS)}, `snakemake ablation`)",
        external=external_args(),
        code=REPORT_CODE,
    log:
        f"logs/{ABLATION_DIR}/report.log",
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=10,
    shell:
        logged(
            "{params.py:q} -m train.evaluation.report --out {output.md:q} {params.inputs:q} {params.external:q}"
            " --title {params.title:q} --default-run {params.default_run:q}"
        )


rule ablation:
    input:
        f"{ABLATION_DIR}/report.md",
