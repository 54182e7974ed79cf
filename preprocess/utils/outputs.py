"""Where the workflow's stages may write, and how every output is written: under a temporary name of its own,
renamed onto the final name only when complete.

The temporary name is ``NAME.tmp.<pid>.<random>[suffix]``: two runs writing the same output at once (after a
``snakemake --unlock``) each write their own file, and neither removes the other's or a finished one. On any
error the temporary file (or folder) is removed and an existing output is left as it was.
"""

from __future__ import annotations

import contextlib
import os
import secrets
import shutil
from pathlib import Path

from preprocess.utils.errors import DataError, describe_os_error

# folders of the working directory the workflow's stages write into (the Snakefile's outputs, logs, benchmarks)
WRITABLE_FOLDERS = ("results", "resources", "logs", "benchmarks")


def temporary_path(path, suffix: str = "") -> Path:
    """A fresh temporary name beside ``path``: ``NAME.tmp.<pid>.<8 hex digits><suffix>``. ``suffix`` keeps an
    extension that a writer insists on (``.png`` for matplotlib, ``.npz`` for numpy)."""
    path = Path(path)
    return path.with_name(f"{path.name}.tmp.{os.getpid()}.{secrets.token_hex(4)}{suffix}")


def remove_quietly(path: Path) -> None:
    """Remove a temporary file or folder if it is there; errors (already gone, read-only) are ignored."""
    try:
        if path.is_dir() and not path.is_symlink():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)
    except OSError:
        pass


def make_parent(path) -> None:
    """Create the folder ``path`` goes into; a read-only or full disk is a DataError naming the folder."""
    parent = Path(path).parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise DataError(parent, f"cannot create the output folder: {describe_os_error(err)}") from None


@contextlib.contextmanager
def atomic_output(path, suffix: str = ""):
    """Yield a temporary path beside ``path`` to write; when the block ends without error it is renamed onto
    ``path``. On any error (an exception, an interruption) it is removed and ``path`` is left as it was."""
    path = Path(path)
    make_parent(path)
    tmp = temporary_path(path, suffix)
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        remove_quietly(tmp)
        raise


def write_text_atomic(path, text: str) -> None:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file."""
    with atomic_output(path) as tmp:
        tmp.write_text(text, encoding="utf-8")


def check_output_path(path, base=None) -> Path:
    """``path`` made absolute with its symlinks resolved; a DataError unless it lies inside one of the working
    folder's (``base``, default the current one) WRITABLE_FOLDERS. The workflow's stages call this on every
    output they are given before writing, so that no name from a manifest (``..``, a symlinked folder) leads a
    write outside them."""
    base = Path(base or Path.cwd()).resolve()
    resolved = Path(os.path.realpath(Path(path)))
    for folder in WRITABLE_FOLDERS:
        root = Path(os.path.realpath(base / folder))
        if resolved == root or root in resolved.parents:
            return resolved
    raise DataError(path, f"output outside {', '.join(f + '/' for f in WRITABLE_FOLDERS)} of {base}: refused")


def check_output_paths(*paths) -> None:
    """``check_output_path`` for each path given (None: an optional output not asked for)."""
    for p in paths:
        if p is not None:
            check_output_path(p)
