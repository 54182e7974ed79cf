# Geometry: SIFT features, adjacent-frame matching verified by 8-point RANSAC, and the per-sequence summary.


def matching_conf():
    m = dict(config["matching"])
    return as_json(dict(snippet_length=m.pop("snippet_length"), matching=m, ransac=config["ransac"]))


rule extract_features:
    input:
        "results/{dataset}/{sequence}/sequence.json",
    output:
        "results/{dataset}/{sequence}/features.h5",
    params:
        conf=as_json(config["features"]),
        code=code_version("preprocess/features.py", "preprocess/h5io.py"),
    log:
        "logs/{dataset}/{sequence}/extract_features.log",
    benchmark:
        "benchmarks/{dataset}/{sequence}/extract_features.tsv"
    threads: 2
    resources:
        mem_mb=2000,
        runtime=120,
    shell:
        logged(
            "{PY} -m preprocess.features --manifest {MANIFEST_PATH} --dataset {wildcards.dataset}"
            " --sequence {wildcards.sequence} --out {output} --conf '{params.conf}' --threads {threads}"
        )


rule match_pairs:
    input:
        "results/{dataset}/{sequence}/features.h5",
    output:
        "results/{dataset}/{sequence}/matches.h5",
    params:
        conf=matching_conf(),
        code=code_version("preprocess/match_pairs.py", "preprocess/matching.py", "preprocess/ransac.py",
                          "preprocess/geometry.py", "preprocess/h5io.py"),
    log:
        "logs/{dataset}/{sequence}/match_pairs.log",
    benchmark:
        "benchmarks/{dataset}/{sequence}/match_pairs.tsv"
    threads: 2
    resources:
        mem_mb=3000,
        runtime=120,
    shell:
        logged(
            "{PY} -m preprocess.match_pairs --features {input} --out {output} --conf '{params.conf}'"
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
        pairs=config["summary"]["pairs_to_draw"],
        code=code_version("preprocess/summary.py"),
    log:
        "logs/{dataset}/{sequence}/matches_summary.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        logged(
            "{PY} -m preprocess.summary --manifest {MANIFEST_PATH} --dataset {wildcards.dataset}"
            " --sequence {wildcards.sequence} --features {input.features} --matches {input.matches}"
            " --tsv {output.tsv} --png {output.png} --pairs {params.pairs}"
        )
