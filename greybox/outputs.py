"""Atomic output files: write to a temporary file in the target folder, then rename over the target."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from .errors import InputError

__all__ = ["write_json", "save_figure"]


def _target(path: str | Path) -> Path:
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{path}: folder {folder} does not exist")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a file name")
    return path


def _atomic(path: Path, write) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_json(path: str | Path, data: dict) -> None:
    """Write ``data`` as indented JSON (strict: NaN and inf are refused), atomically."""
    path = _target(path)
    text = json.dumps(data, indent=2, allow_nan=False) + "\n"
    _atomic(path, lambda fh: fh.write(text.encode("utf-8")))


def save_figure(fig, path: str | Path, *, dpi: int = 120) -> None:
    """Save a matplotlib figure atomically; the format follows the file's extension (png by default)."""
    path = _target(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    _atomic(path, lambda fh: fig.savefig(fh, format=fmt, dpi=dpi))
