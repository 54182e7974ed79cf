"""Stage 1: SIFT keypoints and descriptors on the full-resolution monocular images -> features.h5.

OpenCV's SIFT (uint8 descriptors). Defaults: at most 8000 features per image (the paper's figure) with a
contrast threshold of 0.01; OpenCV's SIFT reaches the 8000 cap on richly textured images but gives about
3000-4600 on KITTI frames, whose sky and road have little texture (see README, "SIFT settings").
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from preprocess.data.datasets import resolve_sequence
from preprocess.data.sequence import read_image
from preprocess.utils import h5io
from preprocess.utils.code_version import code_version
from preprocess.utils.conf import merge_conf, parse_conf_json
from preprocess.utils.errors import DataError, cli_entry, get_logger, sequence_parser
from preprocess.utils.outputs import check_output_paths

DEFAULT_CONF = dict(nfeatures=8000, contrast_threshold=0.01, edge_threshold=10.0, n_octave_layers=3, sigma=1.6)


def make_sift(conf: dict):
    conf = {**DEFAULT_CONF, **conf}
    return cv2.SIFT_create(
        nfeatures=int(conf["nfeatures"]),
        nOctaveLayers=int(conf["n_octave_layers"]),
        contrastThreshold=float(conf["contrast_threshold"]),
        edgeThreshold=float(conf["edge_threshold"]),
        sigma=float(conf["sigma"]),
        descriptorType=cv2.CV_8U,
    )


def extract(sift, gray: np.ndarray) -> dict:
    """SIFT on one 8-bit grayscale image -> keypoints (N, 2) px, scales, orientations (deg), responses, descriptors."""
    kps, desc = sift.detectAndCompute(gray, None)
    if desc is None or len(kps) == 0:
        return dict(
            keypoints=np.zeros((0, 2), np.float32),
            scales=np.zeros(0, np.float32),
            orientations=np.zeros(0, np.float32),
            responses=np.zeros(0, np.float32),
            descriptors=np.zeros((0, 128), np.uint8),
        )
    if desc.dtype != np.uint8:
        raise RuntimeError(f"SIFT returned {desc.dtype} descriptors; expected uint8 (descriptorType=CV_8U)")
    return dict(
        keypoints=np.array([k.pt for k in kps], np.float32),
        scales=np.array([k.size for k in kps], np.float32),
        orientations=np.array([k.angle for k in kps], np.float32),
        responses=np.array([k.response for k in kps], np.float32),
        descriptors=desc,
    )


def main(conf: dict, manifest_path, dataset: str, sequence: str, out_h5, stereo: bool = False) -> dict:
    """SIFT on every frame of the sequence's monocular camera (or, with ``stereo``, of its stereo partner)."""
    from tqdm import tqdm

    log = get_logger()
    conf = merge_conf(DEFAULT_CONF, conf, "features")
    _, seq = resolve_sequence(manifest_path, dataset, sequence)
    paths = seq.image_paths
    if stereo:
        if seq.stereo_paths is None:
            raise DataError(manifest_path, f"datasets.{dataset}: no stereo_camera, so no stereo features to extract")
        paths = seq.stereo_paths
    sift = make_sift(conf)
    counts = []
    code = code_version("preprocess.stages.features")
    with h5io.atomic_h5(out_h5, conf, code, "features") as f:
        f.attrs["dataset"], f.attrs["sequence"] = dataset, sequence
        f.attrs["camera"] = "stereo" if stereo else "mono"
        for fid, path in tqdm(list(zip(seq.frame_ids, paths)), desc=f"sift {sequence}", disable=None, mininterval=2.0):
            img = read_image(path, gray=True)
            if (img.shape[1], img.shape[0]) != tuple(seq.image_size):
                raise DataError(
                    path,
                    f"image is {img.shape[1]}x{img.shape[0]}, the sequence's first frame is {seq.image_size[0]}x{seq.image_size[1]}",
                )
            feats = extract(sift, img)
            h5io.write_frame_features(f, fid, feats, seq.image_size)
            counts.append(len(feats["keypoints"]))
        f.attrs["num_frames"] = len(counts)
    stats = dict(frames=len(counts), mean=float(np.mean(counts)), min=int(np.min(counts)), max=int(np.max(counts)))
    log.info(
        "%s/%s: SIFT on %d frames, keypoints per frame mean %.0f (min %d, max %d) -> %s",
        dataset,
        sequence,
        stats["frames"],
        stats["mean"],
        stats["min"],
        stats["max"],
        out_h5,
    )
    return stats


@cli_entry
def cli(argv=None):
    p = sequence_parser(__doc__)
    p.add_argument("--out", type=Path, required=True, help="features.h5 to write")
    p.add_argument("--conf", default="{}", help="SIFT settings as JSON (keys of DEFAULT_CONF)")
    p.add_argument("--threads", type=int, default=1, help="OpenCV threads")
    p.add_argument("--stereo", action="store_true", help="extract on the stereo partner's images instead")
    a = p.parse_args(argv)
    check_output_paths(a.out)
    cv2.setNumThreads(a.threads)
    main(
        parse_conf_json(a.conf),
        manifest_path=a.manifest,
        dataset=a.dataset,
        sequence=a.sequence,
        out_h5=a.out,
        stereo=a.stereo,
    )


if __name__ == "__main__":
    cli()
