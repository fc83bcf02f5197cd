"""The benchmark (``bench/run.py``): stabflow against ffmpeg's vid.stab; not part of the tests."""
