# Data: render the embedded synthetic sequences, then check every sequence of the manifest.

SYNTH_ROOT_TO_NAME = {ds["root"]: name for name, ds in SYNTHETIC.items()}


def synthetic_conf(wildcards):
    return as_json(SYNTHETIC[SYNTH_ROOT_TO_NAME[wildcards.synroot]]["synthetic"])


def sequence_sources(wildcards):
    """Files a sequence's check depends on: the rendered data for synthetic sets; real data is read in place."""
    ds = MANIFEST["datasets"][wildcards.dataset]
    if ds["format"] == "synthetic":
        return [f"{ds['root']}/sequences/{wildcards.sequence}", f"{ds['root']}/poses/{wildcards.sequence}.txt"]
    return []


rule generate_synthetic:
    output:
        seq=directory("{synroot}/sequences/{sequence}"),
        poses="{synroot}/poses/{sequence}.txt",
    wildcard_constraints:
        synroot="|".join(re.escape(r) for r in SYNTH_ROOT_TO_NAME) or "(?!)",
    params:
        conf=synthetic_conf,
        code=code_version("preprocess/synthetic.py"),
    log:
        "logs/generate_synthetic/{synroot}/{sequence}.log",
    threads: 1
    resources:
        mem_mb=2000,
        runtime=60,
    shell:
        logged(
            "{PY} -m preprocess.synthetic --root {wildcards.synroot} --sequence {wildcards.sequence}"
            " --conf '{params.conf}'"
        )


rule synthetic_preview:
    input:
        lambda wc: f"{wc.synroot}/sequences/{SYNTHETIC[SYNTH_ROOT_TO_NAME[wc.synroot]]['sequences'][0]}",
    output:
        "{synroot}/preview.png",
    wildcard_constraints:
        synroot="|".join(re.escape(r) for r in SYNTH_ROOT_TO_NAME) or "(?!)",
    params:
        seq=lambda wc: SYNTHETIC[SYNTH_ROOT_TO_NAME[wc.synroot]]["sequences"][0],
    log:
        "logs/synthetic_preview/{synroot}.log",
    threads: 1
    resources:
        mem_mb=500,
        runtime=5,
    shell:
        logged(
            "{PY} -c 'from preprocess.synthetic import write_preview; "
            "write_preview(\"{output}\", \"{wildcards.synroot}\", \"{params.seq}\")'"
        )


rule validate_sequence:
    input:
        sequence_sources,
    output:
        "results/{dataset}/{sequence}/sequence.json",
    params:
        entry=dataset_entry,
        code=code_version("preprocess/validate.py", "preprocess/datasets.py", "preprocess/kitti.py"),
    log:
        "logs/{dataset}/{sequence}/validate_sequence.log",
    threads: 1
    resources:
        mem_mb=1000,
        runtime=10,
    shell:
        logged(
            "{PY} -m preprocess.validate --manifest {MANIFEST_PATH} --dataset {wildcards.dataset}"
            " --sequence {wildcards.sequence} --out {output}"
        )
