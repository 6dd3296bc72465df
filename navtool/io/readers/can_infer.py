"""A ``[can]`` mapping from the DBC's own names and units, for a CAN log given without one.

A DBC says what each signal is in words and units (``gnss_imu.AccelerationX`` "m/s^2",
``WHEEL_SPEEDS.WHEEL_SPEED_RL`` "km/h", ``STEER_ANGLE_SENSOR.STEER_ANGLE`` "deg"), as a
CSV's header does (``csv_infer``). Only messages that occur in the log are considered, and a
signal is taken only when its name *and* its unit agree (``LAT_ACCEL`` in m/s² is no
latitude): a three-axis accelerometer and gyro (x/y/z, or roll/pitch/yaw rates), latitude /
longitude in degrees with their message's altitude, accuracy, validity, fix type and
satellites, the rear wheels' speeds (else all wheels', else a vehicle speed; else the OBD-II
speed PID when it is on the bus), a steering angle. What was taken is said; anything else
needs a mapping (README, "Raw CAN with a DBC").
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from navtool.io.readers.can_files import Frames, obd_speed_frames, pgn
from navtool.io.units import dbc_unit

_ACC_UNITS = {"m/s^2", "m/s²", "m/s2", "g", "mg"}
_RATE_UNITS = {"deg/s", "°/s", "rad/s", "dps"}
_SPEED_UNITS = {"km/h", "kph", "kmh", "m/s", "mph"}
_ANGLE_UNITS = {"deg", "°", "degree", "degrees", "rad"}
_AXES = {"x": 0, "y": 1, "z": 2, "roll": 0, "pitch": 1, "yaw": 2}


def _words(name: str) -> list[str]:
    """``AngularRateX`` → angular, rate, x; ``WHEEL_SPEED_FL`` → wheel, speed, fl."""
    parts = re.findall(r"[A-Z]+(?=[A-Z][a-z]|\d|\b|_)|[A-Z]?[a-z]+|[A-Z]+|\d+", name)
    return [p.lower() for p in parts]


def _unit(sig) -> str:
    return (dbc_unit(str(sig.unit or "")) or "").lower()


def _present(msg, frames: Frames) -> bool:
    ids = np.unique(frames.can_id)
    if msg.frame_id in ids:
        return True
    if msg.frame_id > 0x7FF:  # J1939: the parameter group from any sender (can_read._rows)
        return bool(np.isin(pgn(np.int64(msg.frame_id)), pgn(ids[ids > 0x7FF])))
    return False


def _axis_triple(cands: list[tuple[str, str, int]]) -> list[str] | None:
    """Three signals, one per axis, from one message when one has all three."""
    by_msg: dict[str, dict[int, str]] = {}
    for msg, name, ax in cands:
        by_msg.setdefault(msg, {}).setdefault(ax, name)
    for axes in by_msg.values():
        if len(axes) == 3:
            return [axes[i] for i in range(3)]
    return None


def infer_can_map(db, frames: Frames) -> tuple[dict[str, Any] | None, str]:
    """The ``[can]`` mapping (without ``dbc``) the DBC ``db`` (cantools) names for the
    messages in ``frames``, and what was taken in words (or, with None, what is missing)."""
    msgs = [m for m in db.messages if _present(m, frames)]
    return infer_from_messages(msgs, bool(obd_speed_frames(frames).any()))


def infer_from_messages(msgs: list, obd: bool = False) -> tuple[dict[str, Any] | None, str]:
    """``infer_can_map`` over messages as given (a DBC's in the log, or a decoded MDF's
    channel groups: objects with ``name`` and ``signals`` of ``name``, ``unit``, ``length``);
    ``obd``: the OBD-II speed PID is on the bus."""
    acc, gyr = [], []
    lat = lon = None
    speeds: dict[str, list[str]] = {"rear": [], "wheel": [], "vehicle": []}
    steer = None
    by_name = {m.name: m for m in msgs}
    for msg in msgs:
        mw = set(_words(msg.name))
        gnss_msg = bool(mw & {"gnss", "gps", "nav", "pos", "position", "fix"})
        for sig in msg.signals:
            w = _words(sig.name)
            ws, u, full = set(w), _unit(sig), f"{msg.name}.{sig.name}"
            last = w[-1] if w else ""
            if u in _ACC_UNITS and ws & {"acc", "accel", "acceleration"} and last in "xyz":
                acc.append((msg.name, full, _AXES[last]))
            elif u in _RATE_UNITS and not ws & {"steer", "steering", "wheel"}:
                ax = next((_AXES[a] for a in ("roll", "pitch", "yaw") if a in ws), None)
                if ax is None and ws & {"gyro", "angular", "rate", "omega"} and last in "xyz":
                    ax = _AXES[last]
                if ax is not None:
                    gyr.append((msg.name, full, ax))
            elif u in _ANGLE_UNITS | {""} and ws & {"lat", "latitude"} and lat is None:
                lat = (msg, full)
            elif u in _ANGLE_UNITS | {""} and ws & {"lon", "lng", "longitude"} and lon is None:
                lon = (msg, full)
            elif (
                u in _SPEED_UNITS
                and not gnss_msg
                and (ws & {"speed", "spd", "velocity"} or any("geschw" in x for x in w))
            ):
                # (German names too: VW's ESP_HL_Radgeschw_02, hinten links = rear left)
                wheelish = any(x.startswith("rad") and "geschw" in x for x in w)
                if wheelish or ws & {"wheel", "whl", "wheels"} | mw & {"wheel", "wheels"}:
                    rear = ws & {"rl", "rr", "hl", "hr"} or (
                        ws & {"rear"} and ws & {"left", "right"}
                    )
                    speeds["rear" if rear else "wheel"].append(full)
                elif not ws & {"set", "target", "limit", "cruise", "engine"}:
                    speeds["vehicle"].append(full)
            elif (
                u in _ANGLE_UNITS
                and ws & {"steer", "steering", "sas", "swa"}
                and not ws & {"rate", "torque", "fraction", "speed", "offset"}
                and steer is None
            ):
                steer = full
    out: dict[str, Any] = {}
    said: list[str] = []
    a3, g3 = _axis_triple(acc), _axis_triple(gyr)
    if a3 and g3:
        out["imu"] = {"accel": a3, "gyro": g3}
        valid = _valid_flag(by_name[a3[0].split(".", 1)[0]])
        if valid:
            out["imu"]["valid"] = valid
        said.append(f"IMU accel {', '.join(a3)}, gyro {', '.join(g3)}")
    if lat and lon:
        gm = lat[0]
        out["gnss"] = {"lat": lat[1], "lon": lon[1]}
        extra = _gnss_extras(by_name, msgs, gm, out["gnss"])
        said.append(f"GNSS {lat[1]}, {lon[1]}" + (f" ({extra})" if extra else ""))
    speed = speeds["rear"] or speeds["wheel"] or speeds["vehicle"][:1]
    if not speed and obd:
        speed = ["obd.speed"]
    if speed:
        out["wheel"] = {"speed": speed if len(speed) > 1 else speed[0]}
        said.append(f"wheel speed {', '.join(speed)}" + (" (mean)" if len(speed) > 1 else ""))
        if steer:
            out["wheel"]["steering"] = steer
            said.append(f"steering {steer} (a steering-wheel angle needs [vehicle] "
                        "steering_ratio)")  # fmt: skip
    if not out:
        names = ", ".join(sorted(m.name for m in msgs)[:12]) or "none of the DBC's"
        return None, (
            f"no signal's name and unit say IMU (accel x/y/z in m/s², rates in deg/s), GNSS "
            f"(latitude/longitude in deg) or wheels (speed in km/h or m/s); messages in the "
            f"log: {names}"
        )
    return out, "; ".join(said)


def _valid_flag(msg) -> str | None:
    """A message's validity signal (one or two bits named …Valid), as Message.Signal."""
    for s in msg.signals:
        if "valid" in _words(s.name) and s.length <= 2:
            return f"{msg.name}.{s.name}"
    return None


