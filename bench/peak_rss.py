"""Run a command and report its wall time and its own peak memory.

Why a launcher: on Linux a child's ``ru_maxrss`` starts from the RSS of the process that forked
it (the high-water mark survives fork and exec), so a child of the benchmark process, which holds
decoded frames and OpenCV, would report the benchmark's memory. Forked from this small process
instead, the floor is this launcher's few MiB.

Usage: ``python -S bench/peak_rss.py RESULT.json COMMAND...``; exits with the command's code.
"""

import json
import os
import sys
import time


def main() -> int:
    result, command = sys.argv[1], sys.argv[2:]
    started = time.perf_counter()
    pid = os.fork()
    if pid == 0:
        try:
            os.execvp(command[0], command)
        finally:
            os._exit(127)
    _, status, usage = os.wait4(pid, 0)
    seconds = time.perf_counter() - started
    code = os.waitstatus_to_exitcode(status)
    with open(result, "w") as handle:
        json.dump({"seconds": seconds, "peak_kib": usage.ru_maxrss, "returncode": code}, handle)
    return code


if __name__ == "__main__":
    sys.exit(main())
