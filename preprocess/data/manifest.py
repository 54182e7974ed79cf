"""Load and validate ``data_manifest.yaml`` (schema: ``preprocess/schemas/manifest.schema.yaml``, package data).

Errors name the manifest file, the key path (``datasets.kitti.format``) and the problem.
Relative ``root`` and ``split_files`` paths are resolved against the manifest's directory; a split file that is
not there may name one of the lists shipped in ``preprocess/data/splits/kitti/``.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import jsonschema
import yaml

from preprocess.data.splits import parse_split_file
from preprocess.utils.errors import DataError

SCHEMA_PATH = Path(__file__).resolve().parents[1] / "schemas" / "manifest.schema.yaml"
# split lists shipped with the project (KITTI Eigen split, from SfmLearner-Pytorch, MIT: README.md there)
SHIPPED_SPLITS = Path(__file__).resolve().parent / "splits" / "kitti"
# dataset and sequence names (the schema's pattern): path components, so no ".", "..", "/" or leading "-"
NAME_PATTERN = "^[A-Za-z0-9][A-Za-z0-9_.-]*$"


def _key_path(error: jsonschema.ValidationError) -> str:
    parts = []
    for p in error.absolute_path:
        parts.append(f"[{p}]" if isinstance(p, int) else ("." if parts else "") + str(p))
    return "".join(parts) or "(top level)"


NAME_RULE = "a letter or digit first, then letters, digits, _ . -"


def _describe(error: jsonschema.ValidationError) -> str:
    msg = error.message
    if "propertyNames" in error.schema_path and _key_path(error) == "datasets":
        return f"datasets: dataset name {error.instance!r} refused (dataset names are folder names: {NAME_RULE})"
    if error.validator == "type" and isinstance(error.instance, int) and error.validator_value == "string":
        msg += ' (quote sequence names in YAML, e.g. "07")'
    if error.validator == "pattern" and error.validator_value == NAME_PATTERN:
        msg += f" (sequence names are folder names: {NAME_RULE})"
    return f"{_key_path(error)}: {msg}"


def _non_finite(obj, where: str = ""):
    """(key path, value) of every NaN or infinite number in ``obj`` (YAML ``.nan``, ``.inf``), which the
    schema's ``number`` type lets through; the key paths as ``conf.non_finite_keys`` writes them."""
    if isinstance(obj, float):
        if not math.isfinite(obj):
            yield where or "(top level)", obj
    elif isinstance(obj, dict):
        for key, v in obj.items():
            yield from _non_finite(v, f"{where}.{key}" if where else str(key))
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            yield from _non_finite(v, f"{where}[{i}]")


def _fill_defaults(instance: dict, schema: dict) -> None:
    for key, sub in schema.get("properties", {}).items():
        if "default" in sub and key not in instance:
            instance[key] = copy.deepcopy(sub["default"])


# libyaml's parser where PyYAML was built with it (the wheels are): the same documents, 5x faster (29 -> 6 ms for the manifest schema)
_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


def load_schema() -> dict:
    with open(SCHEMA_PATH) as f:
        return yaml.load(f, Loader=_YAML_LOADER)


