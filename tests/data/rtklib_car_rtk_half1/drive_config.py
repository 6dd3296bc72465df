#!/usr/bin/env python3
"""
===============================================================================
 Project:    Sensor Fusion for GNSS/IMU (Loosely Coupled Kalman Filter)
 File:       drive_config.py
 Author:     Tim Everett
 Copyright:  (c) 2025 Tim Everett
 License:    BSD 3 License (see LICENSE file for details)

 Description:
     Configuration file for sample data in the drive_0708 folder.  This data is
     from a roof-mounted GNSS reciever and IMU on a car.  The first half of the
     data set is on residential streets on a hill, and the second half is tighter
     turns in a flat parking lot.

===============================================================================
"""

import numpy as np
from imu_math import Init

# IMU parameters
imu_sample_rate = 100
imu_offset = [0.0, 0.0, -0.65]  # offset from system origin: forward, right, down
gyro_noise_PSD = 0.0038  # deg/sec/sqrt(Hz)
accel_noise_PSD = 70  # ug/sqrt(Hz)
accel_bias_PSD = 7  # ug/sqrt(Hz)
gyro_bias_PSD = 3.8e-5  # deg/sec^2/sqrt(Hz)
accel_scale_noise_SD = 0.7
gyro_scale_noise_SD = 3.8e-6
imu_misalign = np.array([180.0, 0.0, 180.0])  # IMU orientation
imu_misalign += np.array([0, -6.79, 5.35])  # IMU misalign to body frame (degrees rpy)

# GNSS parameters
gnss_offset = [0, -0.05, -0.65]  # offset from system origin: forward, right, down (m)

# Magnetometer parameters
mag_enable = False

# ratio of specs to process noise stdevs to account for unmodeled errors
imu_noise_factors = [
    1,
    2,
    4,
    2,
    0.25,
    0.25,
]  # attitude, velocity, accel bias, gyro bias, accel scale, gyro scale
gnss_noise_factors = [1, 1]  # position, velocity

# Initial uncertainties
init = Init()
init.att_unc = [10, 10, 100]  # initial attitude uncertainty per axis in (deg)
init.vel_unc = [0.05, 0.05, 0.1]  # initial velocity uncertainty per axis (m/s)
init.pos_unc = [0.05, 0.05, 0.1]  # initial position uncertainty per axis (m)
init.bias_acc_unc = 0.2  # initial accel bias uncertainty (m/sec^2)
init.bias_gyro_unc = 0.2  # initial gyro bias uncertainty (deg/sec)
init.scale_acc_unc = 0.001
init.scale_gyro_unc = 0.001

# Run specific parameters
scale_factors = False  # Kalman filter scale factor states enabled
imu_t_off = -0.125  # time to add to IMU time stamps to acccount for logging delay (sec)
run_dir = [1]  # run direction ([-1]=backwards, [1]=forwards, [-1,1] = combined)
gnss_epoch_step = 1  # GNSS input sample decimation (1=use all GNSS samples)
out_step = 1  # Output decimation [1=include all samples]
float_err_gain = 2  # mulitplier on pos/vel stdevs if in float mode
single_err_gain = 5  # mulitplier on pos/vel stdevs if in single mode

# Velocity matching
vel_match = True  # do velocity matching at end of coast
vel_match_min_t = 1  # min GNSS outage to invoke vel match (seconds)

# Zero Velocity update
zupt_enable = True
zupt_epcoh_count = 50
zupt_accel_thresh = 0.25  # m/sec^2
zupt_gyro_thresh = 0.25  # deg/sec
zupt_vel_SD = 0.01  # standard dev (m/sec)
zaru_gyro_SD = 0.01  # standard dev (deg/sec)

# Initial yaw alignment
yaw_align = True  # use GNSS heading to initialize yaw
yaw_align_min_vel = 1.0  # min vel (m/sec)
yaw_off = 0  # adjustment from initial yaw or mag (deg), just needs to be approximate
init_yaw_with_mag = False

# Non-holomonic constrains (NHC) update
nhc_enable = False
nhc_epcoh_count = 100
nhc_min_vel = 1.0
nhc_gyro_thesh = 20  # deg/sec
nhc_vel_SD = 0.25  # standard dev m/sec
nhc_vel_SD_coast = 0.05  # standard dev m/sec

# Testing/Debug
disable_imu = False  # enable to Run GNSS only
start_coast = 40  # start of simulated GNSS outages (secs)
end_coast = 30  # end of simulated GNSS outages (secs before end)
coast_len = 15  # length of simulated  GNSS outages (secs)
num_epochs = 0  # num epochs to run (0=all)
gyro_bias_err = [0, 0, 0]  # Add constant error to gyro biases (deg/sec)
accel_bias_err = [0, 0, 0]  # Add constant error to acc biases (m/sec^2)
gyro_scale_factor = [1, 1, 1]
accel_scale_factor = [1, 1, 1]

# Plotting
plot_results = True
plot_bias_data = True  # plot accel and gyro bias states
plot_imu_data = False  # plot accel, gyro raw data
plot_unc_data = False  # plot Kalman filter uncertainties
