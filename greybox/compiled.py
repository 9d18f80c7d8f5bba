"""Native code for hot CasADi Functions: C code generation, the system C compiler, and a user cache.

:func:`compiled` turns a Function into an external one loaded from a shared library built from its generated C code.
The library is cached under the user cache directory (``$GREYBOX_CACHE_DIR``, else ``$XDG_CACHE_HOME/greybox``, else
``~/.cache/greybox``), keyed by a hash of the code, the compiler and its flags, so each graph is compiled once per
machine. Where no compiler works, or ``GREYBOX_NO_COMPILE=1`` is set, the Function is returned as it is and runs in
CasADi's virtual machine: same results, slower. Concurrent processes may compile the same graph; each writes its own
temporary file and renames it into place, so a half-written library is never loaded.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca

__all__ = ["compiled", "cache_dir", "compiler", "FLAGS", "bind"]

FLAGS = ("-O1", "-fPIC", "-shared")
COMPILE_TIMEOUT_S = 120


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """Ask Linux to send SIGTERM to this process when its parent dies (prctl PR_SET_PDEATHSIG); a no-op elsewhere."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, int(signal.SIGTERM), 0, 0, 0)  # 1 = PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _run_compiler(command: list[str]) -> None:
    """Run the C compiler so that it never outlives its purpose.

    The compiler driver starts its own children (cc1, as, ld), which a plain kill of the driver leaves running. So the
    command runs under coreutils' ``timeout``, which puts itself and the compiler in one process group, kills that
    group after COMPILE_TIMEOUT_S, and forwards a SIGTERM it receives to the whole group; ``timeout`` gets SIGTERM when
    greybox dies (PR_SET_PDEATHSIG) and when greybox stops the compile (Ctrl-C, any exception).
    """
    wrapper = shutil.which("timeout")
    full = [wrapper, "-s", "KILL", str(COMPILE_TIMEOUT_S), *command] if wrapper else command
    process = subprocess.Popen(full, stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=_die_with_parent)
    try:
        out, err = process.communicate(timeout=COMPILE_TIMEOUT_S + 10)
    except BaseException:
        process.terminate()  # timeout forwards it to the compiler's process group
        try:
            process.wait(timeout=5)
        except subprocess.TimeoutExpired:
            process.kill()
        raise
    if process.returncode != 0:
        raise subprocess.CalledProcessError(process.returncode, full, out, err)
_loaded: dict[str, ca.Function] = {}
_failures: dict[str, str] = {}


def cache_dir() -> Path:
    if os.environ.get("GREYBOX_CACHE_DIR"):
        return Path(os.environ["GREYBOX_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "greybox"


def compiler() -> str | None:
    """The C compiler to use ($CC, else cc or gcc on the PATH), or None."""
    for name in (os.environ.get("CC"), "cc", "gcc"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def _remove_stale(folder: Path, age_s: float = 3600.0) -> None:
    """Remove temporary compile folders older than ``age_s`` (left by a process killed with SIGKILL mid-compile)."""
    import time

    now = time.time()
    for tmp in folder.glob("tmp*"):
        try:
            if tmp.is_dir() and now - tmp.stat().st_mtime > age_s:
                shutil.rmtree(tmp, ignore_errors=True)
        except OSError:
            pass


def compiled(function: ca.Function, *, with_jacobian: bool = False, optimize: str = "-O1") -> ca.Function:
    """A natively compiled equivalent of ``function`` (an SX Function), or ``function`` itself as the fallback.

    With ``with_jacobian`` the library also holds ``function.jacobian()``, which CasADi finds by name, so the external
    Function stays differentiable (first order) in larger graphs. ``optimize`` is the compiler's optimisation flag:
    -O1 compiles large graphs in about a second; small hot loops (a PAA step) are worth -O3.
    """
    if os.environ.get("GREYBOX_NO_COMPILE", "") not in ("", "0"):
        return function
    cc = compiler()
    if cc is None:
        _failures[function.name()] = "no C compiler found"
        return function
    generator = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False})
    generator.add(function)
    if with_jacobian:
        generator.add(function.jacobian())
    source = generator.dump()
    flags = (optimize, *FLAGS[1:])
    key = hashlib.sha256("\0".join([source, cc, *flags, ca.__version__]).encode()).hexdigest()[:20]
    folder = cache_dir()
    library = folder / f"{function.name()}_{key}.so"
    if str(library) in _loaded and library.exists():
        return _loaded[str(library)]
    try:
        if not library.exists():
            folder.mkdir(parents=True, exist_ok=True)
            _remove_stale(folder)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                src = Path(tmp) / f"{function.name()}.c"
                src.write_text(source)
                out = Path(tmp) / "lib.so"
                _run_compiler([cc, *flags, str(src), "-o", str(out), "-lm"])
                os.replace(out, library)
        external = ca.external(function.name(), str(library))
    except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
        _failures[function.name()] = f"{type(exc).__name__}: {exc}"
        return function
    _loaded[str(library)] = external
    return external


class _Bound:
    """A CasADi function with numpy memory bound to its inputs and outputs; calling it evaluates in place."""

    def __init__(self, buffer, evaluate, arrays):
        self._buffer, self._evaluate, self._arrays = buffer, evaluate, arrays  # the buffer and arrays must outlive it

    def __call__(self) -> None:
        self._evaluate()


def bind(function: ca.Function, inputs: list, outputs: list):
    """Bind numpy arrays to every input and output of ``function`` through CasADi's buffer interface, so that
    evaluating reads and writes them in place (no conversion to and from DM, which for a compiled chunk of samples
    costs more than the computation). Each array must be contiguous float64 holding the matrix in CasADi's
    column-major order: a row-major N × n array is the n × N matrix. Returns a callable that evaluates, or None when
    the function has no buffer interface (the caller then calls it plainly).

    Parameters
    ----------
    function : casadi.Function
    inputs, outputs : list of numpy.ndarray
        One array per input and per output, each of the nonzero count of its slot.

    Returns
    -------
    callable or None
    """
    if not hasattr(function, "buffer"):
        return None
    import numpy as np

    buf, evaluate = function.buffer()
    arrays = list(inputs) + list(outputs)
    for k, array in enumerate(arrays):
        flat = np.ravel(array, order="K")
        if flat.dtype != np.float64 or not np.shares_memory(flat, array) or flat.size != (
                function.nnz_in(k) if k < len(inputs) else function.nnz_out(k - len(inputs))):
            raise ValueError(f"bind: array {k} must be contiguous float64 with the slot's {flat.size} entries")
        (buf.set_arg if k < len(inputs) else buf.set_res)(k if k < len(inputs) else k - len(inputs), memoryview(flat))
    return _Bound(buf, evaluate, arrays)
