"""Atomic output files: write to a temporary file in the target folder, then rename over the target."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

from .errors import InputError

__all__ = ["write_json", "write_text", "save_figure", "write_npz"]


def _target(path: str | Path) -> Path:
    path = Path(path)
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"{path}: folder {folder} does not exist")
    if path.is_dir():
        raise InputError(f"{path}: is a directory, expected a file name")
    return path


def _file_mode(path: Path) -> int:
    """The mode a newly created file would get (0666 less the umask), or the existing target's mode."""
    try:
        return path.stat().st_mode & 0o777
    except FileNotFoundError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _atomic(path: Path, write) -> None:
    mode = _file_mode(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent if str(path.parent) else ".", prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.chmod(tmp, mode)  # mkstemp makes 0600 files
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


def write_text(path: str | Path, text: str) -> None:
    """Write UTF-8 text atomically."""
    path = _target(path)
    _atomic(path, lambda fh: fh.write(text.encode("utf-8")))


def save_figure(fig, path: str | Path, *, dpi: int = 120) -> None:
    """Save a matplotlib figure atomically; the format follows the file's extension (png by default)."""
    path = _target(path)
    fmt = path.suffix.lstrip(".").lower() or "png"
    _atomic(path, lambda fh: fig.savefig(fh, format=fmt, dpi=dpi))


def write_npz(path: str | Path, arrays: dict) -> None:
    """Write numpy arrays as an uncompressed ``.npz`` archive, atomically.

    Parameters
    ----------
    path : str or Path
        The target file.
    arrays : dict
        Name → array.

    Raises
    ------
    InputError
        When the target's folder does not exist or the target is a directory.
    """
    import numpy as np

    path = _target(path)
    _atomic(path, lambda fh: np.savez(fh, **arrays))
