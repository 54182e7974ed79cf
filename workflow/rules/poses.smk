# Weak poses (EPnP + RANSAC) and the per-sequence training cache.


def weak_pose_source(dataset):
    """The manifest's weak_pose_source, else stereo where a stereo camera is given, else None (the module picks
    depth where ground-truth depth exists, else mono)."""
    ds = MANIFEST["datasets"][dataset]
    return ds.get("weak_pose_source") or ("stereo" if ds.get("stereo_camera") else None)


def weak_pose_inputs(wildcards):
    base = f"results/{wildcards.dataset}/{wildcards.sequence}"
    inputs = dict(features=f"{base}/features.h5", matches=f"{base}/matches.h5")
    if weak_pose_source(wildcards.dataset) == "stereo":
        inputs["stereo"] = f"{base}/features_stereo.h5"
    return inputs


def weak_pose_conf(wildcards):
    return as_json(dict(config["weak_poses"], source=weak_pose_source(wildcards.dataset)))


def stereo_features_arg(wildcards, input):
    return f"--stereo-features {input.stereo}" if "stereo" in input.keys() else ""


rule extract_stereo_features:
    input:
        "results/{dataset}/{sequence}/sequence.json",
    output:
        "results/{dataset}/{sequence}/features_stereo.h5",
    params:
        conf=as_json(config["features"]),
        code=code_version("preprocess/features.py", "preprocess/h5io.py"),
    log:
        "logs/{dataset}/{sequence}/extract_stereo_features.log",
    benchmark:
        "benchmarks/{dataset}/{sequence}/extract_stereo_features.tsv"
    threads: 2
    resources:
        mem_mb=2000,
        runtime=120,
    shell:
        logged(
            "{PY} -m preprocess.features --manifest {MANIFEST_PATH} --dataset {wildcards.dataset}"
            " --sequence {wildcards.sequence} --out {output} --conf '{params.conf}' --threads {threads} --stereo"
        )


rule weak_poses:
    input:
        unpack(weak_pose_inputs),
    output:
        h5="results/{dataset}/{sequence}/weak_poses.h5",
        txt="results/{dataset}/{sequence}/weak_poses.txt",
        json="results/{dataset}/{sequence}/weak_poses_eval.json",
        png="results/{dataset}/{sequence}/weak_poses.png",
    params:
        conf=weak_pose_conf,
        stereo=stereo_features_arg,
        code=code_version("preprocess/weak_poses.py", "preprocess/stereo.py", "preprocess/trajectory.py",
                          "preprocess/geometry.py", "preprocess/h5io.py"),
    log:
        "logs/{dataset}/{sequence}/weak_poses.log",
    benchmark:
        "benchmarks/{dataset}/{sequence}/weak_poses.tsv"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=60,
    shell:
        logged(
            "{PY} -m preprocess.weak_poses --manifest {MANIFEST_PATH} --dataset {wildcards.dataset}"
            " --sequence {wildcards.sequence} --features {input.features} --matches {input.matches} {params.stereo}"
            " --out {output.h5} --txt {output.txt} --eval-json {output.json} --eval-png {output.png}"
            " --conf '{params.conf}'"
        )


rule build_cache:
    input:
        features="results/{dataset}/{sequence}/features.h5",
        matches="results/{dataset}/{sequence}/matches.h5",
        weak="results/{dataset}/{sequence}/weak_poses.h5",
    output:
        "results/{dataset}/{sequence}/train_cache.h5",
    params:
        conf=as_json(dict(config["cache"], snippet_length=config["matching"]["snippet_length"])),
        code=code_version("preprocess/build_cache.py", "preprocess/h5io.py"),
    log:
        "logs/{dataset}/{sequence}/build_cache.log",
    benchmark:
        "benchmarks/{dataset}/{sequence}/build_cache.tsv"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=30,
    shell:
        logged(
            "{PY} -m preprocess.build_cache --manifest {MANIFEST_PATH} --dataset {wildcards.dataset}"
            " --sequence {wildcards.sequence} --features {input.features} --matches {input.matches}"
            " --weak-poses {input.weak} --out {output}"
            " --conf '{params.conf}'"
        )
