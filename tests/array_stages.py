"""A numpy source and sink, loaded as a plugin file: the media stages swapped for arrays.

``npy`` reads a ``.npy`` file of 8-bit frames, ``(N, H, W)`` grey or ``(N, 3, H, W)`` YUV 4:4:4
planes, and describes them with a :class:`stabflow.VideoStream` of its own; ``frames`` collects
the frames it is given, drops passthrough items (it holds no other streams) and saves the luma
planes, ``(N, H, W)``, to its output path at close (so the runner's rename of the finished file
works as with any sink).
"""

from fractions import Fraction

import numpy as np

import stabflow
from stabflow import Colour, Frame, InputStreams, Picture, Property, VideoStream


class NpySource(stabflow.Source):
    name = "npy"
    description = "8-bit frames from a .npy file: (N, H, W) grey or (N, 3, H, W) YUV 4:4:4."
    properties = (Property("fps", int, 25, "frame rate", minimum=1),)

    def open(self, path, video_only=False):
        return NpyReader(np.load(path), self.props["fps"])


class NpyReader:
    def __init__(self, frames: np.ndarray, fps: int):
        self.frames = frames
        grey = frames.ndim == 3
        height, width = frames.shape[-2:]
        self.time_base = Fraction(1, fps)
        self.streams = InputStreams(VideoStream(
            width, height, Fraction(fps), self.time_base, "gray" if grey else "yuv444p",
            frames=len(frames), duration=len(frames) / fps,
            colour=Colour(range="pc" if grey else "tv", matrix=None if grey else "bt709")))
        self.black = [0] if grey else [16, 128, 128]

    def __iter__(self):
        height, width = self.frames.shape[-2:]
        for index, image in enumerate(self.frames):
            planes = [image] if image.ndim == 2 else list(image)
            yield Frame(index, index, self.time_base,
                        Picture(planes, [(1.0, 1.0)] * len(planes), width, height, self.black))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


class FrameListSink(stabflow.Sink):
    name = "frames"
    description = "Collects the frames in a list and saves their luma planes as .npy at close."

    def open(self, path, streams):
        return FrameList(path, streams)


class FrameList:
    def __init__(self, path, streams: InputStreams):
        self.path, self.streams = path, streams
        self.frames: list[Frame] = []
        self.dropped = 0

    def write(self, frame: Frame) -> None:
        self.frames.append(frame)

    def passthrough(self, item) -> None:
        self.dropped += 1

    def close(self, complete: bool) -> None:
        with open(self.path, "wb") as out:
            np.save(out, np.array([f.picture.planes[0] for f in self.frames]))


@stabflow.hookimpl
def stabflow_register_stages(registry):
    registry.register(NpySource)
    registry.register(FrameListSink)
