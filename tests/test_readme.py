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


def test_readme_identify_example_runs_as_written(tmp_path):
    """The identify example of the README, on the shipped record, from the project root (outputs moved to tmp)."""
    import json
    import shlex
    import shutil
    import subprocess

    text = (ROOT / "README.md").read_text().replace("\\\n", " ")
    line = next(ln for ln in text.splitlines() if ln.startswith("greybox identify data/seed_plant.toml data/seed_record"))
    args = [str(tmp_path / a) if a in ("id.json", "id.png") else a for a in shlex.split(line)]
    proc = subprocess.run([shutil.which("greybox"), *args[1:]], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((tmp_path / "id.json").read_text())
    assert doc["status"] == "converged" and (tmp_path / "id.png").exists()
    assert "theta1=0.3" in line  # θ̂(0) away from the truth


def test_shipped_seed_record_is_what_its_generator_writes(tmp_path):
    import subprocess
    import sys

    subprocess.run([sys.executable, str(ROOT / "data" / "make_seed_record.py"), str(tmp_path)], check=True,
                   capture_output=True, timeout=120)
    for name in ("seed_record.csv", "seed_controller.toml"):
        assert (tmp_path / name).read_bytes() == (ROOT / "data" / name).read_bytes()


def test_readme_codegen_example_runs_as_written(tmp_path):
    """The codegen shell example (design, generate Q15 sos, compile a main with cc, run): from a copy of data/."""
    import shutil
    import subprocess
    import sys

    if shutil.which("cc") is None:
        pytest.skip("no C compiler")
    text = (ROOT / "README.md").read_text()
    section = text[text.index("### `greybox codegen"):]
    block = re.search(r"```sh\n(.*?)```", section, flags=re.S).group(1)
    shutil.copytree(ROOT / "data", tmp_path / "data")
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}")
    proc = subprocess.run(["bash", "-e", "-c", block], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                          env=env)
    assert proc.returncode == 0, proc.stderr
    values = [int(v) for v in proc.stdout.split()[-5:]]  # the program's output follows the commands' reports
    assert len(values) == 5 and values[0] != 0
    assert (tmp_path / "q.json").exists() and (tmp_path / "gen" / "rs_controller.c").exists()
