"""Depth of a trained model on a KITTI raw test split (the Eigen split: ``split_files.test`` of a manifest).

    python -m train.evaluation.evaluate_depth_split --weights W --manifest M --dataset D --out JSON

Every image of the split is read from the dataset's root (``DATE/DRIVE/image_0N/data/FRAME.png``), resized to
the training size as the training cache stores frames, and its depth predicted. The ground truth is the
published tables' (SfMLearner's and monodepth2's ``generate_depth_map``): the drive's velodyne scan, the points
in front of the scanner, through the date's ``calib_velo_to_cam`` and ``R_rect_00`` into the rectified frame,
projected by the image's ``P_rect_0N`` onto pixel round(projection) - 1 at the image's own size, the nearest point
kept per pixel. Metrics (``evaluate.depth_metrics``): Garg crop, caps 80 m and 50 m, per-image median scaling,
under both ways of bringing the prediction to the ground truth's size (its disparity resized: monodepth2's
protocol; its depth resized: SfMLearner's and DeepMatchVO's), each named in the output; the freshly initialised
networks (``untrained``) and one constant depth per image (``constant_depth``) under the same protocols.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from preprocess.data import kitti
from preprocess.data.datasets import resolve_dataset
from preprocess.data.kitti_sequences import raw_velodyne_depth
from preprocess.data.sequence import read_image
from preprocess.data.splits import parse_split_file
from preprocess.utils.errors import DataError, cli_entry
from preprocess.utils.outputs import write_text_atomic

from ..model import DepthPoseModel
from ..trainer import load_model
from .evaluate import constant_depth_metrics, depth_metrics, resize_prediction
from .predict_depth import network_input, training_size

CAPS = (80.0, 50.0)
PROTOCOLS = ("disparity", "depth")
PROTOCOL_TEXT = (
    "velodyne ground truth projected into the image with the drive's calibration, pixel round(projection) - 1, the "
    "nearest point per pixel, at the image's own size; Garg crop; per-image median scaling; prediction brought "
    "to the ground truth's size with its disparity resized (monodepth2) or its depth resized (SfMLearner)"
)


def split_items(ds: dict, split_path) -> list[dict]:
    """The images of a split file with their velodyne scans and calibration files, checked to exist (a missing
    one is an error naming it and the split file)."""
    root = Path(ds["root"])
    items = []
    for drive, frame, camera in parse_split_file(split_path):
        date = drive[:10]
        item = dict(
            drive=drive,
            frame=frame,
            camera=camera,
            image=root / date / drive / camera / "data" / f"{frame}.png",
            velodyne=root / date / drive / "velodyne_points" / "data" / f"{frame}.bin",
            cam_to_cam=root / date / "calib_cam_to_cam.txt",
            velo_to_cam=root / date / "calib_velo_to_cam.txt",
        )
        for key in ("image", "velodyne", "cam_to_cam", "velo_to_cam"):
            if not item[key].is_file():
                raise DataError(item[key], f"missing: {drive} frame {frame} of the split {split_path} needs it")
        items.append(item)
    return items


def ground_truth(item: dict, calib_cache: dict, size) -> np.ndarray:
    """The published-protocol ground-truth depth (H, W) of one split image (``size`` = its (width, height))."""
    key = (item["cam_to_cam"], item["camera"])
    if key not in calib_cache:
        cam = f"P_rect_{item['camera'][-2:]}"
        c2c = kitti.read_calib_file(item["cam_to_cam"], {cam: 12, "R_rect_00": 9})
        v2c = kitti.read_calib_file(item["velo_to_cam"], {"R": 9, "T": 3})
        calib_cache[key] = (
            kitti.rigid_from_calib(v2c["R"], v2c["T"]),
            c2c["R_rect_00"].reshape(3, 3),
            c2c[cam].reshape(3, 4),
        )
    T_cam0_velo, R_rect, P = calib_cache[key]
    return raw_velodyne_depth(item["velodyne"], T_cam0_velo, R_rect, P, size)


@torch.no_grad()
def predict_split(models: dict, items, size, device, batch: int = 8) -> tuple[dict, list]:
    """Depth (training resolution, the network's units) of every split image under each of ``models`` (name ->
    networks), each image read once; also the images' (width, height)."""
    from tqdm import tqdm

    from ..networks import disp_to_depth

    out, sizes = {name: [] for name in models}, []
    for k in tqdm(range(0, len(items), batch), desc="split depth", disable=None, mininterval=2.0):
        images = [read_image(it["image"]) for it in items[k : k + batch]]
        sizes += [(img.shape[1], img.shape[0]) for img in images]
        x = torch.stack([network_input(img, size) for img in images]).to(device)
        for name, model in models.items():
            disp, _ = model.depth(x)
            depth = disp_to_depth(disp[:, 0].float(), model.opts.min_depth, model.opts.max_depth)
            out[name] += list(depth.cpu().numpy())
    return out, sizes


