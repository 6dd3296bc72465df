"""Edges of navtool: reading logs of every common format into a ``Recording`` and writing the
canonical MCAP. The only package that imports rosbags and mcap."""

from navtool.io.mapping import Mapping
from navtool.io.recording import read_recording, write_recording

__all__ = ["Mapping", "read_recording", "write_recording"]
