"""The one module that reads and writes the HDF5 caches (features.h5, matches.h5).

features.h5: a group per frame id (``000042``) with ``keypoints`` (N x 2 float32, pixel x, y in the original
image; (0, 0) is the centre of the top-left pixel, OpenCV's convention), ``scales`` (N float32, SIFT
keypoint diameter in pixels), ``orientations`` (N float32, degrees), ``responses`` (N float32),
``descriptors`` (N x 128 uint8) and an ``image_size`` attribute (width, height).

matches.h5: a group per pair named by ``pair_key(i, j)`` (``000041/000042``, lower id first) with
``matches`` (M x 2 int32: keypoint index in the lower frame, in the higher frame; putative, after the ratio
and mutual tests), ``inliers`` (M bool), ``F`` (3 x 3 float64, x_hi^T F x_lo = 0 in pixels of the original
images), ``sampson`` (M float32, Sampson distance to F in pixels) and attributes: counts, verified, reason.

Both files carry root attributes ``schema_version``, ``code_version``, ``settings`` (JSON) and
``complete``; they are written under a temporary name and renamed when complete (``atomic_h5``).
"""

from __future__ import annotations

import contextlib
import errno
import io
import json
from pathlib import Path

import h5py
import numpy as np

from preprocess.utils.errors import DataError, describe_os_error
from preprocess.utils.outputs import atomic_output

SCHEMA_VERSION = 1


def frame_order(frame_id: str):
    """Sort key of frame ids: numeric ids (ASCII digits) in numeric order, then the others in string order. The
    order of a sequence's frames, of features.h5's groups and of a pair's (lower, higher) frames."""
    return (0, int(frame_id), frame_id) if frame_id.isascii() and frame_id.isdigit() else (1, 0, frame_id)


def string_array(strings) -> np.ndarray:
    """``strings`` (any shape of str) as fixed-length UTF-8 bytes that h5py stores as UTF-8 strings (a frame id
    ``bild ä 0`` as well as ``000042``); read back with ``read_strings``. Fixed length, not h5py's
    variable-length strings: reading gives a plain bytes array, which numpy saves without pickling."""
    arr = np.asarray(strings, dtype=object)
    encoded = np.vectorize(lambda s: str(s).encode("utf-8"), otypes=[object])(arr) if arr.size else arr
    length = max([1, *(len(b) for b in encoded.ravel())])
    return np.array(encoded.tolist(), dtype=h5py.string_dtype("utf-8", length)).reshape(arr.shape)


def write_strings(f: h5py.File | h5py.Group, name: str, strings) -> h5py.Dataset:
    """Create dataset ``name`` holding ``strings`` as UTF-8 (``string_array``)."""
    return f.create_dataset(name, data=string_array(strings))


def read_strings(dataset: h5py.Dataset) -> list:
    """A string dataset as (nested) lists of str: UTF-8 (``write_strings``) or the ASCII bytes older files hold."""
    raw = dataset[()]

    def decode(v):
        return v.decode("utf-8") if isinstance(v, bytes) else str(v)

    if isinstance(raw, np.ndarray):
        return np.vectorize(decode, otypes=[object])(raw).tolist() if raw.size else raw.astype(str).tolist()
    return decode(raw)


def pair_key(i: str, j: str) -> str:
    """HDF5 group name of the pair of frames i and j: ``lower/higher`` (numeric order for numeric ids)."""
    i, j = str(i), str(j)
    if i == j:
        raise ValueError(f"a pair needs two different frames, got {i!r} twice")
    lo, hi = sorted((i, j), key=frame_order)
    return f"{lo}/{hi}"


SNIPPET_LENGTH = 3  # frames per training snippet by default: the target and one frame either side


def snippet_pairs(frame_ids, snippet_length: int) -> list[tuple[str, str]]:
    """The unordered frame pairs a training snippet needs: each frame with the frames up to
    (snippet_length - 1) / 2 ahead (3 -> t+1, 5 -> t+1 and t+2), each pair once, in sequence order."""
    if snippet_length < 2 or snippet_length % 2 == 0:
        raise ValueError(f"snippet length must be odd and at least 3, got {snippet_length}")
    reach = (snippet_length - 1) // 2
    ids = list(frame_ids)
    return [(ids[t], ids[t + d]) for t in range(len(ids)) for d in range(1, reach + 1) if t + d < len(ids)]


