#!/usr/bin/env python3
"""A DroneCAN servo node built on pydronecan (PyPI `dronecan`), for the HIL
interop test: a DroneCAN implementation that is not ours stands in for a
vendor's servo node on a SocketCAN interface.

    dronecan_servo.py IFACE NODE_ID ACTUATOR_ID[,ACTUATOR_ID...] [SECONDS [RT_PRIORITY]]

The node follows `uavcan.equipment.actuator.ArrayCommand` entries of type
POSITION for its actuators (a first-order lag of 8 Hz, 300 deg/s, worked
out in 5 ms steps whenever a command or a report is due), and broadcasts
each actuator's `uavcan.equipment.actuator.Status` at 25 Hz.
pydronecan itself sends the node's NodeStatus (1 Hz, OK, OPERATIONAL) and
answers GetNodeInfo (name "org.pydronecan.servo"). The socket receives only
ArrayCommand messages and service requests to this node (a kernel filter:
the bus carries far more than a Python node needs to parse) and a small
receive buffer (a node slower than the commands drops the excess). With
RT_PRIORITY it runs SCHED_FIFO at that priority, as a servo's firmware
would own its processor (the bench's other nodes run SCHED_FIFO). Prints
"servo: ready" once running, then one line per second with its positions.
"""

import math
import os
import socket
import struct
import sys
import time

import dronecan
from dronecan import uavcan

STATUS_PERIOD = 0.04  # 25 Hz, the profile's servo_status rate
STEP = 0.005
BANDWIDTH_HZ = 8.0
RATE_LIMIT = math.radians(300.0)

CAN_EFF_FLAG = 0x80000000
RCVBUF = 8192  # bytes: about ten frames in the kernel's accounting


def main():
    iface = sys.argv[1]
    node_id = int(sys.argv[2])
    actuators = [int(a) for a in sys.argv[3].split(",")]
    seconds = float(sys.argv[4]) if len(sys.argv) > 4 else 600.0
    if len(sys.argv) > 5:
        # before pydronecan starts its writer thread, which inherits it: a
        # thread left behind at normal priority would hold the GIL while
        # the bench's real-time processes preempt it
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(sys.argv[5])))
        except (PermissionError, OSError) as e:
            print("servo: warning: no real-time priority (%s)" % e, flush=True)

    info = uavcan.protocol.GetNodeInfo.Response()
    info.name = "org.pydronecan.servo"
    info.software_version.major = 1
    node = dronecan.make_node(iface, node_id=node_id, node_info=info, bitrate=1000000)
    node.mode = uavcan.protocol.NodeStatus().MODE_OPERATIONAL
    node.health = uavcan.protocol.NodeStatus().HEALTH_OK

    # Kernel filter: ArrayCommand (1010) messages at the gateway's command
    # priority (8; its HIL session's simulated throttle, also an
    # ArrayCommand, goes at 16, and concerns no servo), and service
    # requests addressed to this node (GetNodeInfo).
    array_command = ((8 << 24) | (1010 << 8), (0x1F << 24) | (0xFFFF << 8) | 0x80)
    requests_to_us = ((1 << 15) | (node_id << 8) | 0x80, (1 << 15) | (0x7F << 8) | 0x80)
    filters = b"".join(
        struct.pack("=II", cid | CAN_EFF_FLAG, mask | CAN_EFF_FLAG)
        for cid, mask in (array_command, requests_to_us)
    )
    sock = node.can_driver.socket
    sock.setsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, filters)
    # A small receive buffer: a node slower than the command stream (Python
    # under an emulated CPU decodes a few dozen transfers a second) drops
    # what it cannot take, as a servo's controller would, instead of
    # following ever older commands.
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)

    target = {a: 0.0 for a in actuators}
    position = {a: 0.0 for a in actuators}
    speed = {a: 0.0 for a in actuators}
    moved = [time.monotonic()]
    commands = [0]
    lag = [0.0]  # the longest a command waited for this node, this second

    def advance():
        """The shafts from the last update to now: the lag in 5 ms steps."""
        now = time.monotonic()
        n = min(int((now - moved[0]) / STEP), 400)
        if n == 0:
            return
        moved[0] += n * STEP
        for a in actuators:
            p0 = position[a]
            for _ in range(n):
                d = (target[a] - position[a]) * alpha
                position[a] += max(-RATE_LIMIT * STEP, min(RATE_LIMIT * STEP, d))
            speed[a] = (position[a] - p0) / (n * STEP)

    def on_command(event):
        ts = getattr(event.transfer, "ts_real", None)
        if ts:
            lag[0] = max(lag[0], time.time() - ts)
        advance()
        for c in event.message.commands:
            if c.actuator_id in target and c.command_type == c.COMMAND_TYPE_POSITION:
                if math.isfinite(c.command_value):
                    target[c.actuator_id] = float(c.command_value)
                    commands[0] += 1

    node.add_handler(uavcan.equipment.actuator.ArrayCommand, on_command)

    alpha = 1.0 - math.exp(-2.0 * math.pi * BANDWIDTH_HZ * STEP)

    def report():
        advance()
        for a in actuators:
            node.broadcast(
                uavcan.equipment.actuator.Status(
                    actuator_id=a,
                    position=position[a],
                    force=float("nan"),
                    speed=speed[a],
                    power_rating_pct=0,
                )
            )

    def progress():
        shown = " ".join("%d:%.2f" % (a, math.degrees(position[a])) for a in actuators)
        print(
            "servo: %s deg, %d commands, longest wait %.1f ms" % (shown, commands[0], 1e3 * lag[0]),
            flush=True,
        )
        lag[0] = 0.0

    node.periodic(STATUS_PERIOD, report)
    node.periodic(1.0, progress)
    print("servo: ready, node %d, actuators %s on %s" % (node_id, actuators, iface), flush=True)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            node.spin(min(1.0, end - time.monotonic()))
        except dronecan.transport.TransferError as e:
            print("servo: transfer error: %s" % e, flush=True)
    node.close()


if __name__ == "__main__":
    main()