def validate_manifest(data, path="manifest") -> dict:
    """Validate a parsed manifest; return a copy with roots resolved and synthetic defaults filled in."""
    schema = load_schema()
    bad = list(_non_finite(data))
    if bad:
        lines = "; ".join(f"{key}: not a finite number ({value})" for key, value in bad[:5])
        more = f" (and {len(bad) - 5} more)" if len(bad) > 5 else ""
        raise DataError(path, f"invalid manifest: {lines}{more}")
    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(data), key=lambda e: list(map(str, e.absolute_path)))
    if errors:
        lines = "; ".join(_describe(e) for e in errors[:5])
        more = f" (and {len(errors) - 5} more)" if len(errors) > 5 else ""
        raise DataError(path, f"invalid manifest: {lines}{more}")
    base = Path(path).resolve().parent if Path(str(path)).exists() else Path.cwd()
    out = copy.deepcopy(data)
    for name, ds in out["datasets"].items():
        where = f"datasets.{name}"
        seqs = ds["sequences"]
        if len(set(seqs)) != len(seqs):
            raise DataError(path, f"invalid manifest: {where}.sequences: a sequence is listed twice")
        if not ds["splits"] and "test" not in ds.get("split_files", {}):
            raise DataError(path, f"invalid manifest: {where}.splits: name at least one of train, val, test")
        for split, members in ds["splits"].items():
            unknown = [s for s in members if s not in seqs]
            if unknown:
                raise DataError(path, f"invalid manifest: {where}.splits.{split}: {unknown} not in {where}.sequences")
        if ds.get("frames") and ds["frames"][1] <= ds["frames"][0] + 1:
            raise DataError(path, f"invalid manifest: {where}.frames: stop must exceed start by at least 2")
        _check_segments(ds, where, path)
        if ds["format"] == "synthetic":
            ds.setdefault("synthetic", {})
            _fill_defaults(ds["synthetic"], schema["$defs"]["synthetic"])
        elif "synthetic" in ds:
            raise DataError(path, f"invalid manifest: {where}.synthetic: only allowed with format synthetic")
        if "split_files" in ds and ds["format"] != "kitti_raw":
            raise DataError(path, f"invalid manifest: {where}.split_files: only allowed with format kitti_raw")
        for key in ("intrinsics", "distortion", "poses"):
            if key in ds and ds["format"] != "image_folder":
                raise DataError(path, f"invalid manifest: {where}.{key}: only allowed with format image_folder")
        if "distortion" in ds and len(ds["distortion"]) not in (4, 5, 8, 12, 14):
            raise DataError(
                path,
                f"invalid manifest: {where}.distortion: OpenCV takes 4, 5, 8, 12 or 14 coefficients, "
                f"got {len(ds['distortion'])}",
            )
        if ds["format"] == "image_folder" and ("camera" in ds or "stereo_camera" in ds):
            key = "camera" if "camera" in ds else "stereo_camera"
            raise DataError(
                path,
                f"invalid manifest: {where}.{key}: not used by format image_folder (one camera, "
                "its images in ROOT/SEQ/)",
            )
        if ds.get("stereo_camera") is not None and ds.get("stereo_camera") == ds.get("camera"):
            raise DataError(path, f"invalid manifest: {where}.stereo_camera: must differ from camera")
        ds["root"] = str((base / ds["root"]).resolve()) if not Path(ds["root"]).is_absolute() else ds["root"]
        for split, f in ds.get("split_files", {}).items():
            ds["split_files"][split] = str(resolve_split_file(f, base, path, f"{where}.split_files.{split}"))
        if "test" in ds.get("split_files", {}):
            _hold_out_test_drives(ds, where, path)
        if ds["format"] != "synthetic" and not Path(ds["root"]).is_dir():
            raise DataError(path, f"{where}.root: dataset root {ds['root']} does not exist or is not a folder")
    return out


def _check_segments(ds: dict, where: str, manifest_path) -> None:
    """Segments (named frame ranges of a sequence): each at least 2 frames, not with ``frames`` or a synthetic
    set, not themselves a sequence folder's name; no test segment shares a frame with a train or val one of the
    same sequence (a sequence listed whole counts as all its frames)."""
    segments = ds.get("segments") or {}
    if not segments:
        return
    if ds.get("frames") or ds["format"] == "synthetic":
        key = "frames" if ds.get("frames") else "format"
        raise DataError(manifest_path, f"invalid manifest: {where}.segments: not together with {key}")
    for name, seg in segments.items():
        start, stop = seg["frames"]
        if stop <= start + 1:
            raise DataError(
                manifest_path, f"invalid manifest: {where}.segments.{name}.frames: stop must exceed start by at least 2"
            )
        if name == seg["sequence"]:
            raise DataError(
                manifest_path, f"invalid manifest: {where}.segments.{name}: a segment needs a name of its own"
            )

    def span(name):
        seg = segments.get(name)
        return (name, 0, float("inf")) if seg is None else (seg["sequence"], *seg["frames"])

    test = [span(s) for s in ds["splits"].get("test", [])]
    for split in ("train", "val"):
        for member in ds["splits"].get(split, []):
            seq, a, b = span(member)
            for t_name, (t_seq, c, d) in zip(ds["splits"].get("test", []), test):
                if seq == t_seq and a < d and c < b:
                    raise DataError(
                        manifest_path,
                        f"invalid manifest: {where}.splits: test {t_name!r} shares frames of sequence {seq!r} with "
                        f"{split} {member!r}: a test segment must be held out in time",
                    )