class _GuardedFile(io.RawIOBase):
    """An unbuffered file for h5py's ``fileobj`` driver that never reports a write error to HDF5: the first
    OSError (a full disk, a quota) is kept in ``failed`` and later writes are skipped. HDF5 cannot recover
    from a failed write (it crashes in its next flush), so the writer checks ``failed`` after closing."""

    def __init__(self, path):
        super().__init__()
        self.raw = open(path, "w+b", buffering=0)
        self.failed: OSError | None = None

    def readable(self):
        return True

    def writable(self):
        return True

    def seekable(self):
        return True

    def seek(self, offset, whence=io.SEEK_SET):
        return self.raw.seek(offset, whence)

    def tell(self):
        return self.raw.tell()

    def readinto(self, buffer):
        return self.raw.readinto(buffer)

    def write(self, data):
        n = len(memoryview(data).cast("B"))
        if self.failed is None:
            try:
                written = self.raw.write(data)
                if written == n:
                    return n
                self.raw.seek(n - (written or 0), io.SEEK_CUR)
                raise OSError(errno.ENOSPC, "short write")
            except OSError as err:
                self.failed = err
                return n
        self.raw.seek(n, io.SEEK_CUR)
        return n

    def truncate(self, size=None):
        try:
            return self.raw.truncate(size)
        except OSError as err:
            self.failed = self.failed or err
            return size

    def close(self):
        try:
            self.raw.close()
        except OSError as err:
            self.failed = self.failed or err
        super().close()


def snippet_windows(n: int, length: int) -> list[list[int]]:
    """Every window of ``length`` consecutive frame indices of an ``n``-frame sequence, in order: the training
    snippets before the cache drops those with an unverified pair or a static frame."""
    half = (length - 1) // 2
    return [list(range(t - half, t + half + 1)) for t in range(half, n - half)]


@contextlib.contextmanager
def atomic_h5(path, settings: dict, code: str, kind: str):
    """Open a temporary file beside ``path`` for writing (``outputs.atomic_output``: a name of its own per run);
    on success mark it complete and rename it to ``path``. On any error, a full disk included (a DataError
    naming the file), the temporary file is removed and an existing ``path`` is left as it was."""
    with atomic_output(path) as tmp:
        guarded = _GuardedFile(tmp)
        try:
            with h5py.File(guarded, "w", libver="latest") as f:
                f.attrs["kind"] = kind
                f.attrs["schema_version"] = SCHEMA_VERSION
                f.attrs["code_version"] = code
                f.attrs["settings"] = json.dumps(settings, sort_keys=True)
                f.attrs["complete"] = False
                yield f
                f.attrs["complete"] = True
        finally:
            guarded.close()
        if guarded.failed is not None:
            raise DataError(path, f"could not be written: {describe_os_error(guarded.failed)}")


def open_cache(path, kind: str) -> h5py.File:
    """Open a finished cache read-only; a missing, truncated, unfinished or wrong-schema file raises DataError."""
    path = Path(path)
    if not path.is_file():
        raise DataError(path, f"{kind} cache not found")
    try:
        f = h5py.File(path, "r")
    except OSError as err:
        if "unable to lock file" in str(err):
            raise DataError(path, describe_os_error(err)) from None
        raise DataError(path, f"not a readable HDF5 file (truncated or corrupt?): {err}") from None
    problem = None
    if f.attrs.get("kind") != kind:
        problem = f"is a {f.attrs.get('kind')!r} file, expected {kind!r}"
    elif int(f.attrs.get("schema_version", -1)) != SCHEMA_VERSION:
        problem = f"schema version {f.attrs.get('schema_version')} (this code reads {SCHEMA_VERSION}); rebuild it"
    elif not bool(f.attrs.get("complete", False)):
        problem = "was not completely written (interrupted run?); rebuild it"
    if problem:
        f.close()
        raise DataError(path, problem)
    return f


def settings_of(f: h5py.File) -> dict:
    return json.loads(f.attrs["settings"])


# ------------------------------------------------------------------------------------------------ features
def write_frame_features(f: h5py.File, frame_id: str, feats: dict, image_size) -> None:
    g = f.create_group(frame_id)
    g.create_dataset("keypoints", data=np.asarray(feats["keypoints"], np.float32).reshape(-1, 2))
    for k in ("scales", "orientations", "responses"):
        g.create_dataset(k, data=np.asarray(feats[k], np.float32).reshape(-1))
    g.create_dataset("descriptors", data=np.asarray(feats["descriptors"], np.uint8).reshape(-1, 128))
    g.attrs["image_size"] = np.asarray(image_size, np.int64)


