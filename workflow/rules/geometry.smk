# Geometry: SIFT features, adjacent-frame matching verified by 8-point RANSAC, and the per-sequence summary.
# Helpers are in common.smk.


rule extract_features:
    input:
        "results/{dataset}/{sequence}/sequence.json",
    output:
        "results/{dataset}/{sequence}/{features}.h5",
    wildcard_constraints:
        features="features|features_stereo",  # the monocular camera, or the stereo partner (--stereo)
    params:
        py=PY,
        manifest=MANIFEST_PATH,
        conf=as_json(config["features"]),
        stereo=lambda wildcards: "--stereo" if wildcards.features == "features_stereo" else "",
        code=code_version("preprocess.stages.features"),
    log:
        "logs/{dataset}/{sequence}/extract_{features}.log",
    benchmark:
        "benchmarks/{dataset}/{sequence}/extract_{features}.tsv"
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 2
    resources:
        mem_mb=2000,
        runtime=120,
    shell:
        logged(
            "{params.py:q} -m preprocess.stages.features --manifest {params.manifest:q} --dataset {wildcards.dataset:q}"
            " --sequence {wildcards.sequence:q} --out {output:q} --conf {params.conf:q} --threads {threads}"
            " {params.stereo:q}"
        )


rule match_pairs:
    input:
        "results/{dataset}/{sequence}/features.h5",
    output:
        "results/{dataset}/{sequence}/matches.h5",
    params:
        py=PY,
        conf=matching_conf(),
        code=code_version("preprocess.stages.match_pairs"),
    log:
        "logs/{dataset}/{sequence}/match_pairs.log",
    benchmark:
        "benchmarks/{dataset}/{sequence}/match_pairs.tsv"
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 2
    resources:
        mem_mb=3000,
        runtime=120,
    shell:
        logged(
            "{params.py:q} -m preprocess.stages.match_pairs --features {input:q} --out {output:q} --conf {params.conf:q}"
            " --threads {threads}"
        )


rule matches_summary:
    input:
        matches="results/{dataset}/{sequence}/matches.h5",
        features="results/{dataset}/{sequence}/features.h5",
    output:
        tsv="results/{dataset}/{sequence}/matches_summary.tsv",
        png="results/{dataset}/{sequence}/matches_summary.png",
    params:
        py=PY,
        manifest=MANIFEST_PATH,
        conf=as_json(config["summary"]),
        code=code_version("preprocess.stages.summary"),
    log:
        "logs/{dataset}/{sequence}/matches_summary.log",
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        logged(
            "{params.py:q} -m preprocess.stages.summary --manifest {params.manifest:q} --dataset {wildcards.dataset:q}"
            " --sequence {wildcards.sequence:q} --features {input.features:q} --matches {input.matches:q}"
            " --tsv {output.tsv:q} --png {output.png:q} --conf {params.conf:q}"
        )
