"""Fusion configuration: vehicle geometry, sensor noise, measurement switches.

A ``vehicle.toml`` (all keys optional; defaults in brackets)::

    [vehicle]
    wheelbase_m = 2.7             # m, rear axle to front axle (the bicycle model)
    steering_ratio = 1.0          # steering-wheel angle / road-wheel angle (1: road-wheel)
    imu_lever_m = [1.2, 0.0, 0.5] # IMU position in the vehicle frame (FLU, rear-axle centre)
    gnss_lever_m = [1.0, 0.0, 1.5] # GNSS antenna position in the vehicle frame (FLU), m
    imu_mounting_rpy_deg = [0, 0, 0]  # IMU→vehicle rotation prior (refined by the filter;
                                      # measured from the log instead when > 10° off)
    output_point_m = "rear_axle"  # pose reported for: "rear_axle", "imu", "antenna" or [x,y,z]
    kind = "auto"                 # car | robot (no-sideslip constraint even without wheels) |
                                  # drone | handheld (none); auto: ground unless it tumbles

    [noise]                       # default: MPU-6050 datasheet (thesis ch. 10)
    accel_nd_mps2_rthz = 0.0039   # accelerometer white noise density (VRW)
    gyro_nd_rps_rthz = 8.7e-5     # gyro white noise density (ARW)
    accel_bias_rw_mps2_rts = 1e-4 # accelerometer bias random walk
    gyro_bias_rw_rps_rts = 1e-5   # gyro bias random walk
    accel_bias_sigma_mps2 = 0.1   # initial uncertainty
    gyro_bias_sigma_rps = 0.0175  # 1°/s (prior at a moving start; measured at a standstill)
    gyro_scale_sigma = 0.01       # yaw-rate scale error of the gyro (relative), estimated
    wheel_speed_sigma_mps = 0.05  # wheel speed measurement σ (adapted from the data, never below)
    nhc_sigma_mps = 0.05          # lateral/vertical velocity allowed by the constraint
    steering_sigma_rad = 0.002    # steering angle measurement σ
    yaw_rate_model_sigma_rps = 0.005  # bicycle-model yaw rate error (slip, geometry)
    odo_scale_sigma = 0.03        # prior σ of the odometer scale (estimated)
    steering_offset_sigma_rad = 0.0175  # prior σ of the steering offset (estimated)
    mounting_sigma_rad = 0.035    # prior σ of the IMU→vehicle rotation, per axis (estimated)
    mag_heading_sigma_deg = 5.0   # used when no GNSS fix came in the last 60 s
    gnss_sigma_floor_m = 0.3      # added to every fix's σ (an RTK fix's floor: 2 cm)
    gnss_vertical_sigma_m = 0     # fixes' vertical σ at least this (1000: ignore GNSS height)
    gnss_vel_sigma_floor_mps = 0.05  # added to the receiver velocity's σ
    zupt_sigma_mps = 0.01         # zero-velocity σ at a standstill
    odometry_height_sigma_m = 0.1 # an aircraft's odometry height (sonar, VIO) σ
    baro_sigma_m = 0.5            # an aircraft's barometric height σ (without such height)
    imu_lever_sigma_m = 0.5       # the lever arms are estimated from this prior
    gnss_lever_sigma_m = 0.5      # prior σ of the antenna lever arm (estimated)
    gnss_time_offset_sigma_s = 0.3 # residual GNSS latency, estimated as a state
    gnss_time_offset_rw_s_rts = 1e-5  # its random walk, s/√s (a latency is constant)
    gnss_error_sigma_h_m = 0      # receiver's correlated error (Gauss–Markov states, m): "auto"
    gnss_error_sigma_v_m = 0      # splits the reported σ by the fixes' measured scatter; 0: off
    gnss_error_tau_s = 60.0       # correlation time of that error, s

    [filter]
    epoch_hz = 10.0               # propagation/update epochs (IMU is integrated in between)
    gate_chi2_prob = 0.9995       # innovation gate per measurement
    magnetic_declination_deg = "auto"  # deg east, or "auto": World Magnetic Model at the origin
    use_mag = true                # magnetometer heading updates (when the field is usable)
    use_gnss_velocity = true      # receiver velocity: GPSFix speed/track, or a /gnss/vel twist
    use_steering = true           # steering angle → yaw rate (bicycle model)
    use_wheel_yaw_rate = true     # left out anyway when it is not the gyro's (skid steer)
    imu_orientation = "auto"      # the device's own orientation (sensor_msgs/Imu): "auto" =
                                  # yaw when there is neither magnetometer nor GNSS and it does
                                  # not drift at standstill; "yaw", "full" (roll, pitch, yaw:
                                  # trust the device's AHRS), or "off"
    imu_orientation_sigma_deg = 2.0  # σ of the device's own orientation when fused
    smooth = true                 # RTS smoother (false: the causal filter only, --no-smooth)
    gnss_time_offset = "auto"     # s added to GNSS stamps; "auto" estimates it from the data
                                  # (the causal filter holds the correlation's estimate where
                                  # it is good to hundredths: wheel speed, an RTK track)
    gnss_clock_ppm = "auto"       # the IMU clock's rate against the fixes' (a logger clock not
                                  # on GPS time): GNSS stamps re-stamped; "auto": estimated
                                  # where the fixes fall behind along track over ≥ 5 min; 0: off
    wheel_time_offset = "auto"    # s added to wheel-speed stamps; "auto": from the data
    initial_heading_deg = "auto"  # vehicle heading at the start, ENU yaw deg (0 east, 90 north)
    initial_heading_sigma_deg = 10.0  # its σ
    initial_gyro_bias_rps = "auto"  # [x, y, z] rad/s in IMU axes, when known at a moving start
    time_base = "imu"             # the solutions' clock: "imu" stamps, or "gnss" (the receiver's:
                                  # the IMU stamps moved by the estimated GNSS time offset)
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from navtool.errors import ConfigError

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib


@dataclass(frozen=True)
class VehicleConfig:
    wheelbase_m: float = 2.7
    steering_ratio: float = 1.0
    imu_lever_m: tuple[float, float, float] = (1.2, 0.0, 0.5)
    gnss_lever_m: tuple[float, float, float] = (1.0, 0.0, 1.5)
    imu_mounting_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # the point whose pose the solutions carry: "rear_axle" (base_link), "imu", "antenna"
    # (the estimated lever arms) or [x, y, z] m in the vehicle frame (a camera, a reference INS)
    output_point_m: str | tuple[float, float, float] = "rear_axle"
    # what carries the IMU: "car" or "robot" (a ground vehicle: no sideslip, so the
    # lateral/vertical velocity constraint aids it even without wheel speed), "drone" or
    # "handheld" (none); "auto": a ground vehicle unless the IMU turns about its horizontal
    # axes like a hand or an aircraft (``navtool.nav.kind``)
    kind: str = "auto"

    @property
    def ground(self) -> bool:
        return self.kind in ("car", "robot", "auto")


VEHICLE_KINDS = ("auto", "car", "robot", "drone", "handheld")


@dataclass(frozen=True)
class NoiseConfig:
    """Default: MPU-6050 datasheet densities (thesis tables 10.3, 10.7), with bias random walks
    typical of consumer MEMS. Units in the names."""

    accel_nd_mps2_rthz: float = 400e-6 * 9.80665
    gyro_nd_rps_rthz: float = np.radians(0.005)
    accel_bias_rw_mps2_rts: float = 1e-4
    gyro_bias_rw_rps_rts: float = 1e-5
    accel_bias_sigma_mps2: float = 0.1
    # prior at a moving start (at a standstill the bias is measured). 1°/s, not the ±5 °/s a
    # consumer part's datasheet allows: measured, the GNSS course and the iterations find
    # biases of 6 °/s from this prior, while a 5 °/s prior with a heading known only to ±180°
    # lets the first pass diverge (simulated consumer drive, tests/test_nav.py)
    gyro_bias_sigma_rps: float = np.radians(1.0)
    # the gyro's scale error about the vehicle's vertical axis, relative (an MPU-6050's
    # sensitivity tolerance is ±3 %; a gyro calibration leaves ~0.3 %, the prior then used)
    gyro_scale_sigma: float = 0.01
    wheel_speed_sigma_mps: float = 0.05
    nhc_sigma_mps: float = 0.05
    steering_sigma_rad: float = 0.002
    yaw_rate_model_sigma_rps: float = 0.005
    odo_scale_sigma: float = 0.03
    steering_offset_sigma_rad: float = np.radians(1.0)
    mounting_sigma_rad: float = np.radians(2.0)
    imu_lever_sigma_m: float = 0.5  # uncertainty of the configured lever arms (estimated)
    gnss_lever_sigma_m: float = 0.5
    # residual GNSS time offset after the clock estimate (a receiver's latency of 0.05–0.3 s),
    # estimated as a state
    gnss_time_offset_sigma_s: float = 0.3
    # the time offset state's random walk, s/√s: a receiver's latency is constant. A clock
    # drifting against the IMU's is re-stamped instead (``filter.gnss_clock_ppm``); its
    # estimate is a pass with 3 ms/√s (``pipeline``)
    gnss_time_offset_rw_s_rts: float = 1e-5
    # the receiver's time-correlated position error (first-order Gauss–Markov states, ENU):
    # σ horizontal / vertical and correlation time. "auto": the fixes' white scatter is
    # measured after a first pass and the rest of their reported σ goes to the states
    # (``navtool.nav.gnss_error``). 0 (default): off, fixes white as reported. Off by default
    # because, measured, the states cost accuracy where the IMU has unmodelled scale errors
    # (CANedge drive: median drift 0.52 % off, 0.64 % auto, 0.62 % at 0.5 m) while they make
    # the covariance honest (simulated consumer drive: NEES in its band 6 % → 76 % of epochs)
    gnss_error_sigma_h_m: float | str = 0.0
    gnss_error_sigma_v_m: float | str = 0.0
    gnss_error_tau_s: float = 60.0
    mag_heading_sigma_deg: float = 5.0
    gnss_sigma_floor_m: float = 0.3
    # the fixes' vertical σ at least this (m); 0: as reported. A receiver's height is often
    # far worse than its covariance says (a robot's SBAS fixes: ±20 m): "auto"-raised from
    # the residuals when the height alone disagrees (``pipeline``), 1e3 = 2-D fixes
    gnss_vertical_sigma_m: float = 0.0
    gnss_vel_sigma_floor_mps: float = 0.05
    zupt_sigma_mps: float = 0.01
    # an aircraft's odometry pose height (its sonar or barometer, from its own origin), m
    odometry_height_sigma_m: float = 0.1
    # an aircraft's barometric height (its height from the pressure's change), m; used
    # without an odometry height
    baro_sigma_m: float = 0.5

    def gyro_scale_prior(self, calibrated: bool) -> float:
        """σ of the gyro's yaw-rate scale error at the start: ``gyro_scale_sigma``, at most
        0.3 % when a gyro calibration (its scale matrix) is applied."""
        return min(self.gyro_scale_sigma, 0.003) if calibrated else self.gyro_scale_sigma


@dataclass(frozen=True)
class FilterConfig:
    # 5 halves the fusion time (fewer covariance propagations and odometry updates); measured
    # on the 1 h simulated calibrated drive 0.047 % / 0.28 m (10 Hz: 0.049 % / 0.27 m), the
    # real CANedge drive 0.44 % both, the consumer profile 0.307 % (10 Hz: 0.299 %)
    epoch_hz: float = 10.0
    gate_chi2_prob: float = 0.9995
    magnetic_declination_deg: float | str = "auto"  # "auto": World Magnetic Model
    use_mag: bool = True
    use_gnss_velocity: bool = True  # the receiver's velocity (GPSFix speed/track, /gnss/vel)
    use_steering: bool = True
    use_wheel_yaw_rate: bool = True
    imu_orientation: str = "auto"  # "auto" | "yaw" | "full" | "off" (see the module doc)
    imu_orientation_sigma_deg: float = 2.0
    smooth: bool = True
    # GNSS-to-IMU clock offset, s added to the GNSS stamps: "auto" estimates it (applied
    # only on a clear correlation peak, see nav/timesync.py), a number sets it
    gnss_time_offset: str | float = "auto"
    # the IMU clock's rate against the fixes', ppm (parts per million, positive: the IMU's runs
    # fast; a logger's clock not disciplined to GPS time, 0.3 s over 20 min at 250 ppm): the
    # GNSS stamps are re-stamped onto it, t + ppm·1e-6·(t − the IMU's first stamp). "auto":
    # estimated where the fixes' along-track residuals grow with time (``nav.clockrate``,
    # needs ≥ 5 min), 0: none
    gnss_clock_ppm: str | float = "auto"
    # wheel-speed-to-IMU clock offset, s added to the wheel stamps (CAN speed is often late or
    # filtered): "auto" estimates it from the accelerometer, a number sets it
    wheel_time_offset: str | float = "auto"
    # what is known of the start (else found from the log): the vehicle's heading, ENU yaw in
    # degrees (0 = east, 90 = north) with its σ, and the gyro bias (rad/s, IMU axes)
    initial_heading_deg: str | float = "auto"
    initial_heading_sigma_deg: float = 10.0
    initial_gyro_bias_rps: str | tuple[float, float, float] = "auto"
    # the clock the solutions are stamped on: "imu" (the log's IMU stamps, default) or "gnss"
    # (the receiver's: GPS time when its stamps are, RTKLIB .pos, NMEA, UBX, a ULog's GPS):
    # the IMU stamps moved by the GNSS time offset the fusion estimated
    time_base: str = "imu"


OUTPUT_POINTS = ("rear_axle", "imu", "antenna")


def parse_output_point(v, where: str = "--output-point"):
    """A point name, or three numbers (a list, or "x,y,z"), m in the vehicle frame."""
    if isinstance(v, str) and v in OUTPUT_POINTS:
        return v
    if isinstance(v, str):
        try:
            v = tuple(float(x) for x in v.split(","))
        except ValueError:
            v = ()
    if isinstance(v, (tuple, list)) and len(v) == 3 and all(isinstance(x, (int, float)) for x in v):
        return tuple(float(x) for x in v)
    raise ConfigError(f"{where} = {v!r}: use {', '.join(OUTPUT_POINTS)} or x,y,z in metres")


@dataclass(frozen=True)
class FuseConfig:
    vehicle: VehicleConfig = field(default_factory=VehicleConfig)
    noise: NoiseConfig = field(default_factory=NoiseConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    outages_s: tuple[tuple[float, float], ...] = ()  # masked GNSS windows (start, duration)
    source: str = "defaults"

    @classmethod
    def load(cls, path: str | Path | None) -> FuseConfig:
        if path is None:
            return cls()
        p = Path(path)
        if not p.exists():
            raise ConfigError(f"--config {p}: no such file")
        try:
            d = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"--config {p}: invalid TOML: {exc}") from exc
        parts = {"vehicle": VehicleConfig, "noise": NoiseConfig, "filter": FilterConfig}
        unknown = set(d) - set(parts)
        if unknown:
            raise ConfigError(f"--config {p}: unknown sections {sorted(unknown)}")
        kw: dict[str, Any] = {}
        for name, klass in parts.items():
            sect = d.get(name, {})
            names = {f.name for f in fields(klass)}
            bad = set(sect) - names
            if bad:
                raise ConfigError(
                    f"--config {p}: unknown keys in [{name}]: {sorted(bad)}; known: {sorted(names)}"
                )
            conv = {k: tuple(v) if isinstance(v, list) else v for k, v in sect.items()}
            kw[name] = klass(**conv)
        for key in ("gnss_error_sigma_h_m", "gnss_error_sigma_v_m"):
            val = getattr(kw["noise"], key)
            if val != "auto" and (not isinstance(val, (int, float)) or val < 0):
                raise ConfigError(f'--config {p}: [noise] {key} = {val!r}: use "auto" or m ≥ 0')
        parse_output_point(kw["vehicle"].output_point_m, f"--config {p}: [vehicle] output_point_m")
        fc = kw["filter"]
        keys = ("initial_heading_deg", "gnss_time_offset", "wheel_time_offset", "gnss_clock_ppm")
        for key in keys:
            val = getattr(fc, key)
            if val != "auto" and not isinstance(val, (int, float)):
                raise ConfigError(f'--config {p}: [filter] {key} = {val!r}: use "auto" or a number')
        bias = fc.initial_gyro_bias_rps
        if bias != "auto" and (not isinstance(bias, tuple) or len(bias) != 3):
            raise ConfigError(
                f'--config {p}: [filter] initial_gyro_bias_rps = {bias!r}: use "auto" or [x, y, z]'
            )
        if kw["vehicle"].kind not in VEHICLE_KINDS:
            raise ConfigError(
                f'--config {p}: [vehicle] kind = "{kw["vehicle"].kind}": use '
                + ", ".join(f'"{k}"' for k in VEHICLE_KINDS)
            )
        tb = kw["filter"].time_base
        if tb not in ("imu", "gnss"):
            raise ConfigError(f'--config {p}: [filter] time_base = "{tb}": use "imu" or "gnss"')
        orient = kw["filter"].imu_orientation
        if orient not in ("auto", "yaw", "full", "off"):
            raise ConfigError(
                f'--config {p}: imu_orientation = "{orient}": use "auto", "yaw", "full" or "off"'
            )
        return cls(**kw, source=str(p))

    def in_outage(self, t_s: np.ndarray) -> np.ndarray:
        """(N,) bool: the times (s from the first IMU sample) inside a masked GNSS window."""
        t = np.asarray(t_s, float)
        m = np.zeros(t.shape, bool)
        for a, d in self.outages_s:
            m |= (t >= a) & (t < a + d)
        return m

    def with_vehicle(self, **kw) -> FuseConfig:
        kw = {k: v for k, v in kw.items() if v is not None}
        return replace(self, vehicle=replace(self.vehicle, **kw)) if kw else self

    def with_filter(self, **kw) -> FuseConfig:
        kw = {k: v for k, v in kw.items() if v is not None}
        return replace(self, filter=replace(self.filter, **kw)) if kw else self

    def as_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)
