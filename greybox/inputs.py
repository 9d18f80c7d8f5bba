"""Reading input files: one place that turns file-system and parse failures into InputErrors naming the file."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from .errors import InputError

__all__ = ["read_text", "read_toml", "read_json", "read_document"]


def read_text(path: str | Path, *, what: str = "file", encoding: str = "utf-8") -> str:
    """The file's text; missing, a directory, unreadable or not UTF-8 is an InputError naming the path."""
    path = Path(path)
    try:
        return path.read_text(encoding=encoding)
    except FileNotFoundError:
        raise InputError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, expected a {what}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not UTF-8 text") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None


def read_toml(path: str | Path, *, what: str = "TOML file") -> dict:
    text = read_text(path, what=what)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: invalid TOML: {exc}") from None


def read_json(path: str | Path, *, what: str = "JSON file"):
    text = read_text(path, what=what)
    try:
        return json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: invalid JSON: {exc}") from None


def read_document(path: str | Path, *, what: str = "file"):
    """JSON for a .json file, TOML otherwise."""
    return read_json(path, what=what) if Path(path).suffix.lower() == ".json" else read_toml(path, what=what)
