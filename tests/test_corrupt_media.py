"""Damaged input: bytes flipped at random offsets and files cut at random points, seeded. Each
run decodes what it can and warns when frames are lost; it ends with a complete, playable
output holding every frame that decoded, or with a one-line MediaError and no output (nor
partial file) at all. Anything else (a traceback, a StageError wrapping one) is a bug."""

import random

import av
import pytest

from media import leftovers, only_named_plugins, stabilizer, write_clip  # noqa: F401
from stabflow.errors import MediaError

FRAMES = 24
VARIANTS = 10  # per container: two in three flip bytes, one in three cut the file


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    """A 160x120 clip with audio in each container, written once."""
    directory = tmp_path_factory.mktemp("clean")
    paths = {container: directory / f"clean.{container}" for container in ("mp4", "mkv")}
    for path in paths.values():
        write_clip(path, n_frames=FRAMES)
    return paths


def damaged(data: bytes, seed: int) -> bytes:
    rng = random.Random(seed)
    if seed % 3 == 2:
        return data[:rng.randrange(len(data))]
    damaged = bytearray(data)
    for _ in range(rng.randint(1, 12)):
        damaged[rng.randrange(len(damaged))] ^= rng.randrange(1, 256)
    return bytes(damaged)


def decoded_video(path) -> int:
    """Frames of the output's video, decoded strictly (an error fails the test)."""
    with av.open(str(path)) as container:
        return sum(1 for _ in container.decode(video=0))


@pytest.mark.parametrize("container", ["mp4", "mkv"])
@pytest.mark.parametrize("seed", range(VARIANTS))
def test_damaged_media_gives_a_complete_output_or_a_clean_error(tmp_path, write_pipeline, clean,
                                                                container, seed):
    source = tmp_path / f"damaged.{container}"
    source.write_bytes(damaged(clean[container].read_bytes(), seed))
    target = tmp_path / f"out.{container}"
    try:
        summary = stabilizer(write_pipeline)(source, target)
    except MediaError as error:
        message = str(error)  # one line naming the input, or the sink's setting at fault
        assert "\n" not in message and (str(source) in message or message.startswith("stages."))
        assert not target.exists() and leftovers(tmp_path) == []
        return
    assert decoded_video(target) == summary.frames <= FRAMES
    with av.open(str(target)) as output:  # the copied audio demuxes (its packets are as given)
        assert [packet for packet in output.demux(audio=0)]
    if summary.frames < FRAMES:
        assert any(str(source) in warning for warning in summary.warnings)
    assert leftovers(tmp_path) == []
