"""Raw per-stream columns as read from a source, before clean-up and model construction."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class RawStream:
    """Columns of one stream from one source topic. ``cols`` map a field to a list/array."""

    stream: str  # imu | mag | gnss | wheel | reference
    topic: str
    msgtype: str
    source: str
    frame_id: str = ""
    t_ns: list[int] | np.ndarray = field(default_factory=list)
    cols: dict[str, Any] = field(default_factory=dict)

    def append(self, t: int, values: dict[str, Any]) -> None:
        self.t_ns.append(t)
        for k, v in values.items():
            self.cols.setdefault(k, []).append(v)

    def arrays(self) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        t = np.asarray(self.t_ns, dtype=np.int64)
        cols = {}
        for k, v in self.cols.items():
            if k == "names":
                continue
            cols[k] = np.asarray(v, dtype=float)
        return t, cols


@dataclass
class RawLog:
    streams: list[RawStream] = field(default_factory=list)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    sources: list[str] = field(default_factory=list)
    topics_seen: dict[str, str] = field(default_factory=dict)  # topic → type, all inputs
