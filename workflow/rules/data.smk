# Data: render the embedded synthetic sequences, then check every sequence of the manifest.
# Helpers are in common.smk.


rule generate_synthetic:
    output:
        seq=directory("{synroot}/sequences/{sequence}"),
        poses="{synroot}/poses/{sequence}.txt",
    wildcard_constraints:
        synroot="|".join(re.escape(r) for r in SYNTH_ROOT_TO_NAME) or "(?!)",
    params:
        py=PY,
        conf=synthetic_conf,
        code=code_version("preprocess.data.synthetic"),
    log:
        "logs/generate_synthetic{synroot}/{sequence}.log"  # synroot is absolute: no double slash,
    benchmark:
        "benchmarks/generate_synthetic{synroot}/{sequence}.tsv"
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=2000,
        runtime=60,
    shell:
        logged(
            "{params.py:q} -m preprocess.data.synthetic --root {wildcards.synroot:q} --sequence {wildcards.sequence:q}"
            " --conf {params.conf:q}"
        )


rule synthetic_preview:
    input:
        lambda wc: f"{wc.synroot}/sequences/{SYNTHETIC[SYNTH_ROOT_TO_NAME[wc.synroot]]['sequences'][0]}",
    output:
        "{synroot}/preview.png",
    wildcard_constraints:
        synroot="|".join(re.escape(r) for r in SYNTH_ROOT_TO_NAME) or "(?!)",
    params:
        py=PY,
        seq=lambda wc: SYNTHETIC[SYNTH_ROOT_TO_NAME[wc.synroot]]["sequences"][0],
    log:
        "logs/synthetic_preview{synroot}.log",
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        logged(
            "{params.py:q} -m preprocess.data.synthetic --root {wildcards.synroot:q} --sequence {params.seq:q}"
            " --preview {output:q} --preview-only"
        )


rule validate_sequence:
    input:
        sequence_sources,
    output:
        "results/{dataset}/{sequence}/sequence.json",
    params:
        py=PY,
        manifest=MANIFEST_PATH,
        entry=dataset_entry,
        frames=input_stamp,
        code=code_version("preprocess.stages.validate"),
    log:
        "logs/{dataset}/{sequence}/validate_sequence.log",
    conda:
        "../envs/deepmatchvo.yaml"
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        logged(
            "{params.py:q} -m preprocess.stages.validate --manifest {params.manifest:q} --dataset {wildcards.dataset:q}"
            " --sequence {wildcards.sequence:q} --out {output:q}"
        )
