"""Stabilize every video under a folder into H.265 files, audio copied, from Python.

    python examples/batch_h265.py ~/Videos/trip ~/Videos/trip-stable [--jobs 2]

The same as ``stabflow batch ~/Videos/trip -r -o ~/Videos/trip-stable --name '{dir}/{stem}.mkv'
--set sink.codec=libx265 --set sink.crf=24``: each file keeps its place in the tree, in a
Matroska file; audio and subtitles are copied packet for packet (the sink does that for every
stream that is not video). Running it again with ``resume=True`` only does what is missing or
changed; the report says what became of every file.
"""

from __future__ import annotations

import argparse
import sys

import stabflow


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder")
    parser.add_argument("output")
    parser.add_argument("--jobs", type=int, default=None)
    args = parser.parse_args(argv)
    report = stabflow.batch([args.folder], args.output, recursive=True, jobs=args.jobs,
                            template="{dir}/{stem}.mkv", resume=True,
                            overrides=["sink.codec=libx265", "sink.crf=24"])
    for result in report.files:
        if result.status == "failed":
            print(f"failed: {result.error}", file=sys.stderr)
    print(report.line())
    return 1 if report.failed else 0


if __name__ == "__main__":
    sys.exit(main())
