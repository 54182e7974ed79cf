"""Split lists: SfMLearner's and monodepth2's Eigen-style test lists and SfMLearner's static-frame list."""

from __future__ import annotations

from pathlib import Path

from preprocess.data import kitti
from preprocess.utils.errors import DataError


def parse_static_frames(path) -> dict[str, set[str]]:
    """SfMLearner's static-frame list (``DATE DRIVE FRAME`` lines) -> {drive: {frame id}}."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "static-frame list not found")
    out: dict[str, set[str]] = {}
    for lineno, line in enumerate(kitti.read_text_lines(path), 1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 3 or not kitti.RAW_DRIVE.match(parts[1]) or not parts[2].isdigit():
            raise DataError(path, f"line {lineno}: expected 'DATE DRIVE FRAME', got {line[:60]!r}")
        out.setdefault(parts[1], set()).add(f"{int(parts[2]):010d}")
    return out


def parse_split_file(path) -> list[tuple[str, str, str]]:
    """Eigen-style split list -> [(drive, frame id, camera)].

    Accepts SfMLearner lines (``2011_09_26/2011_09_26_drive_0002_sync/image_02/data/0000000069.png``) and
    monodepth2 lines (``2011_09_26/2011_09_26_drive_0002_sync 69 l``; l = image_02, r = image_03).
    """
    path = Path(path)
    if not path.is_file():
        raise DataError(path, "split file not found")
    out = []
    for lineno, line in enumerate(kitti.read_text_lines(path), 1):
        line = line.strip()
        if not line:
            continue
        parts = line.split()
        if len(parts) == 1:
            bits = parts[0].split("/")
            if len(bits) < 5 or bits[-2] != "data":
                raise DataError(path, f"line {lineno}: expected DATE/DRIVE/image_0N/data/FRAME.png, got {line[:60]!r}")
            out.append((bits[1], Path(bits[-1]).stem, bits[2]))
        elif len(parts) == 3 and parts[1].isdigit() and parts[2] in ("l", "r"):
            out.append(
                (parts[0].split("/")[-1], f"{int(parts[1]):010d}", "image_02" if parts[2] == "l" else "image_03")
            )
        else:
            raise DataError(path, f"line {lineno}: not an SfMLearner or monodepth2 split line: {line[:60]!r}")
    return out