def resolve_split_file(name, base: Path, manifest_path, where: str) -> Path:
    """A split file named in a manifest: a path (relative ones against the manifest's folder ``base``), else a
    list the project ships (``preprocess/data/splits/kitti/``, e.g. ``test_files_eigen.txt``)."""
    p = Path(name) if Path(name).is_absolute() else base / name
    if p.is_file():
        return p.resolve()
    shipped = SHIPPED_SPLITS / name
    if not Path(name).is_absolute() and shipped.is_file():
        return shipped
    raise DataError(
        manifest_path,
        f"invalid manifest: {where}: {p} not found, and {name!r} is not one of the shipped lists "
        f"({', '.join(sorted(q.name for q in SHIPPED_SPLITS.glob('*.txt')))})",
    )


def _hold_out_test_drives(ds: dict, where: str, manifest_path) -> None:
    """With ``split_files.test``, no drive holding a test image trains: ``splits.train`` defaults to the
    sequences outside those drives, and a given one that names such a drive is an error."""
    test_drives = {drive for drive, _, _ in parse_split_file(ds["split_files"]["test"])}
    if "train" not in ds["splits"]:
        ds["splits"]["train"] = [s for s in ds["sequences"] if s not in test_drives]
        return
    held = sorted(set(ds["splits"]["train"]) & test_drives)
    if held:
        raise DataError(
            manifest_path,
            f"invalid manifest: {where}.splits.train: {held} hold test images of split_files.test "
            f"({ds['split_files']['test']}): a test drive must not train",
        )


def load_manifest(path) -> dict:
    """Read, validate and resolve a manifest file."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "manifest file not found")
    try:
        with open(path, "rb") as f:  # bytes: the YAML reader decodes UTF-8 / UTF-16 itself, and names a bad byte
            data = yaml.load(f, Loader=_YAML_LOADER)
    except yaml.YAMLError as err:
        raise DataError(path, f"not valid YAML: {err}".replace("\n", " ")) from None
    if data is None:
        raise DataError(path, "manifest is empty")
    return validate_manifest(data, path)


def sequence_splits(manifest: dict, dataset: str, sequence: str) -> list[str]:
    """The splits (train, val, test) of a loaded manifest that hold ``sequence`` of ``dataset``; "test" also
    where the sequence is a drive of the dataset's test split file."""
    ds = manifest["datasets"].get(dataset)
    if ds is None:
        return []
    out = [split for split, members in ds["splits"].items() if sequence in members]
    if "test" in ds.get("split_files", {}) and "test" not in out:
        if sequence in {drive for drive, _, _ in parse_split_file(ds["split_files"]["test"])}:
            out.append("test")
    return out


def declared_weak_pose_source(ds: dict) -> str | None:
    """The weak-pose source a dataset entry decides: its ``weak_pose_source``, else ``stereo`` where it names a
    stereo camera, else None (the data decides: ``depth`` where ground-truth depth exists, else ``mono``). The
    workflow reads it to know the stage's inputs, the stage to pick its source: one rule for both."""
    return ds.get("weak_pose_source") or ("stereo" if ds.get("stereo_camera") else None)


def dataset_sequences(manifest: dict):
    """Yield (dataset name, sequence name) for every sequence in the manifest."""
    for name, ds in manifest["datasets"].items():
        for seq in ds["sequences"]:
            yield name, seq
