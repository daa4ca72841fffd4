#!/usr/bin/env python3
"""A minimal ground station on pymavlink: listens on udpin:127.0.0.1:PORT,
waits for the vehicle's heartbeat, asks for the parameter list and the
mission count, receives for a few seconds and prints one JSON object
with what it parsed (message counts, sequence numbers, parameters)."""

import json
import os
import sys
import time

os.environ['MAVLINK20'] = '1'  # parse MAVLink 2 frames
from pymavlink import mavutil  # noqa: E402


def main():
    port = int(sys.argv[1])
    seconds = float(sys.argv[2]) if len(sys.argv) > 2 else 4.0
    m = mavutil.mavlink_connection('udpin:127.0.0.1:%d' % port, dialect='common',
                                   source_system=255, source_component=190)
    print('ready', flush=True)
    hb = m.wait_heartbeat(timeout=60)
    if hb is None:
        print(json.dumps({'error': 'no heartbeat'}))
        return
    m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID,
                         0, 0, 0)
    m.mav.param_request_list_send(m.target_system, m.target_component)
    m.mav.mission_request_list_send(m.target_system, m.target_component, 0)
    counts = {'HEARTBEAT': 1}
    seqs = [hb.get_seq()]
    params = {}
    mission_count = None
    heartbeat_type = hb.type
    battery = None
    bad = 0
    end = time.time() + seconds
    while time.time() < end:
        msg = m.recv_match(blocking=True, timeout=0.5)
        if msg is None:
            continue
        t = msg.get_type()
        if t == 'BAD_DATA':
            bad += 1
            continue
        counts[t] = counts.get(t, 0) + 1
        seqs.append(msg.get_seq())
        if t == 'PARAM_VALUE':
            params[msg.param_id] = msg.param_value
        elif t == 'MISSION_COUNT':
            mission_count = msg.count
        elif t == 'SYS_STATUS':
            battery = dict(battery or {}, voltage_mv=msg.voltage_battery,
                           current_ca=msg.current_battery, remaining_pct=msg.battery_remaining)
        elif t == 'BATTERY_STATUS':
            battery = dict(battery or {}, status_cell0_mv=msg.voltages[0],
                           status_consumed_mah=msg.current_consumed,
                           status_remaining_pct=msg.battery_remaining,
                           status_current_ca=msg.current_battery)
    print(json.dumps({'counts': counts, 'seqs': seqs, 'params': params, 'bad': bad,
                      'mission_count': mission_count, 'heartbeat_type': heartbeat_type,
                      'battery': battery}))


if __name__ == '__main__':
    main()