def split_metrics(preds: list[np.ndarray], gts: list[np.ndarray]) -> dict:
    out = {}
    for protocol in PROTOCOLS:
        resized = [resize_prediction(p, (g.shape[1], g.shape[0]), protocol) for p, g in zip(preds, gts)]
        for cap in CAPS:
            m = depth_metrics(resized, gts, cap=cap, garg_crop=True)
            out[f"{protocol}_resized_cap{cap:.0f}"] = dict(m, resize=protocol, resolution="native")
    return out


def main(weights, manifest_path, dataset, out, device="cpu") -> dict:
    model = load_model(weights, device)  # first: a file that is not a weights.pt is named before anything else
    ds = resolve_dataset(manifest_path, dataset)
    split = ds.get("split_files", {}).get("test")
    if not split:
        raise DataError(manifest_path, f"datasets.{dataset}: no split_files.test to evaluate")
    items = split_items(ds, split)
    size = training_size(model, None)
    torch.manual_seed(model.opts.seed)  # the initial networks: the run's options and seed, as infer --untrained
    initial = DepthPoseModel(model.opts, model.num_sources).to(device).eval()
    preds, sizes = predict_split(dict(trained=model, untrained=initial), items, size, device)
    calib: dict = {}
    gts = [ground_truth(it, calib, wh) for it, wh in zip(items, sizes)]
    result = dict(
        split=str(split),
        split_name=Path(split).stem,
        dataset=dataset,
        images=len(items),
        drives=len({it["drive"] for it in items}),
        protocol=PROTOCOL_TEXT,
        trained=split_metrics(preds["trained"], gts),
        untrained=split_metrics(preds["untrained"], gts),
        constant_depth={
            f"cap{cap:.0f}": dict(
                constant_depth_metrics(gts, cap, garg_crop=True), resolution="native", resize="constant"
            )
            for cap in CAPS
        },
    )
    write_text_atomic(Path(out), json.dumps(result, indent=1))
    return result


@cli_entry
def cli(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", type=Path, required=True, help="weights.pt of a training run")
    p.add_argument("--manifest", type=Path, required=True, help="data manifest")
    p.add_argument("--dataset", required=True, help="manifest dataset (format kitti_raw) whose split_files.test to use")
    p.add_argument("--out", type=Path, required=True, help="metrics JSON to write")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (0 = default)")
    p.add_argument("--device", default="cpu", help="cpu or cuda")
    a = p.parse_args(argv)
    if a.threads:
        torch.set_num_threads(a.threads)
    res = main(a.weights, a.manifest, a.dataset, a.out, a.device)
    m = res["trained"]["depth_resized_cap80"]  # Table I's protocol (the authors' eval_depth.py: depth resized)
    print(
        f"{res['images']} images of {res['split_name']}: Abs Rel {m.get('abs_rel', float('nan')):.3f} (cap 80 m, depth resized)"
    )


if __name__ == "__main__":
    cli()
