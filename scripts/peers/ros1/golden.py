#!/usr/bin/python3
"""Golden bytes of the bridge's ROS 1 messages as Debian's genpy serialises them.

Prints `md5 TYPE SUM` for every type and `case NAME HEX` for fixed example messages; the same
messages are built in protocol/tests/ros1_golden.rs. Output checked in as
protocol/tests/data/ros1_golden.txt; drivers/tests/ros1_interop.rs regenerates and compares.
Needs PYTHONPATH with the classes made by genmsgs.sh.
"""
import io

import genpy
from intera_core_msgs.msg import JointCommand, JointLimits, RobotAssemblyState
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Empty, Float64, Header, UInt16

ARM = ["right_j%d" % i for i in range(7)]


def ser(m):
    b = io.BytesIO()
    m.serialize(b)
    return b.getvalue().hex()


types = [Header, JointState, JointCommand, RobotAssemblyState, JointLimits, Float64, Bool, Empty, UInt16]
for t in types:
    print("md5", t._type, t._md5sum)

cases = []
cases.append(("header", Header(seq=7, stamp=genpy.Time(1700000000, 123456789), frame_id="base")))
cases.append((
    "joint_state",
    JointState(
        header=Header(seq=42, stamp=genpy.Time(5, 6), frame_id=""),
        name=ARM + ["head_pan"],
        position=[0.125 * i - 0.5 for i in range(8)],
        velocity=[-0.25 * i for i in range(8)],
        effort=[1.5 * i for i in range(8)],
    ),
))
cases.append((
    "joint_command_velocity",
    JointCommand(
        header=Header(seq=0, stamp=genpy.Time(1766300000, 500000000), frame_id=""),
        mode=JointCommand.VELOCITY_MODE,
        names=ARM,
        velocity=[0.01, -0.02, 0.03, -0.04, 0.05, -0.06, 0.07],
    ),
))
cases.append((
    "joint_command_position",
    JointCommand(mode=JointCommand.POSITION_MODE, names=ARM[:2], position=[1.0, -1.0]),
))
cases.append((
    "robot_state",
    RobotAssemblyState(homed=True, ready=True, enabled=False, stopped=True, error=False,
                       lowVoltage=True, estop_button=RobotAssemblyState.ESTOP_BUTTON_RELEASED,
                       estop_source=RobotAssemblyState.ESTOP_SOURCE_USER),
))
cases.append((
    "joint_limits",
    JointLimits(joint_names=ARM[:2], position_lower=[-3.0, -3.8], position_upper=[3.0, 2.2],
                velocity=[1.74, 1.328], accel=[10.0, 8.0], effort=[80.0, 80.0]),
))
cases.append(("float64", Float64(data=0.2)))
cases.append(("bool", Bool(data=True)))
cases.append(("empty", Empty()))
cases.append(("uint16", UInt16(data=500)))
for name, m in cases:
    print("case", name, ser(m))
