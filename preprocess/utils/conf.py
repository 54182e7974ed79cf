"""Stage settings: a stage's defaults live in its module (``DEFAULT_CONF``) and are merged with the given settings
in one place, here."""

from __future__ import annotations

import copy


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
