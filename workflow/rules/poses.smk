# Weak poses (EPnP + RANSAC) and the per-sequence training cache.
# Helpers are in common.smk.


rule weak_poses:
    input:
        unpack(weak_pose_inputs),
    output:
        h5="results/{dataset}/{sequence}/weak_poses.h5",
        txt="results/{dataset}/{sequence}/weak_poses.txt",
        json="results/{dataset}/{sequence}/weak_poses_eval.json",
        png="results/{dataset}/{sequence}/weak_poses.png",
    params:
        py=PY,
        manifest=MANIFEST_PATH,
        conf=weak_pose_conf,
        stereo=stereo_features_arg,
        code=code_version("preprocess.stages.weak_poses"),
    log:
        "logs/{dataset}/{sequence}/weak_poses.log",
    benchmark:
        "benchmarks/{dataset}/{sequence}/weak_poses.tsv"
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=60,
    shell:
        logged(
            "{params.py:q} -m preprocess.stages.weak_poses --manifest {params.manifest:q} --dataset {wildcards.dataset:q}"
            " --sequence {wildcards.sequence:q} --features {input.features:q} --matches {input.matches:q} {params.stereo:q}"
            " --out {output.h5:q} --txt {output.txt:q} --eval-json {output.json:q} --eval-png {output.png:q}"
            " --conf {params.conf:q}"
        )


rule colmap_model:
    """The mono VO's keyframes, points and observations as a COLMAP model (preprocess.stages.colmap_model),
    whatever the sequence's weak-pose source: `snakemake --cores 2 colmap_models`."""
    input:
        features="results/{dataset}/{sequence}/features.h5",
        matches="results/{dataset}/{sequence}/matches.h5",
    output:
        directory("results/{dataset}/{sequence}/colmap"),
    params:
        py=PY,
        manifest=MANIFEST_PATH,
        conf=as_json(config["weak_poses"]),
        code=code_version("preprocess.stages.colmap_model"),
    log:
        "logs/{dataset}/{sequence}/colmap_model.log",
    benchmark:
        "benchmarks/{dataset}/{sequence}/colmap_model.tsv"
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=60,
    shell:
        logged(
            "{params.py:q} -m preprocess.stages.colmap_model --manifest {params.manifest:q} --dataset {wildcards.dataset:q}"
            " --sequence {wildcards.sequence:q} --features {input.features:q} --matches {input.matches:q}"
            " --out {output:q} --conf {params.conf:q}"
        )


rule build_cache:
    input:
        features="results/{dataset}/{sequence}/features.h5",
        matches="results/{dataset}/{sequence}/matches.h5",
        weak="results/{dataset}/{sequence}/weak_poses.h5",
        static=static_frames_file,
    output:
        "results/{dataset}/{sequence}/train_cache.h5",
    params:
        py=PY,
        manifest=MANIFEST_PATH,
        conf=cache_conf,
        code=code_version("preprocess.stages.build_cache"),
    log:
        "logs/{dataset}/{sequence}/build_cache.log",
    benchmark:
        "benchmarks/{dataset}/{sequence}/build_cache.tsv"
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    shell:
        logged(
            "{params.py:q} -m preprocess.stages.build_cache --manifest {params.manifest:q} --dataset {wildcards.dataset:q}"
            " --sequence {wildcards.sequence:q} --features {input.features:q} --matches {input.matches:q}"
            " --weak-poses {input.weak:q} --out {output:q}"
            " --conf {params.conf:q}"
        )
