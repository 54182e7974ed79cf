"""Check one sequence of the manifest end to end and write its summary ``sequence.json``.

Every image must decode and have the size and channel count (grey 1, colour 3) of the first; ground-truth
poses must be finite and one per frame; the stereo partner (if any) must exist for every frame. The summary
records each input frame's file name, size (bytes) and modification time (``frames``, ``stereo_frames``:
``[name, bytes, mtime_ns]`` rows, the source frames of an undistorted sequence), so it changes exactly when a
frame does; it holds no times of its own, so rewriting it with unchanged data gives the same file.
"""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from preprocess.data.datasets import resolve_sequence
from preprocess.data.image_folder import undistort_sequence
from preprocess.data.sequence import Sequence, file_stamp
from preprocess.utils.conf import merge_conf
from preprocess.utils.errors import DataError, cli_entry, get_logger, sequence_parser
from preprocess.utils.outputs import check_output_paths, write_text_atomic


def check_images(paths, expected_size, what="image", channels: int | None = None) -> int:
    """Decode every image; raise DataError naming the first unreadable file, or the first whose size (width,
    height) or channel count differs from ``expected_size`` and ``channels`` (default: the first image's).
    Returns the channel count (1 grey, 3 colour)."""
    from preprocess.data.sequence import check_frame, image_channels, read_image

    for p in paths:
        img = read_image(p)
        if channels is None:
            channels = image_channels(img)
        check_frame(p, img, expected_size, channels, what)
    return channels


def summary_text(summary: dict) -> str:
    """``sequence.json``'s text: one key per line, the frame lists one frame per line."""
    lines = []
    for key, value in summary.items():
        if isinstance(value, list) and value and all(isinstance(v, list) for v in value) and key.endswith("frames"):
            rows = ",\n".join(f"  {json.dumps(v)}" for v in value)
            lines.append(f" {json.dumps(key)}: [\n{rows}\n ]")
        else:
            lines.append(f" {json.dumps(key)}: {json.dumps(value)}")
    return "{\n" + ",\n".join(lines) + "\n}\n"


def sequence_summary(seq: Sequence) -> dict:
    return dict(
        dataset=seq.dataset,
        sequence=seq.name,
        format=seq.format,
        num_frames=len(seq),
        first_frame=seq.frame_ids[0],
        last_frame=seq.frame_ids[-1],
        image_size=list(seq.image_size),
        K=np.round(seq.K, 6).tolist(),
        stereo=seq.stereo_paths is not None,
        baseline=None if seq.baseline is None else round(seq.baseline, 6),
        gt_poses=seq.poses is not None,
        gt_depth=seq.depth_loader is not None,
        path_length_m=None
        if seq.poses is None
        else round(float(np.linalg.norm(np.diff(seq.poses[:, :3, 3], axis=0), axis=1).sum()), 3),
    )


DEFAULT_CONF: dict = {}  # nothing to set: every check always runs


def main(conf, manifest_path, dataset: str, sequence: str, out_json) -> dict:
    """Check every image (and stereo image, and the first depth map) of the sequence; write its summary."""
    log = get_logger()
    merge_conf(DEFAULT_CONF, conf, "validate")
    _, seq = resolve_sequence(manifest_path, dataset, sequence)
    undistort_sequence(seq, log)  # image_folder with lens distortion: every later stage reads these copies
    channels = check_images(seq.image_paths, seq.image_size)
    if seq.stereo_paths is not None:
        check_images(seq.stereo_paths, seq.image_size, "stereo image")
    if seq.depth_loader is not None:
        d = seq.depth(0)
        if d.shape != (seq.image_size[1], seq.image_size[0]):
            raise DataError(
                dataset,
                f"ground-truth depth of frame {seq.frame_ids[0]} is {d.shape[1]}x{d.shape[0]}, images are {seq.image_size[0]}x{seq.image_size[1]}",
            )
    summary = sequence_summary(seq)
    summary["channels"] = channels
    if "undistortion" in seq.extra:  # K above is the undistorted images' K
        summary["undistorted"] = dict(
            folder=str(seq.extra["undistortion"]["folder"]),
            K_distorted=np.round(seq.extra["undistortion"]["K"], 6).tolist(),
            distortion=[float(d) for d in seq.extra["undistortion"]["dist"]],
        )
    sources = seq.extra["undistortion"]["source_paths"] if "undistortion" in seq.extra else seq.image_paths
    summary["frames"] = [file_stamp(p) for p in sources]
    if seq.stereo_paths is not None:
        summary["stereo_frames"] = [file_stamp(p) for p in seq.stereo_paths]
    write_text_atomic(out_json, summary_text(summary))
    log.info(
        "%s/%s: %d frames %dx%d, stereo %s, gt poses %s, gt depth %s",
        dataset,
        sequence,
        len(seq),
        *seq.image_size,
        summary["stereo"],
        summary["gt_poses"],
        summary["gt_depth"],
    )
    return summary


@cli_entry
def cli(argv=None):
    p = sequence_parser(__doc__)
    p.add_argument("--out", type=Path, required=True, help="sequence.json to write")
    a = p.parse_args(argv)
    check_output_paths(a.out)
    cv2.setNumThreads(1)
    main({}, manifest_path=a.manifest, dataset=a.dataset, sequence=a.sequence, out_json=a.out)


if __name__ == "__main__":
    cli()
