#!/usr/bin/python3
"""A rospy stand-in for an Intera 5.3 robot, written for the interop tests from the SDK's
semantics (spec intera_ros1.md section 3): parameters (joint names, version), /robot/joint_states
at 100 Hz (head_pan first, then the arm), /robot/state at 20 Hz and on change; enable only
when not stopped (by repetition from the client); stop; reset only when stopped and the button
is not pressed; velocity commands must arrive faster than the latched timeout, else the robot
holds. /test/estop (UInt16: 1 press, 3 release) drives the button. On SIGINT it prints one JSON
line: every velocity command received (float64 little-endian hex), the holds observed, the
timeout and rate received.

Usage: intera_standin.py [--version 5.3.0]
"""
import json
import struct
import sys
import threading

import rospy
from intera_core_msgs.msg import JointCommand, RobotAssemblyState
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool, Empty, Float64, UInt16

ARM = ["right_j%d" % i for i in range(7)]
version = sys.argv[sys.argv.index("--version") + 1] if "--version" in sys.argv else "5.3.0"

rospy.init_node("intera_standin", disable_signals=False)
rospy.set_param("/robot_config/right_config/joint_names", ARM)
rospy.set_param("/robot_config/assembly_names", ["right"])
rospy.set_param("/manifest/robot_software/version/HLR_VERSION_STRING", version)

lock = threading.Lock()
st = RobotAssemblyState(homed=True, ready=True, enabled=False, stopped=False, error=False,
                        lowVoltage=False, estop_button=0, estop_source=0)
log = {"commands": [], "command_stamps_ok": True, "holds": 0, "timeout": None, "rate": None,
       "enables": 0, "resets": 0, "stops": 0, "names_ok": True}
mode = {"velocity": False, "last": None, "timeout": 0.2}
state_pub = rospy.Publisher("/robot/state", RobotAssemblyState, queue_size=1, latch=True)


def publish_state():
    state_pub.publish(st)


def on_enable(m):
    with lock:
        log["enables"] += 1
        if m.data and not st.stopped:
            st.enabled = True
        elif not m.data:
            st.enabled = False
    publish_state()


def on_reset(_m):
    with lock:
        log["resets"] += 1
        if st.stopped and st.estop_button != 1:
            st.stopped = False
            st.error = False
            st.enabled = False
            st.estop_button = 0
            st.estop_source = 0
    publish_state()


def on_stop(_m):
    with lock:
        log["stops"] += 1
        st.stopped = True
        st.enabled = False
        st.estop_button = 2
        st.estop_source = 2
        mode["velocity"] = False
    publish_state()


def on_estop(m):
    with lock:
        if m.data == 1:
            st.stopped = True
            st.enabled = False
            st.estop_button = 1
            st.estop_source = 1
            mode["velocity"] = False
        elif m.data == 3 and st.estop_button == 1:
            st.estop_button = 3
    publish_state()


def on_command(m):
    now = rospy.get_time()
    with lock:
        if m.names != ARM:
            log["names_ok"] = False
        if abs(m.header.stamp.to_sec() - now) > 1.0:
            log["command_stamps_ok"] = False
        if m.mode == JointCommand.VELOCITY_MODE and st.enabled and not st.stopped:
            log["commands"].append(struct.pack("<7d", *m.velocity).hex())
            mode["velocity"] = True
            mode["last"] = now


def on_timeout(m):
    with lock:
        log["timeout"] = m.data
        mode["timeout"] = m.data


def on_rate(m):
    with lock:
        log["rate"] = m.data


rospy.Subscriber("/robot/set_super_enable", Bool, on_enable, queue_size=10)
rospy.Subscriber("/robot/set_super_reset", Empty, on_reset, queue_size=10)
rospy.Subscriber("/robot/set_super_stop", Empty, on_stop, queue_size=10)
rospy.Subscriber("/robot/limb/right/joint_command", JointCommand, on_command, queue_size=100,
                 tcp_nodelay=True)
rospy.Subscriber("/robot/limb/right/joint_command_timeout", Float64, on_timeout)
rospy.Subscriber("/robot/joint_state_publish_rate", UInt16, on_rate)
rospy.Subscriber("/test/estop", UInt16, on_estop, queue_size=10)

joints = rospy.Publisher("/robot/joint_states", JointState, queue_size=1, tcp_nodelay=True)


def summary():
    with lock:
        print(json.dumps(log), flush=True)


rospy.on_shutdown(summary)
publish_state()
rate = rospy.Rate(100)
tick = 0
seq = 0
while not rospy.is_shutdown():
    seq += 1
    now = rospy.get_time()
    with lock:
        if mode["velocity"] and mode["last"] is not None and now - mode["last"] > mode["timeout"]:
            mode["velocity"] = False
            log["holds"] += 1
    js = JointState(name=["head_pan"] + ARM,
                    position=[9.0] + [0.1 * j + 1e-6 * seq for j in range(7)],
                    velocity=[0.0] + [0.01 * j for j in range(7)],
                    effort=[0.0] * 8)
    js.header.seq = seq
    js.header.stamp = rospy.Time.now()
    joints.publish(js)
    tick += 1
    if tick % 5 == 0:
        publish_state()
    try:
        rate.sleep()
    except rospy.ROSInterruptException:
        break
