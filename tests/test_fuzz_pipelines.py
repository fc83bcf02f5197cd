"""A seeded fuzzer over the shipped pipelines: every mutation of ``stabflow/pipelines/*.yaml`` validates
or fails with a one-line StabflowError (never another exception), and quickly.

Mutations of the parsed file (keys deleted, renamed or added, values swapped for another type
or for odd values, plugin lists set) and of its bytes (bytes inserted or replaced, YAML punctuation inserted, lines
duplicated, the file truncated) are combined one to three at a time. Every case runs through
:func:`stabflow.config.load_pipeline`; a sample also through ``stabflow validate``. The outcome
counts are printed (``pytest -s`` shows them).
"""

import random
import time
from collections import Counter
from pathlib import Path

import yaml
from click.testing import CliRunner

from conftest import TEST_STAGES
from stabflow.cli import main
from stabflow.config import load_pipeline
from stabflow.errors import StabflowError

PIPELINES = sorted((Path(__file__).parent.parent / "stabflow" / "pipelines").glob("*.yaml"))
SEED = 20261215
CASES = 400
CLI_EVERY = 8  # every 8th case also goes through `stabflow validate`
MAX_SECONDS = 2.0

KEYS = ["name", "input", "output", "plugins", "analysis", "stages", "width", "queue", "source",
        "features", "clusterer", "motion", "smoother", "compensator", "sink", "q_x", "window",
        "mode", "model_theta", "crf", "codec", "options", "bitrate", "max_features", "border",
        "zoom", "k", "", " ", "nme", "smoothr", "a.b", "é", "x" * 100, 1, None, True]
VALUES = [0, 1, -1, 2, 13, 63, 64, 2 ** 31, 2 ** 63, 10 ** 30, 10 ** 400, 0.0, -0.0, 0.5, 1e-9,
          1e300, -1e300, float("nan"), float("inf"), float("-inf"), True, False, None, "", " ",
          "kalman", "sift", "still", "rts", "causal", "zero", "constant-velocity", "keep",
          "libx264", "libx265", "no-such-codec", "yuv420p", "yuv444p16le", "mp4", "matroska",
          "4M", "fast", "film", "x.py", "./missing.py", "~nobody-here/x.py", "a.b", "\x00", "\t",
          "line\nbreak", "é", "🙂", "x" * 300, "{", "[", "*a", "&a", "!!binary", "%YAML",
          [], [1, 2], ["a", None], [[[]]], [{"name": "sift"}], {}, {"name": "kalman"},
          {"name": 3}, {"a": {"b": {"c": 1}}}, {"name": "av", "options": {"tune": "film"}},
          {1: 2}, {None: 1}]
PLUGIN_LISTS = [["./missing.py"], ["no_such_plugin_module"], ["~nobody-here/x.py"], [""],
                ["stabflow_plugins.kalman"], [str(TEST_STAGES)], [str(TEST_STAGES), "./missing.py"],
                ["a.b"], ["x.py", 3], ["\x00.py"], [str(Path(__file__).parent)]]
SAMPLES = {int: 7, float: 0.25, str: "text", bool: True, type(None): None, list: ["a", 1],
           dict: {"name": "x"}}
PUNCTUATION = [b":", b": ", b"-", b"- ", b"[", b"]", b"{", b"}", b",", b"&a ", b"*a", b"!!int ",
               b"!!python/object ", b"? ", b"|", b">", b"%", b"@", b"`", b"'", b'"', b"#", b"\t",
               b"\n", b"\n  ", b"\x07", b"\x00", b"\xff\xfe", b"\xc3", b"9" * 5000,
               b"[" * 200, b"<<: *a\n"]


def _slots(data) -> list:
    """Every (container, key) holding a value, the root included (as ``[data], 0``)."""
    slots, stack = [], [([data], 0)]
    while stack:
        container, key = stack.pop()
        slots.append((container, key))
        value = container[key]
        if isinstance(value, dict):
            stack += [(value, k) for k in value]
        elif isinstance(value, list):
            stack += [(value, i) for i in range(len(value))]
    return slots


def _mappings(data) -> list:
    return [c[k] for c, k in _slots(data) if isinstance(c[k], dict)]


def delete_key(data, rng):
    keyed = [(c, k) for c, k in _slots(data) if isinstance(c, dict)]
    if keyed:
        container, key = rng.choice(keyed)
        del container[key]


def rename_key(data, rng):
    keyed = [(c, k) for c, k in _slots(data) if isinstance(c, dict)]
    if keyed:
        container, key = rng.choice(keyed)
        name = rng.choice(KEYS) if rng.random() < 0.6 else _typo(str(key), rng)
        container[name] = container.pop(key)


def _typo(word: str, rng) -> str:
    if len(word) < 2:
        return word + "x"
    i = rng.randrange(len(word) - 1)
    return word[:i] + word[i + 1] + word[i] + word[i + 2:]


