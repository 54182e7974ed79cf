"""From a manifest to a sequence: the dispatcher over the readers, one ``Sequence`` (``sequence.py``) each.

Readers: KITTI odometry, KITTI raw and the embedded synthetic set (``kitti_sequences.py``), image folders with
K from the manifest (``image_folder.py``). A segment of the manifest (``segments``) is a frame range of a
sequence, named by the segment.
"""

from __future__ import annotations

from preprocess.data.image_folder import load_image_folder_sequence
from preprocess.data.kitti_sequences import load_odometry_sequence, load_raw_sequence
from preprocess.data.manifest import load_manifest
from preprocess.data.sequence import Sequence
from preprocess.utils.errors import DataError


def segment_source(ds: dict, name: str) -> tuple[str, tuple[int, int] | None]:
    """The sequence folder a (segment or sequence) name reads and its [start, stop) frames, None for all."""
    seg = (ds.get("segments") or {}).get(name)
    return (name, None) if seg is None else (seg["sequence"], tuple(seg["frames"]))


def load_sequence(ds: dict, dataset: str, seq: str) -> Sequence:
    """Load one sequence of a (validated, resolved) manifest dataset entry; a segment (``segments``) is its
    sequence's frame range, named by the segment."""
    source, frames = segment_source(ds, seq)
    if frames is not None:
        out = load_sequence(dict(ds, frames=list(frames), segments={}), dataset, source)
        out.name = seq
        return out
    fmt = ds["format"]
    if fmt in ("kitti_odometry", "synthetic"):
        return load_odometry_sequence(ds, dataset, seq)
    if fmt == "kitti_raw":
        return load_raw_sequence(ds, dataset, seq)
    if fmt == "image_folder":
        return load_image_folder_sequence(ds, dataset, seq)
    raise DataError(dataset, f"unknown format {fmt!r}")


def resolve_dataset(manifest_path, dataset: str) -> dict:
    """The (validated, resolved) manifest entry of ``dataset``; an unknown one is a DataError naming the manifest."""
    manifest = load_manifest(manifest_path)
    if dataset not in manifest["datasets"]:
        raise DataError(
            manifest_path, f"no dataset {dataset!r} in the manifest (it has: {', '.join(sorted(manifest['datasets']))})"
        )
    return manifest["datasets"][dataset]


def resolve_sequence(manifest_path, dataset: str, sequence: str) -> tuple[dict, Sequence]:
    """The manifest entry of ``dataset`` and its loaded ``sequence``: the one way a stage goes from the manifest
    to a sequence. An unknown dataset or sequence is a DataError naming the manifest."""
    ds = resolve_dataset(manifest_path, dataset)
    if sequence not in ds["sequences"]:
        raise DataError(
            manifest_path, f"datasets.{dataset}: no sequence {sequence!r} (it has: {', '.join(ds['sequences'])})"
        )
    return ds, load_sequence(ds, dataset, sequence)
