"""Are two runs' outputs the same? Compares two project folders' ``results/`` and ``resources/`` trees file by
file: the check that a refactoring changed no output, and that one config gives the same caches twice.

What counts as the same:
- HDF5: the same groups and datasets, every dataset's values equal (``numpy.array_equal``: shapes, values and
  NaNs where both have them) and every attribute equal, except ``code_version`` (it names the code, not the data);
- JSON: equal after dropping every ``code_version`` key and the modification times of ``sequence.json``'s
  ``frames`` and ``stereo_frames`` rows (``[name, bytes, mtime_ns]``: a second render writes the same frames
  later);
- the figures matplotlib draws (``--skip``, default: ``*weak_poses.png``, ``*summary.png``, ``report*.png``)
  are not compared: their bytes depend on the matplotlib version, not on the data they show;
- every other file: byte for byte.

    python -m preprocess.utils.compare_outputs RUN_A RUN_B

Prints one line per difference and the count; exit status 1 when anything differs (or a file is in one tree only).
"""

from __future__ import annotations

import argparse
import fnmatch
import json
from pathlib import Path

import h5py
import numpy as np

from preprocess.utils.errors import DataError, cli_entry

TREES = ("results", "resources")
IGNORED_ATTRIBUTES = ("code_version",)
FRAME_LISTS = ("frames", "stereo_frames")  # sequence.json's [name, bytes, mtime_ns] rows
DEFAULT_SKIP = ("*weak_poses.png", "*summary.png", "report*.png")


def _normalise_json(value, key=None):
    if isinstance(value, dict):
        return {k: _normalise_json(v, k) for k, v in value.items() if k not in IGNORED_ATTRIBUTES}
    if isinstance(value, list):
        if key in FRAME_LISTS and all(isinstance(r, list) and len(r) == 3 for r in value):
            return [r[:2] for r in value]  # [name, bytes, mtime_ns] -> [name, bytes]
        return [_normalise_json(v) for v in value]
    return value


def _attributes_differ(a, b) -> list[str]:
    out = []
    for name in sorted(set(a.attrs) | set(b.attrs)):
        if name in IGNORED_ATTRIBUTES:
            continue
        if name not in a.attrs or name not in b.attrs:
            out.append(f"attribute {name!r} in one file only")
        elif not np.array_equal(np.asarray(a.attrs[name]), np.asarray(b.attrs[name])):
            out.append(f"attribute {name!r} differs")
    return out


def compare_h5(path_a: Path, path_b: Path) -> list[str]:
    """The differences between two HDF5 files (empty when the same), each naming the object."""
    out = []
    with h5py.File(path_a, "r") as a, h5py.File(path_b, "r") as b:
        names_a, names_b = [], []
        a.visit(names_a.append)
        b.visit(names_b.append)
        for name in sorted(set(names_a) ^ set(names_b)):
            out.append(f"{name}: in one file only")
        out += [f"/: {d}" for d in _attributes_differ(a, b)]
        for name in sorted(set(names_a) & set(names_b)):
            oa, ob = a[name], b[name]
            if isinstance(oa, h5py.Dataset) != isinstance(ob, h5py.Dataset):
                out.append(f"{name}: a dataset in one file, a group in the other")
                continue
            if isinstance(oa, h5py.Dataset):
                va, vb = oa[()], ob[()]
                equal_nan = va.dtype.kind in "fc" and vb.dtype.kind in "fc"
                if va.shape != vb.shape or not np.array_equal(va, vb, equal_nan=equal_nan):
                    out.append(f"{name}: values differ")
            out += [f"{name}: {d}" for d in _attributes_differ(oa, ob)]
    return out


def compare_file(path_a: Path, path_b: Path) -> list[str]:
    if path_a.suffix == ".h5":
        return compare_h5(path_a, path_b)
    if path_a.suffix == ".json":
        same = _normalise_json(json.loads(path_a.read_text())) == _normalise_json(json.loads(path_b.read_text()))
        return [] if same else ["JSON differs"]
    return [] if path_a.read_bytes() == path_b.read_bytes() else ["bytes differ"]


def _files(root: Path, skip) -> set[Path]:
    out = set()
    for tree in TREES:
        for p in (root / tree).rglob("*"):
            if p.is_file() and not any(fnmatch.fnmatch(p.name, pat) for pat in skip):
                out.add(p.relative_to(root))
    return out


def compare_runs(run_a: Path, run_b: Path, skip=DEFAULT_SKIP) -> tuple[int, list[str]]:
    """(files compared, differences as 'relative/path: what') between two project folders' output trees; a
    DataError for a folder that holds none of them (a wrong path would otherwise compare nothing and pass)."""
    for run in (run_a, run_b):
        if not any((Path(run) / t).is_dir() for t in TREES):
            raise DataError(run, f"holds none of {', '.join(t + '/' for t in TREES)}: not a project folder")
    files_a, files_b = _files(Path(run_a), skip), _files(Path(run_b), skip)
    diffs = [f"{p}: in {run_a if p in files_a else run_b} only" for p in sorted(files_a ^ files_b)]
    for rel in sorted(files_a & files_b):
        diffs += [f"{rel}: {d}" for d in compare_file(Path(run_a) / rel, Path(run_b) / rel)]
    return len(files_a & files_b), diffs


@cli_entry
def cli(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run_a", type=Path, help="a project folder (holding results/ and resources/)")
    p.add_argument("run_b", type=Path, help="the other")
    p.add_argument("--skip", nargs="*", default=list(DEFAULT_SKIP), help="file-name patterns not compared")
    a = p.parse_args(argv)
    n, diffs = compare_runs(a.run_a, a.run_b, a.skip)
    for d in diffs:
        print(d)
    print(f"{n} files compared, {len(diffs)} differences")
    return 1 if diffs else 0


if __name__ == "__main__":
    raise SystemExit(cli())