def swap_type(data, rng):
    container, key = rng.choice(_slots(data)[1:] or _slots(data))
    others = [kind for kind in SAMPLES if not isinstance(container[key], kind)]
    container[key] = SAMPLES[rng.choice(others)]


def odd_value(data, rng):
    container, key = rng.choice(_slots(data)[1:] or _slots(data))
    container[key] = rng.choice(VALUES)


def add_key(data, rng):
    mappings = _mappings(data)
    if mappings:
        rng.choice(mappings)[rng.choice(KEYS)] = rng.choice(VALUES)


def set_plugins(data, rng):
    if isinstance(data, dict):
        data["plugins"] = rng.choice(PLUGIN_LISTS)


def insert_bytes(text: bytes, rng) -> bytes:
    at = rng.randrange(len(text) + 1)
    return text[:at] + rng.randbytes(rng.randint(1, 8)) + text[at:]


def replace_bytes(text: bytes, rng) -> bytes:
    at = rng.randrange(len(text) + 1)
    return text[:at] + rng.randbytes(rng.randint(1, 8)) + text[at + rng.randint(1, 8):]


def insert_punctuation(text: bytes, rng) -> bytes:
    at = rng.randrange(len(text) + 1)
    return text[:at] + rng.choice(PUNCTUATION) + text[at:]


def duplicate_line(text: bytes, rng) -> bytes:
    lines = text.splitlines(keepends=True) or [b""]
    at = rng.randrange(len(lines))
    return b"".join(lines[:at + 1] + lines[at:])


def truncate(text: bytes, rng) -> bytes:
    return text[:rng.randrange(len(text) + 1)]


STRUCTURAL = [delete_key, rename_key, swap_type, odd_value, add_key, set_plugins]
TEXTUAL = [insert_bytes, replace_bytes, insert_punctuation, duplicate_line, truncate]


def make_case(rng) -> tuple[str, bytes]:
    """A mutated pipeline: its description (file and mutations) and its bytes."""
    pipeline = rng.choice(PIPELINES)
    chosen = rng.sample(STRUCTURAL + TEXTUAL, rng.randint(1, 3))
    data = yaml.safe_load(pipeline.read_text())
    for mutation in (m for m in chosen if m in STRUCTURAL):
        mutation(data, rng)
    text = yaml.safe_dump(data, allow_unicode=rng.random() < 0.5).encode() \
        if any(m in STRUCTURAL for m in chosen) else pipeline.read_bytes()
    for mutation in (m for m in chosen if m in TEXTUAL):
        text = mutation(text, rng)
    return f"{pipeline.name} {'+'.join(m.__name__ for m in chosen)}", text


def validate_in_process(path: Path) -> str:
    """The outcome's name; anything but a one-line StabflowError propagates."""
    try:
        load_pipeline(path)
    except StabflowError as error:
        message = str(error)
        assert message and len(message.splitlines()) == 1, repr(message)
        return type(error).__name__
    return "ok"


def validate_through_the_cli(path: Path) -> str:
    result = CliRunner().invoke(main, ["validate", str(path)], catch_exceptions=False)
    errors = [line for line in result.stderr.splitlines() if not line.startswith("note: ")]
    if result.exit_code == 0:
        assert errors == [] and result.stdout.startswith(f"{path}: ok ("), result.output
        return "ok"
    assert result.exit_code == 2 and result.stdout == "", result.output
    assert len(errors) == 1 and errors[0].startswith("stabflow: error: "), result.output
    return "error"


def test_mutated_pipelines_validate_or_fail_in_one_line(tmp_path):
    rng = random.Random(SEED)
    outcomes, by_mutation, cli, slowest = Counter(), Counter(), Counter(), 0.0
    for index in range(CASES):
        description, text = make_case(rng)
        path = tmp_path / f"case{index}.yaml"
        path.write_bytes(text)
        started = time.perf_counter()
        try:
            outcome = validate_in_process(path)
            if index % CLI_EVERY == 0:
                cli[validate_through_the_cli(path)] += 1
        except BaseException as error:
            raise AssertionError(f"case {index} ({description}): {type(error).__name__}: "
                                 f"{error}\n--- {path}:\n{text[:2000]!r}") from error
        seconds = time.perf_counter() - started
        assert seconds < MAX_SECONDS, f"case {index} ({description}) took {seconds:.1f} s"
        slowest = max(slowest, seconds)
        outcomes[outcome] += 1
        for name in description.split()[1].split("+"):
            by_mutation[name, outcome] += 1
    print(f"\nfuzz: {CASES} cases (seed {SEED}): {dict(outcomes)}; through the CLI: {dict(cli)}; "
          f"slowest {slowest:.2f} s")
    for (name, outcome), count in sorted(by_mutation.items()):
        print(f"  {name:18s} {outcome:12s} {count}")
    assert sum(outcomes.values()) == CASES and outcomes["ConfigError"] > CASES // 2
