"""Sensor error profiles and vehicle geometry for the simulator.

Default figures are the thesis's datasheet tables (D'Andrea 2018, ch. 7 and 10):
MPU-6050 accelerometer noise 400 µg/√Hz, zero-g offset ±35 mg (x, y) / ±60 mg (z), range ±4 g,
sensitivity ±3 %, cross-axis ±2 %; gyroscope noise 0.005 °/s/√Hz, zero-rate offset ±20 °/s,
sensitivity ±3 %, cross-axis ±2 %, range ±250 °/s; FXOS8700CQ magnetometer 0.6 µT rms at
100 Hz, zero-flux offset ±10 µT.

``raw`` draws every error at datasheet size: what an uncalibrated device logs (calibration
sessions). ``calibrated`` keeps the datasheet *noise* but leaves the residual errors a good
calibration leaves (bias ~0.5 °/s and 5 mg, scale 0.3 %, hard iron 0.5 µT, soft iron
0.5 %), with in-run bias drift: the
default for drives, which the fusion filter must handle. ``consumer`` is an uncalibrated phone-
grade IMU on a car as teams record it (see ``CONSUMER``): what the defaults must survive.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from navtool.geodesy import G0_STANDARD

DEG = np.pi / 180
MG = 1e-3 * G0_STANDARD


@dataclass(frozen=True)
class SensorProfile:
    name: str = "calibrated"
    imu_rate_hz: float = 100.0
    accel_nd_mps2_rthz: float = 400e-6 * G0_STANDARD  # noise density
    gyro_nd_rps_rthz: float = 0.005 * DEG
    accel_offset_mps2: tuple[float, float, float] = (5 * MG, 5 * MG, 8 * MG)  # bound per axis
    gyro_bias_rps: float = 0.5 * DEG
    accel_scale: float = 0.003  # bound of the relative scale error
    accel_cross: float = 0.002
    gyro_scale: float = 0.003
    gyro_cross: float = 0.002
    accel_bias_rw_mps2_rts: float = 2e-5  # in-run bias random walk
    gyro_bias_rw_rps_rts: float = 2e-6
    accel_range_mps2: float = 4 * G0_STANDARD
    gyro_range_rps: float = 250 * DEG
    accel_lsb_mps2: float = G0_STANDARD / 8192
    gyro_lsb_rps: float = DEG / 131
    mag_rate_hz: float = 50.0
    mag_noise_T: float = 0.6e-6
    mag_hard_iron_T: float = 0.5e-6
    mag_soft_iron: float = 0.005
    wheel_rate_hz: float = 10.0
    wheel_scale_error: float = 0.02  # bound
    wheel_noise_mps: float = 0.02
    wheel_quant_mps: float = 0.01
    steering_offset_rad: float = 0.5 * DEG  # bound
    steering_noise_rad: float = 0.05 * DEG
    gnss_rate_hz: float = 1.0
    gnss_sigma_h_m: float = 2.0
    gnss_sigma_v_m: float = 3.0
    gnss_outlier_prob: float = 0.01
    # receiver error beyond white noise: first-order Gauss–Markov (σ, correlation time) per
    # axis, horizontal and vertical; multipath steps (per hour, 2–6 m for 5–20 s); latency
    gnss_gm_sigma_h_m: float = 0.0
    gnss_gm_sigma_v_m: float = 0.0
    gnss_gm_tau_s: float = 60.0
    gnss_multipath_per_h: float = 0.0
    gnss_latency_s: float = 0.0
    gnss_reported_sigma_m: tuple[float, float] | None = None  # hAcc, vAcc (None: the true σ)
    # sensor_msgs/NavSatStatus of the fixes (0 fix, 2 GBAS: an RTK rover's); the share of an
    # outage's epochs that still report a degraded fix (15 m off, 0-3 satellites: an urban
    # canyon), the rest none (0: a silent outage, as a tunnel or masked window)
    gnss_status: int = 0
    gnss_outage_degraded: float = 0.4
    # the drive: speed at the first sample (0: a 15 s standstill first), IMU mount, what the
    # steering signal is (steering-wheel angle = ratio × road-wheel angle), wheel-speed scale
    start_speed_mps: float = 0.0
    mounting_rpy_deg: tuple[float, float, float] | None = None  # None: the Vehicle's
    steering_ratio: float = 1.0
    odo_scale: float | None = None  # None: drawn within ±wheel_scale_error
    # parking manoeuvres (``motion.drive_script``), and whether the wheel speed is signed
    # (many CAN wheel-speed signals are not: a reversing car reads +v)
    reversing: bool = False
    wheel_speed_signed: bool = True


RAW = SensorProfile(
    name="raw",
    mag_hard_iron_T=10e-6,
    mag_soft_iron=0.05,
    accel_offset_mps2=(35 * MG, 35 * MG, 60 * MG),
    gyro_bias_rps=20 * DEG,
    accel_scale=0.03,
    accel_cross=0.02,
    gyro_scale=0.03,
    gyro_cross=0.02,
)
# a phone-grade IMU in a windshield mount on a car with CAN speed and steering-wheel angle and a
# consumer 5 Hz receiver (issue 9's real car minute): biases of degrees per second, 0.3 m/s²
# accelerometer offsets, a 4° pitched mount, correlated GNSS error with multipath and 0.15 s
# latency, a start at 8 m/s, CAN speed 1 % low
CONSUMER = SensorProfile(
    name="consumer",
    accel_offset_mps2=(0.3, 0.3, 0.3),
    gyro_bias_rps=3.0 * DEG,
    gyro_nd_rps_rthz=0.01 * DEG,
    accel_bias_rw_mps2_rts=5e-5,
    gyro_bias_rw_rps_rts=5e-6,
    # scale and cross-axis errors of a factory-trimmed part (not states of the filter: a
    # 1 % gyro scale error turns the heading by 1° per right-angle turn)
    accel_scale=0.005,
    accel_cross=0.005,
    gyro_scale=0.005,
    gyro_cross=0.005,
    wheel_quant_mps=0.01 / 3.6,
    gnss_rate_hz=5.0,
    gnss_sigma_h_m=0.3,
    gnss_sigma_v_m=0.5,
    gnss_outlier_prob=0.002,
    gnss_gm_sigma_h_m=1.5,
    gnss_gm_sigma_v_m=2.5,
    gnss_gm_tau_s=60.0,
    gnss_multipath_per_h=6.0,
    gnss_latency_s=0.15,
    gnss_reported_sigma_m=(2.0, 3.0),
    start_speed_mps=8.0,
    mounting_rpy_deg=(2.0, -4.0, 3.0),
    steering_ratio=15.0,
    odo_scale=0.99,
)
PROFILES = {"calibrated": SensorProfile(), "raw": RAW, "consumer": CONSUMER}


@dataclass(frozen=True)
class Vehicle:
    """Geometry in the vehicle frame (FLU at the rear-axle centre), metres."""

    wheelbase_m: float = 2.7
    imu_lever_m: tuple[float, float, float] = (1.2, 0.0, 0.5)
    gnss_lever_m: tuple[float, float, float] = (1.0, 0.0, 1.5)
    imu_mounting_rpy_deg: tuple[float, float, float] = (0.5, -1.0, 1.5)
    max_steer_rad: float = 0.55


@dataclass
class TrueParams:
    """The errors drawn for one simulated device; the calibration tests recover these.

    Models: accel ``calibrated = accel_matrix @ (raw - accel_offset)``; gyro likewise;
    magnetometer ``calibrated = soft_iron @ (raw - hard_iron)``; wheel ``measured =
    odo_scale * true``; steering ``measured = true + steering_offset``.
    """

    accel_matrix: np.ndarray
    accel_offset_mps2: np.ndarray
    gyro_matrix: np.ndarray
    gyro_bias_rps: np.ndarray
    mag_soft_iron: np.ndarray
    mag_hard_iron_T: np.ndarray
    odo_scale: float
    steering_offset_rad: float
    mounting_xyzw: np.ndarray
    extra: dict = field(default_factory=dict)

    def to_json(self) -> dict[str, str]:
        d = {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in asdict(self).items()}
        return {k: json.dumps(v) for k, v in d.items()}


def _inv_error_matrix(rng, scale: float, cross: float) -> np.ndarray:
    """A calibration matrix: inverse of raw = (I + S + C) true, S diagonal scale, C cross."""
    s = rng.uniform(-scale, scale, 3)
    c = rng.uniform(-cross, cross, (3, 3))
    np.fill_diagonal(c, 0.0)
    return np.linalg.inv(np.eye(3) + np.diag(s) + c)


def draw_params(rng: np.random.Generator, p: SensorProfile, v: Vehicle) -> TrueParams:
    a_off = rng.uniform(-1, 1, 3) * np.asarray(p.accel_offset_mps2)
    g_bias = rng.uniform(-1, 1, 3) * p.gyro_bias_rps
    si = np.eye(3) + rng.uniform(-p.mag_soft_iron, p.mag_soft_iron, (3, 3))
    si = 0.5 * (si + si.T)  # soft iron is symmetric
    return TrueParams(
        accel_matrix=_inv_error_matrix(rng, p.accel_scale, p.accel_cross),
        accel_offset_mps2=a_off,
        gyro_matrix=_inv_error_matrix(rng, p.gyro_scale, p.gyro_cross),
        gyro_bias_rps=g_bias,
        mag_soft_iron=si,
        mag_hard_iron_T=rng.uniform(-1, 1, 3) * p.mag_hard_iron_T,
        odo_scale=(
            p.odo_scale
            if p.odo_scale is not None
            else 1.0 + rng.uniform(-1, 1) * p.wheel_scale_error
        ),
        steering_offset_rad=float(rng.uniform(-1, 1) * p.steering_offset_rad),
        mounting_xyzw=Rotation.from_euler(
            "xyz", p.mounting_rpy_deg or v.imu_mounting_rpy_deg, degrees=True
        ).as_quat(),
    )
