import sys
from pathlib import Path

import pytest
import yaml

TESTS = Path(__file__).parent
sys.path.insert(0, str(TESTS))

from media import write_clip  # noqa: E402

TEST_STAGES = TESTS / "stages_for_tests.py"
EXAMPLES = TESTS.parent / "examples"
# A chain made only of the test plugin's stages (source and sink stay the built-in PyAV ones).
TEST_CHAIN = {"features": "lk", "clusterer": "everyone", "motion": "median-shift",
              "smoother": "still", "compensator": "shift"}


@pytest.fixture(scope="session")
def clip(tmp_path_factory) -> Path:
    """24 frames, 160x120 h264, variable frame rate, with an AAC tone and a title."""
    path = tmp_path_factory.mktemp("clips") / "shaky.mp4"
    write_clip(path, metadata={"title": "stabflow test"})
    return path


@pytest.fixture
def write_pipeline(tmp_path):
    """Write a pipeline YAML built on the test chain; keyword sections replace its parts."""

    def write(name="pipeline.yaml", stages=None, **sections) -> Path:
        data = {"plugins": [str(TEST_STAGES)], "stages": {**TEST_CHAIN, **(stages or {})}}
        data.update(sections)
        path = tmp_path / name
        path.write_text(yaml.safe_dump(data))
        return path

    return write
