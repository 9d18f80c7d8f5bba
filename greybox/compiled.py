"""Native code for hot CasADi Functions: C code generation, the system C compiler, and a user cache.

:func:`compiled` turns a Function into an external one loaded from a shared library built from its generated C code.
The library is cached under the user cache directory (``$GREYBOX_CACHE_DIR``, else ``$XDG_CACHE_HOME/greybox``, else
``~/.cache/greybox``), keyed by a hash of the code, the compiler and its flags, so each graph is compiled once per
machine. Where no compiler works, or ``GREYBOX_NO_COMPILE=1`` is set, the Function is returned as it is and runs in
CasADi's virtual machine: same results, slower. Concurrent processes may compile the same graph; each writes its own
temporary file and renames it into place, so a half-written library is never loaded.

:func:`compiled_loop` is one native function that runs a step (x, z) ↦ (x_next, o) over m samples, :func:`bind`
evaluates a Function on numpy memory in place, and :class:`ChunkRunners` runs a recursion over a record in chunks with
them (the compiled loop for full chunks, a fold of the compiled step for the last one): the chunk runner of every
compiled recursion (the PAA laws, the MIMO law, the output-error fit's loop simulator).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import casadi as ca
import numpy as np

__all__ = ["compiled", "compiled_loop", "is_loop_step", "cache_dir", "compiler", "FLAGS", "bind", "ChunkRunners"]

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
    generator = ca.CodeGenerator(f"{function.name()}.c", {"with_header": False})
    generator.add(function)
    if with_jacobian:
        generator.add(function.jacobian())
    return _build(function.name(), generator.dump(), optimize) or function


def _build(name: str, source: str, optimize: str, cached_only: bool = False) -> ca.Function | None:
    """Compile C ``source`` defining the external function ``name`` (cached by a hash of the source, the compiler and
    its flags) and load it; None when there is no compiler or the build fails (the reason is kept in _failures), or
    with ``cached_only`` when the library is not built yet."""
    cc = compiler()
    if cc is None:
        _failures[name] = "no C compiler found"
        return None
    flags = (optimize, *FLAGS[1:])
    key = hashlib.sha256("\0".join([source, cc, *flags, ca.__version__]).encode()).hexdigest()[:20]
    folder = cache_dir()
    library = folder / f"{name}_{key}.so"
    if str(library) in _loaded and library.exists():
        return _loaded[str(library)]
    if cached_only and not library.exists():
        return None
    try:
        if not library.exists():
            folder.mkdir(parents=True, exist_ok=True)
            _remove_stale(folder)
            with tempfile.TemporaryDirectory(dir=folder) as tmp:
                src = Path(tmp) / f"{name}.c"
                src.write_text(source)
                out = Path(tmp) / "lib.so"
                _run_compiler([cc, *flags, str(src), "-o", str(out), "-lm"])
                os.replace(out, library)
        external = ca.external(name, str(library))
    except (OSError, subprocess.SubprocessError, RuntimeError) as exc:
        _failures[name] = f"{type(exc).__name__}: {exc}"
        return None
    _loaded[str(library)] = external
    return external


def is_loop_step(step: ca.Function) -> bool:
    """Whether :func:`compiled_loop` can run ``step``: (x, z) ↦ (x_next, o), two inputs and two outputs, dense column
    vectors (a step with more inputs, e.g. the model's matrices as parameters, is folded instead).

    Parameters
    ----------
    step : casadi.Function

    Returns
    -------
    bool
    """
    return step.n_in() == 2 and step.n_out() == 2 and all(
        sp.is_dense() and sp.size2() == 1 for sp in (step.sparsity_in(0), step.sparsity_in(1), step.sparsity_out(0),
                                                     step.sparsity_out(1)))


def compiled_loop(step: ca.Function, m: int, *, optimize: str = "-O3", cached_only: bool = False) -> ca.Function | None:
    """One native function that runs ``step`` over m samples: (x, Z) ↦ (x after the m-th step, [o(1) … o(m)]).

    ``step`` is an SX or MX Function (x, z) ↦ (x_next, o) of dense column vectors. CasADi's ``fold`` does the same through
    nested accumulator functions that copy the whole state out at every sample; here the generated step is called in a
    plain C loop that swaps two state buffers and reads z(k), writes o(k) in place, so a step costs its own arithmetic
    and a call. The library is built and cached like :func:`compiled`; None without a compiler (or with
    ``GREYBOX_NO_COMPILE``), so the caller folds instead. ``cached_only``: return the library only when it is
    already built (no compile), else None.
    """
    if not is_loop_step(step):
        raise ValueError("compiled_loop needs a step (x, z) -> (x_next, o) of dense column vectors")
    if os.environ.get("GREYBOX_NO_COMPILE", "") not in ("", "0"):
        return None
    m = int(m)
    name = f"{step.name()}_loop{m}"
    symbols = step.sx_in() if step.is_a("SXFunction") else step.mx_in()
    inner = ca.Function(f"{name}_step", symbols, step.call(symbols))  # a name of its own in the library
    generator = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    generator.add(inner)
    nx, nz, no = step.nnz_in(0), step.nnz_in(1), step.nnz_out(1)
    sz_arg, sz_res, sz_iw, sz_w = inner.sz_arg(), inner.sz_res(), inner.sz_iw(), inner.sz_w()
    names = ", ".join(f'"{step.name_in(i)}"' for i in range(2)), ", ".join(f'"{step.name_out(i)}"' for i in range(2))
    driver = f"""
static const casadi_int {name}_sx[3] = {{{nx}, 1, 1}};
static const casadi_int {name}_sz[3] = {{{nz}, {m}, 1}};
static const casadi_int {name}_so[3] = {{{no}, {m}, 1}};
static const char* {name}_in_names[2] = {{{names[0]}}};
static const char* {name}_out_names[2] = {{{names[1]}}};

CASADI_SYMBOL_EXPORT int {name}(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem) {{
  const casadi_real** arg1 = arg + 2;
  casadi_real** res1 = res + 2;
  casadi_real *xa = w + {sz_w}, *xb = xa + {nx}, *t;
  casadi_int i, k;
  for (i = 0; i < {nx}; ++i) xa[i] = arg[0] ? arg[0][i] : 0;
  for (k = 0; k < {m}; ++k) {{
    arg1[0] = xa;
    arg1[1] = arg[1] ? arg[1] + k * {nz} : 0;
    res1[0] = xb;
    res1[1] = res[1] ? res[1] + k * {no} : 0;
    if ({name}_step(arg1, res1, iw, w, 0)) return 1;
    t = xa; xa = xb; xb = t;
  }}
  if (res[0]) for (i = 0; i < {nx}; ++i) res[0][i] = xa[i];
  return 0;
}}
CASADI_SYMBOL_EXPORT int {name}_checkout(void) {{ return 0; }}
CASADI_SYMBOL_EXPORT void {name}_release(int mem) {{ }}
CASADI_SYMBOL_EXPORT void {name}_incref(void) {{ }}
CASADI_SYMBOL_EXPORT void {name}_decref(void) {{ }}
CASADI_SYMBOL_EXPORT casadi_int {name}_n_in(void) {{ return 2; }}
CASADI_SYMBOL_EXPORT casadi_int {name}_n_out(void) {{ return 2; }}
CASADI_SYMBOL_EXPORT casadi_real {name}_default_in(casadi_int i) {{ return 0; }}
CASADI_SYMBOL_EXPORT const char* {name}_name_in(casadi_int i) {{ return i >= 0 && i < 2 ? {name}_in_names[i] : 0; }}
CASADI_SYMBOL_EXPORT const char* {name}_name_out(casadi_int i) {{ return i >= 0 && i < 2 ? {name}_out_names[i] : 0; }}
CASADI_SYMBOL_EXPORT const casadi_int* {name}_sparsity_in(casadi_int i) {{
  return i == 0 ? {name}_sx : i == 1 ? {name}_sz : 0;
}}
CASADI_SYMBOL_EXPORT const casadi_int* {name}_sparsity_out(casadi_int i) {{
  return i == 0 ? {name}_sx : i == 1 ? {name}_so : 0;
}}
CASADI_SYMBOL_EXPORT int {name}_work(casadi_int *sz_arg, casadi_int* sz_res, casadi_int *sz_iw, casadi_int *sz_w) {{
  if (sz_arg) *sz_arg = {sz_arg + 2};
  if (sz_res) *sz_res = {sz_res + 2};
  if (sz_iw) *sz_iw = {sz_iw};
  if (sz_w) *sz_w = {sz_w + 2 * nx};
  return 0;
}}
"""
    return _build(name, generator.dump() + driver, optimize, cached_only=cached_only)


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
    buf, evaluate = function.buffer()
    arrays = list(inputs) + list(outputs)
    for k, array in enumerate(arrays):
        flat = np.ravel(array, order="K")
        if flat.dtype != np.float64 or not np.shares_memory(flat, array) or flat.size != (
                function.nnz_in(k) if k < len(inputs) else function.nnz_out(k - len(inputs))):
            raise ValueError(f"bind: array {k} must be contiguous float64 with the slot's {flat.size} entries")
        (buf.set_arg if k < len(inputs) else buf.set_res)(k if k < len(inputs) else k - len(inputs), memoryview(flat))
    return _Bound(buf, evaluate, arrays)


class ChunkRunners:
    """The functions that run a chunk of samples of a recursion (x, z) ↦ (x_next, o), one runner per chunk length.

    For a step built in SX, a full chunk is one generated C function with the loop over its samples inside
    (:func:`compiled_loop`: the step called in a plain C loop on two swapped state buffers, reading and writing each
    sample in place — 1.7× faster than compiling CasADi's ``fold``, which copies the state out at every sample); the
    shorter last chunk of a record folds the compiled step (so a new record length never costs a compile). An MX step
    (e.g. a model sampled exactly: the matrix exponential is not expanded to SX) runs in CasADi's virtual machine
    unless ``compile_mx`` (the caller's choice, for a run long enough to repay a compile of 10–30 s) or its loop
    library is already in the cache, then natively like an SX step.

    Parameters
    ----------
    step : casadi.Function
        The compiled (or virtual-machine) step.
    sx_step : casadi.Function or None
        The same step as an SX Function, when it is one.
    chunk : int
        The full chunk length.
    compile_mx : bool
        Compile the loop of an MX step (else only a cached one is used).
    """

    def __init__(self, step: ca.Function, sx_step: ca.Function | None, chunk: int, *, compile_mx: bool = False):
        self.step, self.sx_step, self.chunk = step, sx_step, int(chunk)
        self.compile_mx = compile_mx
        self._runners: dict[int, ca.Function] = {}
        self._bound: dict[int, tuple] = {}

    def run(self, m: int, x: np.ndarray, Z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Fold ``m`` samples from state x over Z (rows × m): (the last state, the per-sample outputs). Through
        CasADi's buffer interface (numpy memory bound to the function: no DM conversion of the chunk in or out)
        where the function has it; the returned arrays are reused by the next call of the same length."""
        f = self(m)
        if m not in self._bound:
            xin, zin = np.empty(f.nnz_in(0)), np.empty((f.size2_in(1), f.size1_in(1)))
            xout, out = np.empty(f.nnz_out(0)), np.empty((f.size2_out(1), f.size1_out(1)))
            self._bound[m] = (bind(f, [xin, zin], [xout, out]), xin, zin, xout, out)
        evaluate, xin, zin, xout, out = self._bound[m]
        if evaluate is None:
            x_last, O = f(x, Z)
            return np.array(x_last).ravel(), np.array(O)
        xin[:] = x
        zin[:] = Z.T  # row-major m × rows is CasADi's column-major rows × m
        evaluate()
        return xout.copy(), out.T

    def __call__(self, m: int) -> ca.Function:
        """The function folding ``m`` samples."""
        if m not in self._runners:
            loop = None
            if m == self.chunk and self.sx_step is not None and is_loop_step(self.sx_step):
                loop = compiled_loop(self.sx_step, m)
            elif m == self.chunk and is_loop_step(self.step):  # an MX step (exact ZOH): compiling costs 10–30 s, so
                loop = compiled_loop(self.step, m, cached_only=not self.compile_mx)  # only when it pays or is cached
            self._runners[m] = loop if loop is not None else self.step.fold(m)
        return self._runners[m]
