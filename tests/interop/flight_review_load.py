#!/usr/bin/env python3
"""Loads a ULog file as PX4 Flight Review does and prints what it found.

Flight Review (github.com/PX4/flight_review, app/plot_app/helper.py,
load_ulog_file) opens a log with pyulog, keeping only the topics below;
a log without them is judged empty. This script keeps the same list,
derives roll/pitch/yaw from the quaternions as Flight Review does, and
prints one JSON object: per topic the row count and a few column sums,
the parameters, the logged messages and the navigation-state changes.
"""

import json
import math
import sys

from pyulog import ULog

# The topic list of Flight Review's load_ulog_file (a fact about that tool).
FLIGHT_REVIEW_TOPICS = [
    'battery_status', 'distance_sensor', 'esc_status',
    'estimator_status', 'sensor_combined', 'cpuload',
    'vehicle_gps_position', 'vehicle_local_position',
    'vehicle_local_position_setpoint',
    'vehicle_global_position', 'actuator_controls_0',
    'actuator_controls_1', 'actuator_outputs',
    'vehicle_angular_velocity', 'vehicle_attitude', 'vehicle_attitude_setpoint',
    'vehicle_rates_setpoint', 'rc_channels',
    'position_setpoint_triplet', 'vehicle_attitude_groundtruth',
    'vehicle_local_position_groundtruth', 'vehicle_visual_odometry',
    'vehicle_status', 'airspeed', 'airspeed_validated', 'manual_control_setpoint',
    'rate_ctrl_status', 'vehicle_air_data',
    'vehicle_magnetometer', 'system_power', 'tecs_status',
    'sensor_baro', 'sensor_accel', 'sensor_accel_fifo',
    'sensor_gyro_fifo', 'vehicle_angular_acceleration',
    'ekf2_timestamps', 'manual_control_switches', 'event',
    'vehicle_imu_status', 'actuator_motors', 'actuator_servos',
    'vehicle_thrust_setpoint', 'vehicle_torque_setpoint',
    'failsafe_flags', 'device_information',
]


def euler(q0, q1, q2, q3):
    roll = math.atan2(2.0 * (q0 * q1 + q2 * q3), 1.0 - 2.0 * (q1 * q1 + q2 * q2))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (q0 * q2 - q3 * q1))))
    yaw = math.atan2(2.0 * (q0 * q3 + q1 * q2), 1.0 - 2.0 * (q2 * q2 + q3 * q3))
    return roll, pitch, yaw


def finite_sum(values):
    return float(sum(float(v) for v in values if math.isfinite(float(v))))


def main():
    ulog = ULog(sys.argv[1], FLIGHT_REVIEW_TOPICS, disable_str_exceptions=True)
    out = {'topics': {}, 'params': {}, 'messages': [], 'nav_state_changes': []}
    for d in ulog.data_list:
        cols = {}
        for name in sorted(d.data.keys()):
            cols[name] = finite_sum(d.data[name])
        out['topics'][d.name] = {'n': len(d.data['timestamp']), 'sums': cols}
        if d.name in ('vehicle_attitude', 'vehicle_attitude_setpoint'):
            k = 'q' if d.name == 'vehicle_attitude' else 'q_d'
            rows = zip(*(d.data['%s[%d]' % (k, i)] for i in range(4)))
            angles = [euler(*map(float, r)) for r in rows]
            out['topics'][d.name]['max_abs_roll_deg'] = max(
                abs(math.degrees(a[0])) for a in angles)
            out['topics'][d.name]['max_abs_pitch_deg'] = max(
                abs(math.degrees(a[1])) for a in angles)
    for k, v in ulog.initial_parameters.items():
        out['params'][k] = float(v)
    for m in ulog.logged_messages:
        out['messages'].append([int(m.log_level), int(m.timestamp), m.message])
    status = [d for d in ulog.data_list if d.name == 'vehicle_status']
    if status:
        out['nav_state_changes'] = [[int(t), int(v)]
                                    for t, v in status[0].list_value_changes('nav_state')]
    out['info'] = {k: str(v) for k, v in ulog.msg_info_dict.items()}
    # Flight Review shows the software version from these two.
    out['version'] = ulog.get_version_info_str()
    print(json.dumps(out))


if __name__ == '__main__':
    main()
