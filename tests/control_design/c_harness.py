"""Compile generated controller C with the system compiler and run it on a sequence (binary in, binary out)."""

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-pedantic", "-Werror", "-O2"]
CTYPES = {"double": ("double", np.float64), "float": ("float", np.float32), "q15": ("int16_t", np.int16),
          "q31": ("int32_t", np.int32)}

MAIN = """#include <stdio.h>
#include <stdint.h>
#include "{name}_controller.h"

int main(int argc, char **argv)
{{
    FILE *in, *out;
    {ctype} e, u;
    if (argc != 3) {{
        return 2;
    }}
    in = fopen(argv[1], "rb");
    out = fopen(argv[2], "wb");
    if (in == NULL || out == NULL) {{
        return 3;
    }}
    {name}_reset();
    while (fread(&e, sizeof e, 1, in) == 1) {{
        u = {name}_step(e);
        fwrite(&u, sizeof u, 1, out);
    }}
    fclose(in);
    fclose(out);
    return 0;
}}
"""


def cc():
    compiler = shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")
    if compiler is None:
        pytest.skip("no C compiler (cc) on this machine")
    return compiler


def build(folder: Path, numeric: str, name: str = "rs") -> Path:
    """Compile folder/<name>_controller.c with a main that streams samples; returns the executable."""
    ctype = CTYPES[numeric][0]
    (folder / "main.c").write_text(MAIN.format(name=name, ctype=ctype))
    exe = folder / "controller_run"
    proc = subprocess.run([cc(), *CFLAGS, "main.c", f"{name}_controller.c", "-o", str(exe)], cwd=folder,
                          capture_output=True, text=True)
    assert proc.returncode == 0 and not proc.stderr, proc.stderr
    return exe


def run(exe: Path, numeric: str, e: np.ndarray) -> np.ndarray:
    dtype = CTYPES[numeric][1]
    folder = exe.parent
    (folder / "in.bin").write_bytes(np.asarray(e, dtype=dtype).tobytes())
    proc = subprocess.run([str(exe), "in.bin", "out.bin"], cwd=folder, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return np.frombuffer((folder / "out.bin").read_bytes(), dtype=dtype)
