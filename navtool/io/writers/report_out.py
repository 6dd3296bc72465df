"""``report --write-mcap``: a new MCAP with everything in the input plus the plots (as
``sensor_msgs/msg/CompressedImage`` on ``/navtool/plots/<name>`` and as attachments), error
time series on ``/navtool/error/<solution>`` (``geometry_msgs/msg/Vector3Stamped``, ENU m) and
the metrics as metadata ``navtool.metrics``. Written atomically; naming the input replaces it
only after the new file is complete and read back."""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path

import numpy as np

from navtool.errors import InputError
from navtool.io.codecs import ros_msgs as rm
from navtool.io.writers.mcap_write import McapOut
from navtool.report.metrics import _interp


def write_report_mcap(src: Path, dst: Path, log, metrics: dict, plots: dict, html_path: Path):
    from mcap.reader import make_reader

    src, dst = Path(src), Path(dst)
    same = src.resolve() == dst.resolve()
    target = dst
    if same:
        fd, tmp = tempfile.mkstemp(prefix=f".{dst.name}.", suffix=".mcap", dir=dst.parent)
        os.close(fd)
        target = Path(tmp)
    with McapOut(target) as out:
        with open(src, "rb") as f:
            r = make_reader(f)
            for schema, ch, m in r.iter_messages():
                out.write_raw(
                    ch.topic, schema.name, m.log_time, m.data, m.publish_time, schema.data.decode()
                )
            for md in r.iter_metadata():
                if md.name != "navtool.metrics":
                    out.metadata(md.name, dict(md.metadata))
            for a in r.iter_attachments():
                out.attachment(a.name, a.media_type, a.data, a.log_time)
        f_ = rm.MsgFactory(out.ts)
        t_end = int(log.solutions["fused"].t_ns[-1])
        t_start = int(log.solutions["fused"].t_ns[0])
        for name, p in plots.items():
            data = Path(p).read_bytes()
            # at the start (Foxglove's Image panel shows it from t0) and again at the end
            for t in (t_start, t_end):
                img = f_.T["sensor_msgs/msg/CompressedImage"](
                    header=f_.header(t, "map"), format="png", data=np.frombuffer(data, np.uint8)
                )
                out.write(f"/navtool/plots/{name}", "sensor_msgs/msg/CompressedImage", t, img)
            out.attachment(f"{name}.png", "image/png", data, t_end)
        out.attachment("report.html", "text/html", Path(html_path).read_bytes(), t_end)
        if log.reference is not None:
            V3 = f_.T["geometry_msgs/msg/Vector3Stamped"]
            for name, sol in log.solutions.items():
                p, _, _, ok = _interp(log.reference, sol.t_ns)
                e = sol.pos_n_m - p
                for i in np.nonzero(ok)[0]:
                    t = int(sol.t_ns[i])
                    out.write(
                        f"/navtool/error/{name}",
                        "geometry_msgs/msg/Vector3Stamped",
                        t,
                        V3(header=f_.header(t, "map"), vector=f_.vec3(e[i])),
                    )
        out.metadata("navtool.metrics", {"json": json.dumps(metrics, default=float)})
    if same:
        try:  # verify before replacing the input
            with open(target, "rb") as f:
                make_reader(f).get_summary()
        except Exception as exc:
            os.unlink(target)
            raise InputError(f"{dst}: the new file did not verify ({exc}); input kept") from exc
        os.replace(target, dst)
    return dst
