"""The package layout: code versions derived from the import graph, imports that point down the layers only, and
the schemas shipped as package data (a non-editable install validates the default manifest)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys

import pytest
from helpers import REPO, make_odometry, odom_entry

from preprocess.utils.code_version import code_version, import_closure, module_file

STAGES = [
    "preprocess.stages.features",
    "preprocess.stages.match_pairs",
    "preprocess.stages.weak_poses",
    "preprocess.stages.build_cache",
    "preprocess.stages.validate",
    "preprocess.stages.summary",
    "preprocess.data.synthetic",
    "train.trainer",
    "train.evaluation.infer",
    "train.evaluation.evaluate",
    "train.evaluation.report",
]


def _all_modules(root=REPO):
    out = []
    for pkg in ("preprocess", "train"):
        for p in sorted((root / pkg).rglob("*.py")):
            rel = p.relative_to(root).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            out.append(".".join(parts))
    return out


@pytest.fixture
def tree(tmp_path):
    """A copy of the project packages to edit."""
    for pkg in ("preprocess", "train"):
        shutil.copytree(REPO / pkg, tmp_path / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path


def _versions(root):
    return {m: code_version(m, root=root) for m in STAGES}


def _edit(root, module):
    f = module_file(module, root)
    f.write_text(f.read_text() + "\n# edited\n")


@pytest.mark.parametrize(
    "edited, changed",
    [
        # a reader: every stage that loads a sequence, not matching (it reads features.h5 only)
        (
            "preprocess.data.kitti",
            {
                "preprocess.stages.features",
                "preprocess.stages.weak_poses",
                "preprocess.stages.build_cache",
                "preprocess.stages.validate",
                "preprocess.stages.summary",
                "preprocess.data.synthetic",
                "train.evaluation.evaluate",
                "train.evaluation.report",
            },
        ),
        ("preprocess.geometry.ransac", {"preprocess.stages.match_pairs", "preprocess.stages.weak_poses"}),
        ("train.evaluation.report", {"train.evaluation.report"}),
        ("train.losses", {"train.trainer", "train.evaluation.infer"}),
    ],
)
def test_editing_a_module_changes_exactly_the_versions_of_its_importers(tree, edited, changed):
    before = _versions(tree)
    _edit(tree, edited)
    after = _versions(tree)
    assert {m for m in STAGES if before[m] != after[m]} == changed


def test_an_import_inside_a_function_counts(tree):
    f = module_file("preprocess.stages.summary", tree)
    assert "preprocess.geometry.ransac" not in import_closure("preprocess.stages.summary", root=tree)
    f.write_text(f.read_text() + "\n\ndef _late():\n    from preprocess.geometry import ransac  # noqa: F401\n")
    assert "preprocess.geometry.ransac" in import_closure("preprocess.stages.summary", root=tree)


@pytest.mark.parametrize("module", STAGES)
def test_closure_holds_every_project_module_python_imports(module):
    """Independent reference: the project modules in sys.modules after importing the module in a fresh
    interpreter must all be in the static closure (which may hold more: imports inside functions)."""
    code = (
        f"import sys, json; import {module}; "
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('preprocess', 'train'))))"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0, r.stderr
    loaded = set(json.loads(r.stdout))
    assert loaded <= set(import_closure(module)), loaded - set(import_closure(module))


LAYERS = {
    "preprocess.utils": 0,
    "preprocess.data": 1,
    "preprocess.geometry": 1,
    "preprocess.vo": 1.5,
    "preprocess.stages": 2,
    "preprocess.defaults": 3,
    "train": 2,
    "train.evaluation": 3,
}


def _layer(module):
    best = max((k for k in LAYERS if module == k or module.startswith(k + ".")), key=len, default=None)
    return best, LAYERS.get(best)


def test_imports_point_down_the_layers():
    """utils < data, geometry < vo < stages, train < train.evaluation; no stage imports another stage; the
    training code never imports the stages or its evaluation package."""
    from preprocess.utils.code_version import _direct_imports

    bad = []
    for m in _all_modules():
        if module_file(m).name == "__init__.py":
            continue  # the packages' docstrings
        name, layer = _layer(m)
        for dep in _direct_imports(m, REPO):
            dname, dlayer = _layer(dep)
            if dname is None:
                continue
            stage_to_stage = dname == name == "preprocess.stages"
            if dlayer > layer or stage_to_stage or (name == "train" and dname == "preprocess.stages"):
                bad.append(f"{m} -> {dep}")
    assert not bad, bad


def _import_cycles(root):
    """The strongly connected components (Tarjan) of more than one module, or a module importing itself, of the
    project's import graph, imports inside functions included (``_direct_imports``' line scan)."""
    from preprocess.utils.code_version import _direct_imports

    graph = {m: [d for d in _direct_imports(m, root)] for m in _all_modules(root)}
    index, low, stack, on_stack, out = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, []):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1 or v in graph.get(v, []):
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def test_no_import_cycle_in_the_packages(tree):
    """No circle of imports among the project's modules, imports inside functions included; and the check
    finds one that an import inside a function closes (the reader record importing the dispatcher)."""
    assert _import_cycles(REPO) == []
    f = module_file("preprocess.data.sequence", tree)
    f.write_text(f.read_text() + "\n\ndef _f():\n    from preprocess.data.datasets import load_sequence\n")
    cycles = _import_cycles(tree)
    assert any({"preprocess.data.sequence", "preprocess.data.datasets"} <= set(c) for c in cycles), cycles


def test_stage_records_its_derived_code_version(tmp_path):
    import h5py
    import yaml

    from preprocess.stages import features

    root = make_odometry(tmp_path / "odom", n=3)
    man = tmp_path / "m.yaml"
    man.write_text(yaml.safe_dump({"datasets": {"o": odom_entry(root)}}))
    features.main({"nfeatures": 50}, man, "o", "00", tmp_path / "features.h5")
    with h5py.File(tmp_path / "features.h5", "r") as f:
        assert f.attrs["code_version"] == code_version("preprocess.stages.features")


@pytest.mark.slow
def test_non_editable_install_validates_the_default_manifest(tmp_path):
    src = tmp_path / "src"
    src.mkdir()
    for f in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / f, src / f)
    for pkg in ("preprocess", "train"):
        shutil.copytree(REPO / pkg, src / pkg, ignore=shutil.ignore_patterns("__pycache__"))
    site = tmp_path / "site"
    r = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target", str(site), str(src)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    shutil.rmtree(src)  # nothing of the source tree is left to read
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); import preprocess; "
        "from preprocess.data.manifest import load_manifest, SCHEMA_PATH; "
        "assert preprocess.__file__.startswith(sys.argv[1]), preprocess.__file__; "
        "m = load_manifest(sys.argv[2]); print(SCHEMA_PATH, sorted(m['datasets']))"
    )
    run = tmp_path / "elsewhere"
    run.mkdir()
    r = subprocess.run(
        [sys.executable, "-I", "-c", code, str(site), str(REPO / "data_manifest.yaml")],
        capture_output=True,
        text=True,
        cwd=run,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert str(site) in r.stdout and "synthetic" in r.stdout
    assert (site / "preprocess" / "schemas" / "config.schema.yaml").is_file()


def test_merge_conf_is_deep_and_rejects_unknown_settings():
    from preprocess.utils.conf import merge_conf

    defaults = dict(a=1, sub=dict(x=1, y=2))
    assert merge_conf(defaults, dict(sub=dict(y=5))) == dict(a=1, sub=dict(x=1, y=5))
    assert defaults == dict(a=1, sub=dict(x=1, y=2))  # not modified
    with pytest.raises(ValueError, match=r"weak_poses.sub: unknown setting 'z'"):
        merge_conf(defaults, dict(sub=dict(z=0)), "weak_poses")


@pytest.mark.parametrize(
    "dataset, sequence, message",
    [
        ("nope", "00", "no dataset 'nope' in the manifest (it has: o)"),
        ("o", "99", "datasets.o: no sequence '99' (it has: 00)"),
    ],
)
def test_every_stage_names_an_unknown_dataset_or_sequence(tmp_path, dataset, sequence, message):
    import yaml

    root = make_odometry(tmp_path / "odom", n=3)
    man = tmp_path / "m.yaml"
    man.write_text(yaml.safe_dump({"datasets": {"o": odom_entry(root)}}))
    args = ["--manifest", str(man), "--dataset", dataset, "--sequence", sequence]
    for stage, extra in [
        ("validate", ["--out", "s.json"]),
        ("features", ["--out", "f.h5"]),
        ("build_cache", ["--features", "f", "--matches", "m", "--weak-poses", "w", "--out", "c.h5"]),
        ("weak_poses", ["--features", "f", "--matches", "m", "--out", "w.h5", "--txt", "w.txt"]),
        ("summary", ["--features", "f", "--matches", "m", "--tsv", "s.tsv", "--png", "s.png"]),
    ]:
        extra = [e if e.startswith("--") else f"results/{e}" for e in extra]  # stages write inside results/
        r = subprocess.run(
            [sys.executable, "-m", f"preprocess.stages.{stage}", *args, *extra],
            capture_output=True,
            text=True,
            cwd=tmp_path,
        )
        assert r.returncode == 2 and f"{man}: {message}" in r.stderr, (stage, r.stderr[-500:])


def test_workflow_config_holds_no_copy_of_a_default_and_the_schema_accepts_every_default():
    """The stages' defaults live in their modules only: workflow/config.yaml's preprocessing sections are empty
    (overrides only), and every default (``python -m preprocess.defaults``) is a key the config schema accepts."""
    import jsonschema
    import yaml

    from preprocess.defaults import all_defaults

    cfg = yaml.safe_load((REPO / "workflow" / "config.yaml").read_text())
    defaults = all_defaults()
    assert all(cfg[section] == {} for section in defaults), {k: cfg[k] for k in defaults}
    schema = yaml.safe_load((REPO / "preprocess" / "schemas" / "config.schema.yaml").read_text())
    jsonschema.validate(dict(cfg, **defaults), schema)  # additionalProperties false: an unknown key would fail


def test_variant_names_have_one_source():
    import yaml

    from train.options import VARIANTS

    schema = yaml.safe_load((REPO / "preprocess" / "schemas" / "config.schema.yaml").read_text())
    train = schema["properties"]["train"]["properties"]
    assert train["default_variant"]["enum"] == list(VARIANTS)
    assert train["variants"]["items"]["enum"] == list(VARIANTS)


def _imports_of(nodes):
    return sorted(
        (type(n).__name__, getattr(n, "module", "") or "", getattr(n, "level", 0), tuple(a.name for a in n.names))
        for n in nodes
    )


def test_import_statements_equal_a_full_parse_of_every_module():
    """Independent reference: ``ast.walk`` over the whole parsed module finds exactly the import statements that
    the line scan of ``import_statements`` parses, in every project module, bench and test script; and the scan
    handles the forms a full parse does (bracketed and backslash continuations, indented imports, a docstring
    line that starts with ``from``)."""
    import ast

    from preprocess.utils.code_version import import_statements

    files = [module_file(m) for m in _all_modules()] + sorted((REPO / "bench").glob("*.py"))
    files += sorted((REPO / "tests").glob("*.py"))
    for path in files:
        src = path.read_text()
        full = [n for n in ast.walk(ast.parse(src)) if isinstance(n, (ast.Import, ast.ImportFrom))]
        assert _imports_of(import_statements(src)) == _imports_of(full), path
    tricky = (
        '"""Doc.\n\nfrom the first frame on, import what it needs\n"""\n'
        "from a import (\n    b,  # one\n    c,\n)\n"
        "import d, \\\n    e\n"
        "def f():\n    if True:\n        from .g import h as i\n"
        "class K:\n    import j.k\n"
    )
    assert _imports_of(import_statements(tricky)) == _imports_of(
        n for n in ast.walk(ast.parse(tricky)) if isinstance(n, (ast.Import, ast.ImportFrom))
    )
    assert len(list(import_statements(tricky))) == 4


def test_no_dates_or_sessions_in_the_code():
    """Code, comments, docstrings and config headers give the reason, not the history: no calendar date and no
    "session" in preprocess/, train/, workflow/ or the Snakefile (KITTI raw's own timestamps and drive names
    excepted: they are data formats)."""
    import re

    date = re.compile(r"\b20\d\d-[01]\d-[0-3]\d\b")
    allowed = re.compile(r"2011_09_\d\d|2011-09-26 13:02")  # KITTI raw drive names and timestamp format
    found = []
    files = [REPO / "Snakefile"] + [
        p
        for folder in ("preprocess", "train", "workflow")
        for p in sorted((REPO / folder).rglob("*"))
        if p.suffix in (".py", ".smk", ".yaml", ".sh") and "__pycache__" not in p.parts
    ]
    for p in files:
        for n, line in enumerate(p.read_text().splitlines(), 1):
            if date.search(allowed.sub("", line)) or re.search(r"\bsessions?\b", line):
                found.append(f"{p.relative_to(REPO)}:{n}: {line.strip()}")
    assert not found, "\n".join(found)


def test_every_figure_in_docs_is_shown_somewhere():
    """docs/ holds the current figures only: every image in it is linked from the README or a docs page (a
    figure replaced by a new one goes, git keeps the old), and every image a page links to exists."""
    import re

    pages = [REPO / "README.md", *sorted((REPO / "docs").rglob("*.md"))]
    linked = set()
    for page in pages:
        for target in re.findall(r"!\[[^\]]*\]\(([^)\s]+)\)", page.read_text()):
            path = (page.parent / target).resolve()
            assert path.is_file(), f"{page.relative_to(REPO)} shows {target}, which does not exist"
            linked.add(path)
    images = {p.resolve() for p in (REPO / "docs").rglob("*") if p.suffix.lower() in (".png", ".jpg", ".svg")}
    assert images, "no figures found in docs/"
    unshown = sorted(str(p.relative_to(REPO)) for p in images - linked)
    assert not unshown, f"figures in docs/ that no page shows: {unshown}"


def _assert_prints_help(name: str, target: str, prelude: str = "") -> None:
    """The console script ``name`` (``module:function``) run with --help in a fresh interpreter, after the Python
    statements ``prelude``, prints its usage and exits 0."""
    module, func = target.split(":")
    code = f"import sys; {prelude}sys.argv = [{name!r}, '--help']; from {module} import {func}; {func}()"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO)
    assert r.returncode == 0 and "usage:" in r.stdout, (name, r.stderr[-500:])


def test_console_scripts_name_callables_that_print_their_help():
    """Every [project.scripts] entry of pyproject.toml resolves to a function, and running it with --help
    prints its usage and exits 0 (the command a user gets after `pip install -e .`)."""
    import importlib

    tomllib = pytest.importorskip("tomllib")  # the standard library's from Python 3.11
    scripts = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["scripts"]
    assert {"deepmatchvo-predict-depth", "deepmatchvo-predict-poses", "deepmatchvo-evaluate-trajectory"} <= set(scripts)
    for name, target in scripts.items():
        module, func = target.split(":")
        assert callable(getattr(importlib.import_module(module), func)), name
        _assert_prints_help(name, target)


def test_the_inference_commands_need_neither_snakemake_nor_pycolmap():
    """`pip install -e .` leaves out the workflow extra: the user-facing commands import and print their help in
    an interpreter where importing snakemake or pycolmap fails."""
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    core = " ".join(project["dependencies"])
    assert "snakemake" not in core and "pycolmap" not in core
    assert any(d.startswith("snakemake") for d in project["optional-dependencies"]["workflow"])
    for name, target in project["scripts"].items():
        _assert_prints_help(name, target, prelude="sys.modules.update(snakemake=None, pycolmap=None); ")


def _merged_config(name: str) -> tuple[dict, dict]:
    """(workflow/config.yaml, it with workflow/NAME merged in by Snakemake's own ``update_config``, as a
    --configfile is), the merge checked against the config schema."""
    import copy

    import jsonschema
    import yaml
    from snakemake.utils import update_config

    cfg = yaml.safe_load((REPO / "workflow" / "config.yaml").read_text())
    full = copy.deepcopy(cfg)
    update_config(full, yaml.safe_load((REPO / "workflow" / name).read_text()))
    schema = yaml.safe_load((REPO / "preprocess" / "schemas" / "config.schema.yaml").read_text())
    jsonschema.validate(full, schema)
    return cfg, full


def test_the_shipped_gpu_config_merges_into_a_valid_config():
    """workflow/gpu.yaml (the README's GPU commands) passes the config schema merged into config.yaml and names
    a setting file that exists."""
    cfg, full = _merged_config("gpu.yaml")
    assert full["train"]["gpu"] is True and (REPO / full["train"]["setting"]).is_file()
    assert full["train"]["variants"] == cfg["train"]["variants"]  # the rest of train kept


def test_the_shipped_held_out_kitti_config_names_its_manifest_and_valid_options():
    """workflow/kitti07_held_out.yaml: the held-out manifest, and training options the trainer accepts on top of
    the setting file (flips on), the rest of config.yaml kept."""
    from train.options import Options, parse_options

    cfg, full = _merged_config("kitti07_held_out.yaml")
    assert (REPO / full["manifest"]).is_file() and full["manifest"].endswith("kitti07_held_out.yaml")
    assert full["train"]["setting"] == cfg["train"]["setting"] and full["train"]["options"]["flip"] is True
    opts = parse_options(["--config", str(REPO / full["train"]["setting"])])
    merged = Options.from_dict({**opts.to_dict(), **full["train"]["options"]})  # raises on an unknown option
    assert opts.flip is False and merged.flip is True and merged.w_rot == opts.w_rot


def test_the_held_out_kitti_run_starts_from_the_run_the_sixteen_drive_config_trains():
    """workflow/kitti07_held_out.yaml's init_weights is the weights.pt that workflow/synthetic_16_drives.yaml's
    default run writes (its dataset's one entry, the default variant), trained with 5000 steps."""
    import yaml

    from train.options import Options

    _, kitti = _merged_config("kitti07_held_out.yaml")
    _, drives = _merged_config("synthetic_16_drives.yaml")
    manifest = yaml.safe_load((REPO / drives["manifest"]).read_text())
    (dataset,) = manifest["datasets"]
    assert len(manifest["datasets"][dataset]["splits"]["train"]) == 16
    run = f"results/train/{dataset}/{drives['train']['default_variant']}/weights.pt"
    assert kitti["train"]["options"]["init_weights"] == run
    assert drives["train"]["options"] == {"max_steps": 5000}
    Options.from_dict({**Options().to_dict(), **kitti["train"]["options"]})
