"""The system C compiler for the export tests (skip without one)."""

import shutil

import pytest


def cc():
    compiler = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if compiler is None:
        pytest.skip("no C compiler (cc) on this machine")
    return compiler
