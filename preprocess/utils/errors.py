"""One error type for bad input, and a CLI wrapper that prints it without a traceback."""

from __future__ import annotations

import errno
import functools
import logging
import sys


class DataError(Exception):
    """Bad input data or configuration. The message names the file (or key) and the problem."""

    def __init__(self, path, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}")


def describe_os_error(err: OSError) -> str:
    """One readable cause of an operating-system error: read-only, disk full, locked by another run, ..."""
    text = str(err)
    if err.errno == errno.ENOSPC or "No space left" in text or "errno = 28" in text:
        return "no space left on the device (disk full)"
    if err.errno in (errno.EACCES, errno.EPERM) or "Permission denied" in text or "errno = 13" in text:
        return "permission denied (a read-only file or folder?)"
    if err.errno == errno.EROFS or "Read-only file system" in text or "errno = 30" in text:
        return "read-only file system"
    if "unable to lock file" in text or err.errno == errno.EAGAIN or "errno = 11" in text:
        return "locked by another process (another run writing or reading it?)"
    if err.errno == errno.ENOENT:
        return "no such file or folder"
    return err.strerror or (text.splitlines()[0] if text else type(err).__name__)


def os_error_line(err: OSError) -> str:
    """``FILE: cause`` for an operating-system error (h5py's name the file inside their message)."""
    import re

    name = err.filename
    if name is None:
        m = re.search(r"name = '([^']*)'", str(err))
        name = m.group(1) if m else "(unknown file)"
    return f"{name}: {describe_os_error(err)}"


def cli_entry(func):
    """Run ``func`` (a CLI main): a DataError, or an operating-system error (read-only, disk full, locked file),
    becomes one line on stderr naming the file, and exit status 2."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        try:
            return func(*args, **kwargs)
        except DataError as err:
            print(f"error: {err}", file=sys.stderr)
            sys.exit(2)
        except OSError as err:
            print(f"error: {os_error_line(err)}", file=sys.stderr)
            sys.exit(2)

    return wrapper


def sequence_parser(doc: str):
    """An argparse parser with the arguments every per-sequence stage takes: --manifest, --dataset, --sequence."""
    import argparse
    from pathlib import Path

    p = argparse.ArgumentParser(description=doc.splitlines()[0])
    p.add_argument("--manifest", type=Path, required=True, help="data manifest (YAML)")
    p.add_argument("--dataset", required=True, help="dataset name in the manifest")
    p.add_argument("--sequence", required=True, help="sequence (odometry) or drive (raw) name")
    return p


def get_logger(name: str = "preprocess") -> logging.Logger:
    """The package logger: one handler on stderr, ``[time name level] message``."""
    logger = logging.getLogger(name)
    if not logger.handlers:
        handler = logging.StreamHandler(sys.stderr)
        handler.setFormatter(logging.Formatter("[%(asctime)s %(name)s %(levelname)s] %(message)s", "%H:%M:%S"))
        logger.addHandler(handler)
        logger.setLevel(logging.INFO)
        logger.propagate = False
    return logger
