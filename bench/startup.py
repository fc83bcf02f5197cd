"""Start-up benchmark: the wall time from process start to the first decoded frame of
``stabflow run``, and the imports that take it.

Each run starts ``python -m stabflow run`` (the default pipeline unless ``--pipeline`` names
one) on a small generated clip, with a tiny plugin file whose ``stabflow_start_pipeline`` hook
writes the time on stderr. The hook is called once the input is open and every stage has
started, just before the frames are processed; the av source has decoded the first frame by
then (it opens the input up to the first picture). stderr is a pseudo-terminal, so the CLI
also draws its progress line, first when the first frame is through the analysis; the run is
stopped there (SIGTERM: the CLI removes its partial output). One more run under ``-X
importtime`` sums the imports done before the hook per top-level package. The floor, ``python
-c "import cv2, av, numpy"`` timed to its exit, runs as many times, interleaved with the runs.

The runs share a bytecode cache of their own (``PYTHONPYCACHEPREFIX``, filled by an untimed
first run), as an installed package has its ``.pyc`` files even where
``PYTHONDONTWRITEBYTECODE`` is set; ``--no-bytecode-cache`` keeps the environment as it is.
CPU times are given too: a machine busy with other work stretches them less than wall times.

Not part of the tests. Run: ``python bench/startup.py [--runs 5] [--clip VIDEO]
[--pipeline YAML] [--top 12] [--no-bytecode-cache]``; to measure a checkout other than the
installed one, put it on the path first (``PYTHONPATH=. python bench/startup.py``).
"""

from __future__ import annotations

import argparse
import os
import re
import select
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import tty
from collections import defaultdict
from pathlib import Path

FLOOR = [sys.executable, "-c", "import cv2, av, numpy"]
MARK = "stabflow-startup-bench"
PROBE = f'''"""Writes the time on stderr as the run starts on its frames (bench/startup.py)."""
import sys
import time

import stabflow


@stabflow.hookimpl
def stabflow_start_pipeline(info):
    sys.stderr.write("\\n{MARK} %r %r %s\\n" % (time.monotonic(), time.process_time(),
                                                 stabflow.__file__))
    sys.stderr.flush()
'''
IMPORT_LINE = re.compile(r"import time:\s*(\d+)\s*\|\s*(\d+)\s*\|\s*(\S+)")
PATIENCE = 120.0  # seconds to wait for a line before giving up


def parse_args(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="timed runs of each (default 5)")
    parser.add_argument("--clip", type=Path,
                        help="input video (default: a generated 320x240 clip of 30 frames)")
    parser.add_argument("--pipeline", type=Path, help="pipeline file (default: the built-in one)")
    parser.add_argument("--top", type=int, default=12,
                        help="packages shown in the import breakdown (default 12)")
    parser.add_argument("--no-bytecode-cache", dest="cache", action="store_false",
                        help="run with the environment's bytecode settings as they are")
    args = parser.parse_args(argv)
    if args.runs < 1:
        parser.error("--runs must be at least 1")
    return args


def make_clip(path: Path) -> None:
    """A small shaky clip, written as ``python -m stabflow.demo`` writes its own."""
    from stabflow.demo import write_clip
    from stabflow.synthetic import make_clip as synthetic_clip

    write_clip(path, synthetic_clip(320, 240, 30, shake_px=4.0, shake_deg=1.0))


class Timeline:
    """One run of ``stabflow run``: seconds from its start to the hook and to the first
    progress line, and what it wrote on stderr before the hook."""

    def __init__(self, command: list[str], cwd: Path, env: dict):
        master, slave = os.openpty()
        tty.setraw(slave)  # no newline translation: a lone "\r" is the progress line's
        started = time.monotonic()
        process = subprocess.Popen(command, cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                                   stdout=subprocess.DEVNULL, stderr=slave)
        os.close(slave)
        received = bytearray()
        try:
            while True:
                text = received.decode(errors="replace")
                hook = re.search(rf"\n{MARK} (\S+) (\S+) (.+)\n", text)
                progress = re.search(r"\r(?!\n)", text[hook.end():]) if hook else None
                if progress:
                    break
                received += self._read(master, process, command, text)
            self.progress = time.monotonic() - started
            self.hook = float(hook.group(1)) - started
            self.cpu = float(hook.group(2))  # the process's, all threads, by the hook
            self.stabflow = hook.group(3)
            self.stderr = text[:hook.start()]
        finally:
            if process.poll() is None:
                process.send_signal(signal.SIGTERM)
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
            os.close(master)

    @staticmethod
    def _read(master: int, process, command: list[str], text: str) -> bytes:
        ready, _, _ = select.select([master], [], [], PATIENCE)
        chunk = b""
        if ready:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # the child closed the terminal
                pass
        if not chunk:
            tail = "\n".join(text.strip().splitlines()[-5:])
            state = f"exited ({process.wait()})" if ready else f"silent for {PATIENCE:.0f} s"
            raise RuntimeError(f"{state} before its first progress line: {' '.join(command)}"
                               f"\n{tail}")
        return chunk