def _gnss_extras(by_name: dict, msgs, gm, spec: dict) -> str:
    """Altitude, accuracies, fix type and satellites of the receiver's messages (those whose
    names share the position message's first word: gnss_pos, gnss_altitude, gnss_status),
    and the validity flag of each message used."""
    stem = (_words(gm.name) or [""])[0]
    group = [m for m in msgs if m is gm or (stem and (_words(m.name) or [""])[0] == stem)]
    for m in group:
        for s in m.signals:
            w, u, full = set(_words(s.name)), _unit(s), f"{m.name}.{s.name}"
            accuracy = w & {"accuracy", "acc", "std", "sigma", "hacc", "vacc"}
            if u == "m" and w & {"alt", "altitude", "height", "hgt"} and not accuracy:
                spec.setdefault("alt", full)
            elif u == "m" and accuracy and w & {"alt", "altitude", "height", "vertical", "vacc"}:
                spec.setdefault("sigma_up_m", full)
            elif u == "m" and accuracy and (m is gm or w & {"position", "horizontal", "hacc"}):
                spec.setdefault("sigma_m", full)
            elif w & {"fix"} and w & {"type", "mode"}:
                spec.setdefault("fix_type", full)
            elif w & {"satellites", "sats", "sv", "numsv", "nsat"}:
                spec.setdefault("sats", full)
    used = dict.fromkeys(spec[k].split(".", 1)[0] for k in ("lat", "alt") if k in spec)
    valid = [f for f in (_valid_flag(by_name[m]) for m in used) if f]
    if valid:
        spec["valid"] = valid
    return ", ".join(
        f"{k} {v if isinstance(v, str) else ' + '.join(v)}"
        for k, v in spec.items()
        if k not in ("lat", "lon")
    )
