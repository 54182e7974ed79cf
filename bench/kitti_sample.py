"""The real KITTI sample as a manifest, for the benchmarks that run on it (imported by name: a bench script's own
folder is first on its import path)."""

from __future__ import annotations

from pathlib import Path

import yaml

REPO = Path(__file__).resolve().parent.parent


def kitti_sample_manifest(path: Path, frames: int) -> Path | None:
    """A manifest at ``path`` for dataset ``k``, sequence 07: the first ``frames`` (at most 160) of the real KITTI
    sample in ../shared/data; None where the sample is not there."""
    sample = REPO.parent / "shared" / "data" / "kitti_odometry_07_first160"
    if not sample.is_dir():
        return None
    dataset = dict(format="kitti_odometry", root=str(sample), sequences=["07"], camera="image_0")
    dataset.update(frames=[0, min(160, frames)], splits={"train": ["07"]})
    path.write_text(yaml.safe_dump({"datasets": {"k": dataset}}))
    return path
