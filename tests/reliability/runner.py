"""Run many ``greybox`` command lines in one interpreter (the CLI's ``main``), each in its own folder with its own
stdout/stderr, a per-case time limit and the process under a memory limit. Reads a JSON list of cases from stdin
({"id", "argv", "cwd", "timeout"}) and prints a JSON list of results ({"id", "code", "stdout", "stderr", "seconds"}).

A case that overruns its time limit has code "timeout"; the limits are set by the caller (resource.setrlimit), so a
regression that allocates gigabytes fails with MemoryError inside the case instead of taking the machine.
"""

import io
import json
import os
import signal
import sys
import time


class CaseTimeout(BaseException):  # not an Exception: the CLI's catch-all must not turn it into exit 1
    pass


def _alarm(signum, frame):
    raise CaseTimeout


def run_case(case: dict) -> dict:
    from greybox.cli import main

    out, err = io.TextIOWrapper(io.BytesIO(), encoding="utf-8"), io.StringIO()
    saved = sys.stdout, sys.stderr, os.getcwd()
    os.chdir(case["cwd"])
    sys.stdout, sys.stderr = out, err
    signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(int(case.get("timeout", 60)))
    t0 = time.perf_counter()
    try:
        code = main(case["argv"])
    except SystemExit as exc:  # argparse
        code = exc.code if isinstance(exc.code, int) else 2
    except CaseTimeout:
        code = "timeout"
    finally:
        signal.alarm(0)
        sys.stdout, sys.stderr = saved[0], saved[1]
        os.chdir(saved[2])
    out.flush()
    return {"id": case["id"], "code": code, "stdout": out.buffer.getvalue().decode("utf-8", "replace")[-2000:],
            "stderr": err.getvalue()[-4000:], "seconds": time.perf_counter() - t0}


if __name__ == "__main__":
    cases = json.load(sys.stdin)
    results = [run_case(case) for case in cases]
    sys.stdout.write(json.dumps(results))
