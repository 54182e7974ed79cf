# Shared helpers: config and manifest validation, sequence lists, code versions.
import hashlib
import json
import re
import sys
from pathlib import Path

from snakemake.exceptions import WorkflowError
from snakemake.utils import validate

from preprocess.errors import DataError
from preprocess.manifest import load_manifest

validate(config, schema="../schemas/config.schema.yaml")

try:
    MANIFEST = load_manifest(config["manifest"])
except DataError as err:
    raise WorkflowError(str(err)) from None

MANIFEST_PATH = str(Path(config["manifest"]).resolve())
PY = sys.executable
REPO = Path(workflow.basedir)

_unknown = [d for d in config.get("datasets") or [] if d not in MANIFEST["datasets"]]
if _unknown:
    raise WorkflowError(f"config datasets: {_unknown} not in {config['manifest']}")
DATASETS = config.get("datasets") or list(MANIFEST["datasets"])
SEQUENCES = [(d, s) for d in DATASETS for s in MANIFEST["datasets"][d]["sequences"]]
SYNTHETIC = {d: MANIFEST["datasets"][d] for d in DATASETS if MANIFEST["datasets"][d]["format"] == "synthetic"}


wildcard_constraints:
    dataset="|".join(re.escape(d) for d in DATASETS),
    sequence="[A-Za-z0-9_.-]+",


def results(dataset, sequence, name):
    return f"results/{dataset}/{sequence}/{name}"


def code_version(*files):
    """Hash of source files, used in params: editing the code of a stage reruns that stage and what follows."""
    h = hashlib.sha256()
    for f in files:
        h.update((REPO / f).read_bytes())
    return h.hexdigest()[:16]


def logged(command):
    """Shell command writing stdout and stderr to the rule's log; on failure the log's tail (the error line that
    names the file and the problem) is also printed to the terminal."""
    return f"({command}) > {{log}} 2>&1 || {{{{ tail -n 5 {{log}} >&2; exit 1; }}}}"


def as_json(obj):
    return json.dumps(obj, sort_keys=True, separators=(",", ":"))


def dataset_entry(wildcards):
    """The manifest entry of a dataset, as JSON: a change to it reruns that dataset's jobs."""
    return as_json(MANIFEST["datasets"][wildcards.dataset])


def synthetic_previews():
    return [f"{ds['root']}/preview.png" for ds in SYNTHETIC.values()]
