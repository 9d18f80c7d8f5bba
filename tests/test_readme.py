"""The README's Python examples run as written (from the project root, one namespace, in order)."""

import os
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_readme_python_blocks_run(monkeypatch):
    pytest.importorskip("control")
    blocks = re.findall(r"```python\n(.*?)```", (ROOT / "README.md").read_text(), flags=re.S)
    assert len(blocks) >= 2
    monkeypatch.chdir(ROOT)
    namespace: dict = {}
    for block in blocks:
        exec(compile(block, "README.md", "exec"), namespace)  # noqa: S102 - the README is ours
    assert namespace["report"].status == "converged"
    assert namespace["result"].nominal.stable
    assert namespace["sys"].dt == namespace["model"].Ts and os.path.isfile("data/seed_plant.toml")
