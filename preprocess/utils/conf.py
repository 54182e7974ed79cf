"""Stage settings: a stage's defaults live in its module (``DEFAULT_CONF``) and are merged with the given settings
in one place, here."""

from __future__ import annotations

import copy
import json
import math


def merge_conf(defaults: dict, conf: dict | None, where: str = "conf") -> dict:
    """``defaults`` updated by ``conf``, recursively for nested dicts; a key absent from ``defaults`` is an error
    (a misspelt setting would otherwise be ignored). Neither argument is modified."""
    out = copy.deepcopy(defaults)
    for key, value in (conf or {}).items():
        if key not in defaults:
            raise ValueError(f"{where}: unknown setting {key!r} (known: {', '.join(sorted(defaults))})")
        if isinstance(defaults[key], dict) and isinstance(value, dict):
            out[key] = merge_conf(defaults[key], value, f"{where}.{key}")
        else:
            out[key] = copy.deepcopy(value)
    return out


def non_finite_keys(obj, where: str = "") -> list[str]:
    """The key paths (``ransac.threshold``, ``distortion[2]``) of every NaN or infinite number in ``obj``
    (nested dicts and lists), which a schema's ``number`` type lets through."""
    if isinstance(obj, bool):
        return []
    if isinstance(obj, float):
        return [] if math.isfinite(obj) else [where or "(top level)"]
    if isinstance(obj, dict):
        return [k for key, v in obj.items() for k in non_finite_keys(v, f"{where}.{key}" if where else str(key))]
    if isinstance(obj, (list, tuple)):
        return [k for i, v in enumerate(obj) for k in non_finite_keys(v, f"{where}[{i}]")]
    return []


def parse_conf_json(text: str, where: str = "--conf") -> dict:
    """A stage's ``--conf`` JSON object; invalid JSON, another type or a NaN / Infinity is a DataError."""
    from preprocess.utils.errors import DataError

    def refuse(constant):
        raise DataError(where, f"{constant} is not a finite number")

    try:
        conf = json.loads(text, parse_constant=refuse)
    except json.JSONDecodeError as err:
        raise DataError(where, f"not valid JSON: {err}") from None
    if not isinstance(conf, dict):
        raise DataError(where, f"expected a JSON object, got {type(conf).__name__}")
    return conf