FEATURE_FIELDS = ("keypoints", "scales", "orientations", "responses", "descriptors")


def read_array(f: h5py.File | h5py.Group, path: str) -> np.ndarray:
    """The whole dataset at ``path`` (numeric) under the file or group ``f``, by h5py's low-level API: half the
    time of ``f[path][()]``, whose per-call overhead dominates the small datasets of a frame or a pair."""
    d = h5py.h5d.open(f.id, path.encode())
    out = np.empty(d.shape, d.dtype)
    if out.size:
        d.read(h5py.h5s.ALL, h5py.h5s.ALL, out)
    return out


def _read_attribute(g: h5py.Group, name: str):
    """An attribute of ``g``: numbers and booleans by the low-level API (about 90 against 110 us for
    ``g.attrs[name]``), strings through h5py's attribute manager."""
    a = h5py.h5a.open(g.id, name.encode())
    if a.dtype.kind in "biuf":
        out = np.empty(a.shape, a.dtype)
        a.read(out)
        return out.item() if out.ndim == 0 else out
    v = g.attrs[name]
    return v.item() if hasattr(v, "item") else v


def read_frame_features(f: h5py.File, frame_id: str, fields=FEATURE_FIELDS, image_size: bool = True) -> dict:
    """One frame's features (the datasets named in ``fields``, each a read of its own) and, with
    ``image_size``, its image size."""
    if frame_id not in f:
        raise DataError(f.filename, f"no features for frame {frame_id}")
    out = {k: read_array(f, f"{frame_id}/{k}") for k in fields}
    if image_size:
        out["image_size"] = tuple(int(v) for v in f[frame_id].attrs["image_size"])
    return out


def frame_ids(f: h5py.File) -> list[str]:
    return sorted(f.keys(), key=frame_order)


# ------------------------------------------------------------------------------------------------- matches
def write_pair(f: h5py.File, i: str, j: str, result: dict) -> None:
    """Write one verified pair. ``result`` holds matches (M x 2, indices into i then j), inliers, F (x_j^T F x_i = 0),
    sampson, verified, reason; if i is the higher frame the pair is flipped to the stored orientation."""
    key = pair_key(i, j)
    matches = np.asarray(result["matches"], np.int32).reshape(-1, 2)
    F = np.asarray(result["F"], np.float64)
    if key != f"{i}/{j}":
        matches = matches[:, ::-1]
        F = F.T
    g = f.create_group(key)
    g.create_dataset("matches", data=matches)
    g.create_dataset("inliers", data=np.asarray(result["inliers"], bool).reshape(-1))
    g.create_dataset("F", data=F)
    g.create_dataset("sampson", data=np.asarray(result["sampson"], np.float32).reshape(-1))
    g.attrs["num_putative"] = len(matches)
    g.attrs["num_inliers"] = int(np.count_nonzero(result["inliers"]))
    g.attrs["verified"] = bool(result["verified"])
    g.attrs["reason"] = str(result.get("reason", ""))
    g.attrs["iterations"] = int(result.get("iterations", 0))


PAIR_FIELDS = ("matches", "inliers", "F", "sampson")
PAIR_ATTRS = ("num_putative", "num_inliers", "verified", "reason", "iterations")


def read_pair(f: h5py.File, i: str, j: str, fields=PAIR_FIELDS, attrs=PAIR_ATTRS) -> dict:
    """Read a pair in the order asked: matches[:, 0] indexes frame i, and x_j^T F x_i = 0. ``fields`` and
    ``attrs``: the datasets and attributes to read (each is a read of its own; all by default)."""
    key = pair_key(i, j)
    try:
        g = h5py.Group(h5py.h5o.open(f.id, key.encode()))
    except KeyError:
        raise DataError(f.filename, f"no pair {key} (was it matched with another snippet length?)") from None
    out = {k: read_array(g, k) for k in fields}
    for k in attrs:
        out[k] = _read_attribute(g, k)
    if key != f"{i}/{j}":
        if "matches" in out:
            out["matches"] = out["matches"][:, ::-1].copy()
        if "F" in out:
            out["F"] = out["F"].T.copy()
    return out


def pair_keys(f: h5py.File) -> list[tuple[str, str]]:
    out = []
    for lo in f.keys():
        for hi in f[lo].keys():
            out.append((lo, hi))
    return sorted(out, key=lambda p: (frame_order(p[0]), frame_order(p[1])))
