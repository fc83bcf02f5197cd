"""The runner's frame budget (``analysis.memory``): what it holds of decoded pictures is bounded
in bytes, and a lookahead the budget cannot hold makes the run decode twice instead.

A probe plugin counts the pictures alive (not yet freed) at every moment: the source's (each
decoded frame's first plane) and the compensator's (each output's), through the stage API
alone. No timing, no RSS.
"""

import numpy as np
import pytest

from conftest import EXAMPLES, TEST_STAGES
from media import probe
from stabflow import Pipeline, bus
from stabflow.engine.budget import MIB, FrameBudget

PROBE = '''
import dataclasses
import hashlib
import threading
import weakref

import stabflow
from stabflow_plugins.av.source import AvSource


class Live:
    """Pictures made and not yet freed, and the most at once (counted as each is made)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.alive = self.most = self.made = 0

    def track(self, picture):
        with self.lock:
            self.alive += 1
            self.made += 1
            self.most = max(self.most, self.alive)
        weakref.finalize(picture.planes[0], self._freed)

    def _freed(self):
        with self.lock:
            self.alive -= 1


live = {"decoded": Live(), "compensated": Live()}
shown = []  # a digest of every picture the compensator passes to the sink, in order


class CountingReader:
    def __init__(self, reader):
        self.reader, self.streams = reader, reader.streams

    def __iter__(self):
        for item in self.reader:
            if isinstance(item, stabflow.Frame):
                live["decoded"].track(item.picture)
            yield item
            del item  # not kept while the next one decodes

    def close(self):
        self.reader.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class CountingSource(AvSource):
    name = "counting-av"
    description = "The av source, counting the decoded pictures alive."

    def open(self, path, video_only=False):
        return CountingReader(super().open(path, video_only))


class Copying(stabflow.Compensator):
    name = "copying"
    description = "Outputs a copy of each picture, counting the copies alive."

    def compensate(self, picture, warp):
        output = dataclasses.replace(picture, planes=[plane.copy() for plane in picture.planes])
        shown.append(hashlib.sha1(b"".join(plane.tobytes() for plane in output.planes)).digest())
        live["compensated"].track(output)
        return output


@stabflow.hookimpl
def stabflow_register_stages(registry):
    registry.register(CountingSource)
    registry.register(Copying)
'''

FRAME_BYTES = 160 * 120 * 3 // 2  # a frame of the test clip, yuv420p


@pytest.fixture
def counted_run(write_pipeline, tmp_path, clip):
    """Run the test chain with a lookahead of 4 frames (moving average) on the 24-frame clip,
    through the counting source and compensator, with ``analysis.memory`` MiB; returns the
    summary, the most pictures alive at once of each kind, the phases seen, the output and a
    digest of each picture the compensator passed on."""
    plugin = tmp_path / "memory_probe.py"
    plugin.write_text(PROBE)

    def run(memory: float | None, name: str):
        analysis = {"width": 80}  # a proxy of its own (at the frame's width it is its luma)
        if memory is not None:
            analysis["memory"] = memory
        path = write_pipeline(
            name=f"{name}.yaml", analysis=analysis,
            plugins=[str(TEST_STAGES), str(plugin), str(EXAMPLES / "moving_average.py")],
            stages={"source": "counting-av", "compensator": "copying",
                    "smoother": {"name": "moving-average", "radius": 4}})
        pipeline = Pipeline.from_yaml(path)
        phases = set()
        messages = bus.Bus()
        messages.subscribe(lambda message: phases.add(message.phase), bus.Progress)
        output = tmp_path / f"{name}.mp4"
        summary = pipeline.run(clip, output, bus=messages)
        module = next(p for n, p in pipeline.config.plugins.manager.list_name_plugin()
                      if n.endswith("memory_probe.py"))
        most = {kind: counter.most for kind, counter in module.live.items()}
        return summary, most, phases, output, module.shown

    return run


def test_a_lookahead_beyond_the_budget_decodes_twice_holding_one_frame_a_queue(counted_run,
                                                                                clip):
    # 0.1 MiB: each queue's eighth (13 KB) is under one 28.8 KB frame, so a queue takes one at a
    # time; the lookahead's half (52 KB) cannot hold 4 + 1 frames: two passes.
    held, most, phases, output, held_shown = counted_run(0.1, "tight")
    assert phases == {"analyse", "render"}
    # One frame each in the decoding thread, in its queue and in the thread taking it (detect,
    # which keeps only the proxy, in the first pass; the warp in the second).
    assert most["decoded"] <= 3
    # One output each in the warping thread, the encoder's queue and the encoder.
    assert most["compensated"] <= 3

    roomy, roomy_most, roomy_phases, roomy_output, roomy_shown = counted_run(None, "default")
    assert roomy_phases == {"render"}  # 64 MiB: one pass, the lookahead's frames held
    assert roomy_most["decoded"] >= 4 + 1  # what the tight budget would otherwise have held

    # The same output either way: frames, timestamps, audio, the paths.
    assert held.frames == roomy.frames == 24
    tight, default, source = probe(output), probe(roomy_output), probe(clip)
    assert tight["pts"] == default["pts"] == source["pts"]
    assert tight["audio_packets"] == default["audio_packets"] == source["audio_packets"]
    # The same pictures reach the sink, bit for bit. (Not the encoded frames: two x264 encodes
    # of the same pictures have differed by a few levels in their last frames on a busy machine.)
    assert len(held_shown) == 24 and held_shown == roomy_shown
    assert np.array_equal(held.path, roomy.path)
    assert np.array_equal(held.desired, roomy.desired)


def test_the_default_budget_keeps_small_frames_queued_as_before_and_1080p_ones_few():
    budget = FrameBudget(64 * MIB)
    assert budget.queue // (480 * 360 * 3 // 2) >= 8  # analysis.queue's 8 frames: unchanged
    assert budget.queue // (1920 * 1080 * 3 // 2) == 2
    assert budget.queue // (3840 * 2160 * 3 // 2) == 0  # one at a time (a queue takes one)
    assert budget.holds(49 * 640 * 480 * 3 // 2)  # a lookahead of 48 and the frame analysed
    assert not budget.holds(49 * 1920 * 1080 * 3 // 2)
