"""Depth of any images with a trained model, without the workflow.

    python -m train.evaluation.predict_depth WEIGHTS IMAGE_OR_FOLDER --out DIR [--size 416x128] [--device auto]

For each image (``.png`` / ``.jpg``; a folder is read in file-name order) writes, under DIR, ``NAME.png`` (the
depth as a 16-bit PNG in the KITTI convention: metres x 256, 0 = none), ``NAME.npy`` (float32 depth) and
``NAME_disp.jpg`` (the inverse depth in colour). The network runs at the training size (stored in weights.pt;
``--size`` for weights that predate it) and its disparity is resized to the image's size (monodepth2's protocol).
The depth is in the network's units: metric for Direct-Weak-Pose (trained with metric weak poses), up to one
scale for the pose-network variants (median-scale it to a reference, as the evaluation does).
An image smaller than the training size is refused unless ``--allow-upscale``; one whose aspect ratio differs
from the training size's by more than 10 % is stretched to it, with a warning.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Callable

import cv2
import numpy as np
import torch

from preprocess.data.sequence import IMAGE_EXTS, read_image, write_depth_png
from preprocess.utils.errors import DataError, cli_entry
from preprocess.utils.outputs import atomic_output

from ..networks import disp_to_depth
from ..trainer import load_model, pick_device

ASPECT_TOLERANCE = 0.1  # relative difference of width / height from the training size's before a warning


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


def size_arg(text: str) -> tuple[int, int]:
    """argparse type: ``WIDTHxHEIGHT`` in pixels, both positive integers."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"not WIDTHxHEIGHT in pixels: {text!r}") from None
    if w <= 0 or h <= 0:
        raise argparse.ArgumentTypeError(f"not WIDTHxHEIGHT in pixels: {text!r}")
    return w, h


def positive_int(text: str) -> int:
    """argparse type: an integer above 0."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v <= 0:
        raise argparse.ArgumentTypeError(f"must be above 0, got {text!r}")
    return v


def training_size(model, override=None) -> tuple[int, int]:
    """(width, height) the networks run at: ``--size`` (a tuple, or the text WIDTHxHEIGHT), else the training
    size ``load_model`` read."""
    if override:
        return size_arg(override) if isinstance(override, str) else tuple(override)
    if getattr(model, "image_size", None) is not None:
        return tuple(int(v) for v in model.image_size)
    raise DataError("--size", "missing: these weights do not record their training size; give WIDTHxHEIGHT")


class SizeCheck:
    """Checks each image's (width, height) against the training size: smaller in either dimension is a
    DataError unless ``allow_upscale``; an aspect ratio more than 10 % off is one warning line per image size
    (naming its first image)."""

    def __init__(self, size, allow_upscale: bool = False, warn: Callable[[str], None] | None = None):
        self.size, self.allow_upscale = tuple(size), allow_upscale
        self.warn = warn or (lambda m: print(m, file=sys.stderr))
        self.warned: set = set()

    def __call__(self, path, img: np.ndarray) -> None:
        (W, H), (h, w) = self.size, img.shape[:2]
        if (w < W or h < H) and not self.allow_upscale:
            raise DataError(
                path, f"{w}x{h}, smaller than the training size {W}x{H}; pass --allow-upscale to resize it up"
            )
        r = (w / h) / (W / H)
        off = max(r, 1 / r) - 1
        if off > ASPECT_TOLERANCE and (w, h) not in self.warned:
            self.warned.add((w, h))
            self.warn(
                f"warning: {path}: aspect ratio of {w}x{h} differs from the training size {W}x{H}'s by "
                f"{100 * off:.0f} %: stretched to it (other images of this size not named)"
            )


def colour_disparity(disp: np.ndarray) -> np.ndarray:
    """Inverse depth as a colour picture (magma), scaled to its 95th percentile."""
    v = np.clip(disp / max(float(np.percentile(disp, 95)), 1e-9), 0, 1)
    return cv2.applyColorMap((v * 255).astype(np.uint8), cv2.COLORMAP_MAGMA)


def write_outputs(out: Path, stem: str, depth: np.ndarray) -> Path:
    """NAME.npy, NAME.png and NAME_disp.jpg under ``out``, each through a temporary name; returns NAME.png."""
    with atomic_output(out / f"{stem}.npy", suffix=".npy") as tmp:
        np.save(tmp, depth.astype(np.float32))
    with atomic_output(out / f"{stem}.png", suffix=".png") as tmp:
        write_depth_png(tmp, depth)
    with atomic_output(out / f"{stem}_disp.jpg", suffix=".jpg") as tmp:
        if not cv2.imwrite(str(tmp), colour_disparity(1.0 / depth)):
            raise DataError(out / f"{stem}_disp.jpg", "could not write the image")
    return out / f"{stem}.png"


@torch.no_grad()
def predict_depth(
    model, files: list[Path], size, out: Path, device, batch: int = 8, allow_upscale: bool = False, warn=None
) -> list[Path]:
    from tqdm import tqdm

    check = SizeCheck(size, allow_upscale, warn)
    written = []
    for k in tqdm(range(0, len(files), batch), desc="depth", disable=None, mininterval=2.0):
        chunk = files[k : k + batch]
        images = [read_image(p) for p in chunk]
        for p, img in zip(chunk, images):
            check(p, img)
        x = torch.stack([network_input(img, size) for img in images]).to(device)
        disp, _ = model.depth(x)
        for p, img, d in zip(chunk, images, disp[:, 0].cpu().numpy()):
            h, w = img.shape[:2]
            full = cv2.resize(d, (w, h), interpolation=cv2.INTER_LINEAR)  # disparity resized, then inverted
            depth = disp_to_depth(torch.from_numpy(full), model.opts.min_depth, model.opts.max_depth).numpy()
            written.append(write_outputs(out, p.stem, depth))
    return written


@cli_entry
def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("weights", type=Path, help="weights.pt of a training run")
    p.add_argument("images", type=Path, help="an image, or a folder of .png/.jpg images")
    p.add_argument("--out", type=Path, required=True, help="folder to write NAME.png, NAME.npy, NAME_disp.jpg")
    p.add_argument(
        "--size", type=size_arg, help="WIDTHxHEIGHT the network runs at (default: the training size in weights.pt)"
    )
    p.add_argument(
        "--allow-upscale", action="store_true", help="resize images smaller than the training size up (else refused)"
    )
    p.add_argument("--device", default="auto", help="auto (CUDA if present), cpu or cuda")
    p.add_argument("--batch", type=positive_int, default=8, help="images per forward pass")
    a = p.parse_args(argv)
    device = pick_device(a.device)
    model = load_model(a.weights, device)
    files = list_images(a.images)
    written = predict_depth(model, files, training_size(model, a.size), a.out, device, a.batch, a.allow_upscale)
    print(f"{len(written)} depth maps written to {a.out}", file=sys.stderr)


if __name__ == "__main__":
    main()