def until_exit(command: list[str], cwd: Path, env: dict) -> tuple[float, float]:
    """Wall seconds from start to exit, and the CPU seconds the command used."""
    started = time.monotonic()
    process = subprocess.Popen(command, cwd=cwd, env=env, stdin=subprocess.DEVNULL)
    _, status, usage = os.wait4(process.pid, 0)
    process.returncode = os.waitstatus_to_exitcode(status)
    if process.returncode:
        raise RuntimeError(f"failed ({process.returncode}): {' '.join(command)}")
    return time.monotonic() - started, usage.ru_utime + usage.ru_stime


def import_breakdown(stderr: str) -> dict[str, float]:
    """``-X importtime`` lines: each module's own time (ms) summed per top-level package."""
    per_package: dict[str, float] = defaultdict(float)
    for match in IMPORT_LINE.finditer(stderr):
        per_package[match.group(3).split(".")[0]] += int(match.group(1)) / 1000
    return dict(per_package)


def line(label: str, values: list[float]) -> str:
    runs = ", ".join(f"{1000 * value:.0f}" for value in values)
    return f"{label:37s} {1000 * statistics.median(values):6.0f} ms   (runs: {runs})"


def main(argv: list[str]) -> None:
    args = parse_args(argv)
    import stabflow

    with tempfile.TemporaryDirectory(prefix="stabflow-startup-") as folder:
        work = Path(folder)
        env = dict(os.environ)
        if env.get("PYTHONPATH"):  # the runs start in a folder of their own
            env["PYTHONPATH"] = os.pathsep.join(
                os.path.abspath(entry) for entry in env["PYTHONPATH"].split(os.pathsep) if entry)
        if args.cache:
            env.pop("PYTHONDONTWRITEBYTECODE", None)
            env["PYTHONPYCACHEPREFIX"] = str(work / "pycache")
        clip = args.clip.resolve() if args.clip else work / "clip.mp4"
        if args.clip is None:
            make_clip(clip)
        probe = work / "first_frame.py"
        probe.write_text(PROBE)
        command = [sys.executable, "-m", "stabflow", "run", "-i", str(clip),
                   "-o", str(work / "out.mp4"), "--overwrite", "-p", str(probe)]
        if args.pipeline is not None:
            command.insert(4, str(args.pipeline.resolve()))
        print(f"stabflow {stabflow.__version__} from {Path(stabflow.__file__).parent}, "
              f"python {sys.version.split()[0]}, {os.cpu_count()} cores, {args.runs} runs each, "
              + ("bytecode cached" if args.cache else "bytecode as the environment says"))
        print(f"$ {' '.join(command[2:])}")
        until_exit(FLOOR, work, env)  # fills the bytecode and page caches
        if os.path.realpath(Timeline(command, work, env).stabflow) != \
                os.path.realpath(stabflow.__file__):
            raise SystemExit("the runs import another stabflow than this script: "
                             "set PYTHONPATH")
        floor, runs = [], []
        for _ in range(args.runs):  # interleaved, so that a busy moment slows both alike
            floor.append(until_exit(FLOOR, work, env))
            runs.append(Timeline(command, work, env))
        profiled = Timeline([command[0], "-X", "importtime", *command[1:]], work, env)

    first = [run.hook for run in runs]
    print(line("first frame decoded, stages started", first))
    print(line("first progress line (frame analysed)", [run.progress for run in runs]))
    print(line("floor: import cv2, av, numpy", [wall for wall, _ in floor]))
    ratio = statistics.median(first) / statistics.median(wall for wall, _ in floor)
    print(f"{'first decoded frame / floor':37s} {ratio:6.2f}x")
    print("CPU time, which a busy machine stretches less than wall time:")
    print(line("  by the first decoded frame", [run.cpu for run in runs]))
    print(line("  floor", [cpu for _, cpu in floor]))
    per_package = import_breakdown(profiled.stderr)
    print(f"\nbefore the first decoded frame under -X importtime ({1000 * profiled.hook:.0f} ms, "
          f"the flag slows imports), imports took {sum(per_package.values()):.0f} ms; "
          "own time per top-level package:")
    for name, ms in sorted(per_package.items(), key=lambda item: -item[1])[:args.top]:
        print(f"  {ms:7.1f} ms  {name}")


if __name__ == "__main__":
    main(sys.argv[1:])
