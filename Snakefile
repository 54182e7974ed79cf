# DeepMatchVO geometric preprocessing and training workflow.
#   snakemake --cores 2 all                               # the embedded default dataset
#   snakemake --cores 2 all --config manifest=PATH        # another data manifest
# Rules live in workflow/rules/*.smk; settings in workflow/config.yaml (schema in preprocess/schemas/).
import re

from snakemake.utils import min_version

min_version("9.0")


configfile: "workflow/config.yaml"


include: "workflow/rules/common.smk"


wildcard_constraints:
    dataset="|".join(re.escape(d) for d in DATASETS),
    sequence="[A-Za-z0-9][A-Za-z0-9_.-]*",
    run=f"({VARIANT_NAMES})(@[a-z_]+=[0-9.eE+-]+)*",
    tree="|".join(re.escape(t) for t in TREES),
    variant=VARIANT_NAMES,


include: "workflow/rules/data.smk"
include: "workflow/rules/geometry.smk"
include: "workflow/rules/poses.smk"
include: "workflow/rules/train.smk"


localrules:
    all,
    ablation,
    colmap_models,


rule all:
    default_target: True
    input:
        synthetic_previews(),
        [results(d, s, "sequence.json") for d, s in SEQUENCES],
        [results(d, s, "features.h5") for d, s in SEQUENCES],
        [results(d, s, "matches.h5") for d, s in SEQUENCES],
        [results(d, s, "matches_summary.tsv") for d, s in SEQUENCES],
        [results(d, s, "matches_summary.png") for d, s in SEQUENCES],
        [results(d, s, f) for d, s in SEQUENCES for f in ("weak_poses.txt", "weak_poses_eval.json", "weak_poses.png")],
        [results(d, s, "train_cache.h5") for d, s in SEQUENCES],
        trained_evaluations(config["train"]["default_variant"]),
        ["results/report.md"] if any(trainable(d) for d in DATASETS) else [],


rule colmap_models:
    input:
        [results(d, s, "colmap") for d, s in SEQUENCES],
