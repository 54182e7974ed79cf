"""Depth of any images with a trained model, without the workflow.

    python -m train.evaluation.predict_depth WEIGHTS IMAGE_OR_FOLDER --out DIR [--size 416x128] [--device auto]

For each image (``.png`` / ``.jpg``; a folder is read in file-name order) writes, under DIR, ``NAME.png`` (the
depth as a 16-bit PNG in the KITTI convention: metres x 256, 0 = none), ``NAME.npy`` (float32 depth) and
``NAME_disp.jpg`` (the inverse depth in colour). The network runs at the training size (stored in weights.pt;
``--size`` for weights that predate it) and its disparity is resized to the image's size (monodepth2's protocol).
The depth is in the network's units: metric for Direct-Weak-Pose (trained with metric weak poses), up to one
scale for the pose-network variants (median-scale it to a reference, as the evaluation does).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np
import torch

from preprocess.data.datasets import IMAGE_EXTS, read_image, write_depth_png
from preprocess.utils.errors import DataError, cli_entry

from ..networks import disp_to_depth
from ..trainer import load_model, pick_device


def list_images(path: Path) -> list[Path]:
    """The image itself, or the images of a folder in file-name order; a clear error otherwise."""
    path = Path(path)
    if path.is_file():
        if path.suffix.lower() not in IMAGE_EXTS:
            raise DataError(path, f"not an image ({', '.join(IMAGE_EXTS)})")
        return [path]
    if not path.is_dir():
        raise DataError(path, "no such image or folder")
    files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_EXTS)
    if not files:
        raise DataError(path, "no images (.png/.jpg) in folder")
    return files


def network_input(img: np.ndarray, size: tuple[int, int]) -> torch.Tensor:
    """(3, H, W) float32 RGB in [0, 1] at the training size of an image as read (BGR or gray), resized as the
    training cache stores frames."""
    small = cv2.resize(img, size, interpolation=cv2.INTER_AREA)
    rgb = np.repeat(small[..., None], 3, -1) if small.ndim == 2 else small[..., ::-1]
    return torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().div(255.0)


def training_size(model, override: str | None) -> tuple[int, int]:
    """(width, height) the networks run at: ``--size``, else the training size ``load_model`` read."""
    if override:
        w, h = (int(v) for v in override.lower().split("x"))
        return w, h
    if getattr(model, "image_size", None) is not None:
        return tuple(int(v) for v in model.image_size)
    raise SystemExit("error: these weights do not record their training size: give --size WIDTHxHEIGHT")


def colour_disparity(disp: np.ndarray) -> np.ndarray:
    """Inverse depth as a colour picture (magma), scaled to its 95th percentile."""
    v = np.clip(disp / max(float(np.percentile(disp, 95)), 1e-9), 0, 1)
    return cv2.applyColorMap((v * 255).astype(np.uint8), cv2.COLORMAP_MAGMA)


@torch.no_grad()
def predict_depth(model, files: list[Path], size, out: Path, device, batch: int = 8) -> list[Path]:
    from tqdm import tqdm

    out.mkdir(parents=True, exist_ok=True)
    written = []
    for k in tqdm(range(0, len(files), batch), desc="depth", disable=None, mininterval=2.0):
        chunk = files[k : k + batch]
        images = [read_image(p) for p in chunk]
        x = torch.stack([network_input(img, size) for img in images]).to(device)
        disp, _ = model.depth(x)
        for p, img, d in zip(chunk, images, disp[:, 0].cpu().numpy()):
            h, w = img.shape[:2]
            full = cv2.resize(d, (w, h), interpolation=cv2.INTER_LINEAR)  # disparity resized, then inverted
            depth = disp_to_depth(torch.from_numpy(full), model.opts.min_depth, model.opts.max_depth).numpy()
            np.save(out / f"{p.stem}.npy", depth.astype(np.float32))
            write_depth_png(out / f"{p.stem}.png", depth)
            cv2.imwrite(str(out / f"{p.stem}_disp.jpg"), colour_disparity(1.0 / depth))
            written.append(out / f"{p.stem}.png")
    return written


@cli_entry
def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("weights", type=Path, help="weights.pt of a training run")
    p.add_argument("images", type=Path, help="an image, or a folder of .png/.jpg images")
    p.add_argument("--out", type=Path, required=True, help="folder to write NAME.png, NAME.npy, NAME_disp.jpg")
    p.add_argument("--size", help="WIDTHxHEIGHT the network runs at (default: the training size in weights.pt)")
    p.add_argument("--device", default="auto", help="auto (CUDA if present), cpu or cuda")
    p.add_argument("--batch", type=int, default=8, help="images per forward pass")
    a = p.parse_args(argv)
    if not a.weights.is_file():
        raise DataError(a.weights, "weights file not found")
    device = pick_device(a.device)
    model = load_model(a.weights, device)
    files = list_images(a.images)
    written = predict_depth(model, files, training_size(model, a.size), a.out, device, a.batch)
    print(f"{len(written)} depth maps written to {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
