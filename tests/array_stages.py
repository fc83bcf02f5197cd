"""A numpy source and sink, loaded as a plugin file: the media stages swapped for arrays.

``npy`` reads a ``.npy`` file of 8-bit frames, ``(N, H, W)`` grey or ``(N, 3, H, W)`` YUV 4:4:4
planes (BT.709, limited range), and describes them with a :class:`stabflow.VideoStream` of its
own; with ``subsample`` it keeps every other chroma sample across and down (4:2:0 sited top
left); ``frames`` collects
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
    properties = (Property("fps", int, 25, "frame rate", minimum=1),
                  Property("subsample", bool, False, "YUV as 4:2:0: every other chroma sample"))

    def open(self, path, video_only=False):
        return NpyReader(np.load(path), self.props["fps"], self.props["subsample"])


class NpyReader:
    def __init__(self, frames: np.ndarray, fps: int, subsample: bool):
        self.frames, self.step = frames, 2 if subsample else 1
        height, width = frames.shape[-2:]
        self.time_base = Fraction(1, fps)
        if frames.ndim == 3:
            pix_fmt, colour, self.black = "gray", Colour("pc"), [0]
        else:
            pix_fmt = "yuv420p" if subsample else "yuv444p"
            colour = Colour("tv", "bt709", "bt709", "bt709", "topleft" if subsample else None)
            self.black = [16, 128, 128]
        self.streams = InputStreams(VideoStream(width, height, Fraction(fps), self.time_base,
                                                pix_fmt, frames=len(frames),
                                                duration=len(frames) / fps, colour=colour))

    def __iter__(self):
        height, width = self.frames.shape[-2:]
        chroma = 1 / self.step
        for index, image in enumerate(self.frames):
            planes = [image] if image.ndim == 2 else \
                [image[0]] + [plane[::self.step, ::self.step] for plane in image[1:]]
            scales = [(1.0, 1.0)] + [(chroma, chroma)] * (len(planes) - 1)
            yield Frame(index, index, self.time_base,
                        Picture(planes, scales, width, height, self.black))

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
