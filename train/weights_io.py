"""Saving and loading the project's weights.pt and checkpoint.pt without running code from the file.

Both hold only tensors, numbers, strings, None and plain containers (dict, list, tuple): ``save_weights_file``
refuses anything else, and ``load_weights_file`` reads with ``torch.load(weights_only=True)``, which refuses
pickled code and classes, then checks the keys. A file that is not one of the project's is a DataError
``FILE: not a weights file of this project (what it is)``.
"""

from __future__ import annotations

import hashlib
import io
import pickle
import re
import warnings
from pathlib import Path

import torch

from preprocess.utils.errors import DataError
from preprocess.utils.outputs import atomic_output

WEIGHTS_KEYS = ("encoder", "decoder", "options")
CHECKPOINT_KEYS = ("model", "optimizer", "step", "options")
KINDS = {"weights": "weights file", "checkpoint": "training checkpoint"}


def plain_problem(obj, where: str = "") -> str | None:
    """Where ``obj`` holds something other than tensors, numbers, strings, None, dicts, lists and tuples (the
    types ``weights_only`` loads); None when it holds nothing else."""
    if obj is None or isinstance(obj, (bool, int, float, str, torch.Tensor, torch.device, torch.dtype)):
        return None
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not isinstance(k, (str, int)):
                return f"{where or 'top level'}: key of type {type(k).__name__}"
            p = plain_problem(v, f"{where}.{k}" if where else str(k))
            if p:
                return p
        return None
    if isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            p = plain_problem(v, f"{where}[{i}]")
            if p:
                return p
        return None
    return f"{where or 'top level'}: {type(obj).__module__}.{type(obj).__name__}"


def save_weights_file(obj: dict, path) -> None:
    """``torch.save`` under a temporary name, renamed when complete; a value ``weights_only`` would refuse to
    load is a TypeError (a bug of the caller, caught before anything is written)."""
    problem = plain_problem(obj)
    if problem:
        raise TypeError(f"{path}: not saved, it would not load with weights_only=True ({problem})")
    with atomic_output(path) as tmp:
        with open(tmp, "wb") as fh:  # an OSError naming the file (torch's own open raises RuntimeError)
            torch.save(obj, fh)


def _refusal(err: Exception) -> str:
    text = str(err)
    m = re.search(r"GLOBAL ([\w.]+)", text)
    if isinstance(err, pickle.UnpicklingError) and m:
        return f"a pickle with code or classes weights_only refuses: {m.group(1)}"
    return "not a PyTorch file"


def load_weights_file(path, expect: str = "weights", map_location="cpu") -> dict:
    """The dict of a weights.pt (``expect="weights"``: keys encoder, decoder, options) or of a checkpoint.pt
    (``"checkpoint"``: model, optimizer, step, options), loaded with ``weights_only=True``; anything else is a
    DataError naming the file and what it is."""
    return _read(path, expect, map_location)[0]


def read_weights_file(path, expect: str = "weights", map_location="cpu") -> tuple[dict, str]:
    """``load_weights_file``'s dict and the sha256 (hex) of the bytes it was loaded from: the file is read once,
    so the digest names exactly what was loaded even if the file is replaced meanwhile."""
    obj, data = _read(path, expect, map_location)
    return obj, hashlib.sha256(data).hexdigest()


def _read(path, expect: str, map_location) -> tuple[dict, bytes]:
    """The checked dict of a weights or checkpoint file and the bytes it was loaded from."""
    path = Path(path)
    kind = KINDS[expect]

    def refuse(what: str) -> DataError:
        return DataError(path, f"not a {kind} of this project ({what})")

    if path.is_dir():
        raise refuse("a folder")
    if not path.is_file():
        raise DataError(path, f"{kind} not found")
    data = path.read_bytes()
    try:
        with warnings.catch_warnings():  # torch warns about pickle protocols of foreign files
            warnings.simplefilter("ignore")
            obj = torch.load(io.BytesIO(data), map_location=map_location, weights_only=True)
    except OSError:
        raise
    except Exception as err:  # UnpicklingError, EOFError, KeyError, RuntimeError (zip), ...: not ours
        raise refuse(_refusal(err)) from None
    if not isinstance(obj, dict):
        raise refuse(f"a {type(obj).__name__}, not a dict")
    if expect == "weights" and "encoder" not in obj and all(k in obj for k in CHECKPOINT_KEYS):
        raise refuse("a training checkpoint: use weights.pt")
    if expect == "checkpoint" and "model" not in obj and all(k in obj for k in WEIGHTS_KEYS):
        raise refuse("the networks of a finished run, weights.pt")
    missing = [k for k in (WEIGHTS_KEYS if expect == "weights" else CHECKPOINT_KEYS) if k not in obj]
    if missing:
        raise refuse(f"a dict without the key{'s' if len(missing) > 1 else ''} {', '.join(missing)}")
    if not isinstance(obj["options"], dict):
        raise refuse(f"options of type {type(obj['options']).__name__}, not a dict")
    if expect == "checkpoint" and (isinstance(obj["step"], bool) or not isinstance(obj["step"], int)):
        raise refuse(f"step {obj['step']!r} is not an integer")
    return obj, data


def one_line(err: Exception) -> str:
    """An exception's message on one line of at most 200 characters (a state-dict mismatch lists every key)."""
    text = " ".join(line.strip() for line in str(err).splitlines() if line.strip()) or type(err).__name__
    return text if len(text) <= 200 else text[:197] + "..."


def refuse_networks(path, expect: str, err: Exception) -> DataError:
    """The DataError for a file whose options or networks do not load into the model they describe."""
    return DataError(
        path, f"not a {KINDS[expect]} of this project (its networks or options do not load: {one_line(err)})"
    )
