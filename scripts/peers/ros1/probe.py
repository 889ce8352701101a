#!/usr/bin/python3
"""A rospy client of the bridge's ROS 1 Sawyer emulator (drivers/tests/ros1_interop.rs):
subscribes /robot/joint_states and /robot/state, enables the robot the SDK's way (repeat
/robot/set_super_enable until /robot/state says enabled), commands right_j0 at +0.2 rad/s for
1 s in VELOCITY_MODE at 100 Hz, then stops commanding (the robot holds after its timeout).
Prints one JSON line and exits. Usage: probe.py SECONDS_BEFORE_EXIT
"""
import json
import sys
import threading

import rospy
from intera_core_msgs.msg import JointCommand, RobotAssemblyState
from sensor_msgs.msg import JointState
from std_msgs.msg import Bool

ARM = ["right_j%d" % i for i in range(7)]
rospy.init_node("probe")
lock = threading.Lock()
log = {"joint_states": 0, "names": None, "enabled_seen": False, "j0": None}


def on_js(m):
    with lock:
        log["joint_states"] += 1
        log["names"] = list(m.name)
        log["j0"] = m.position[m.name.index("right_j0")]


def on_state(m):
    with lock:
        if m.enabled:
            log["enabled_seen"] = True


rospy.Subscriber("/robot/joint_states", JointState, on_js, queue_size=1)
rospy.Subscriber("/robot/state", RobotAssemblyState, on_state)
enable = rospy.Publisher("/robot/set_super_enable", Bool, queue_size=10)
cmd = rospy.Publisher("/robot/limb/right/joint_command", JointCommand, queue_size=1, tcp_nodelay=True)
r = rospy.Rate(100)
t0 = rospy.get_time()
while not log["enabled_seen"] and rospy.get_time() - t0 < 5.0:
    enable.publish(Bool(True))
    r.sleep()
while cmd.get_num_connections() == 0 and rospy.get_time() - t0 < 5.0:
    r.sleep()
rospy.sleep(0.2)
with lock:
    log["j0_start"] = log["j0"]
t1 = rospy.get_time()
while rospy.get_time() - t1 < 1.0:
    c = JointCommand(mode=JointCommand.VELOCITY_MODE, names=ARM, velocity=[0.2, 0, 0, 0, 0, 0, 0])
    c.header.stamp = rospy.Time.now()
    cmd.publish(c)
    r.sleep()
rospy.sleep(0.6)
with lock:
    log["j0_end"] = log["j0"]
rospy.sleep(max(0.0, float(sys.argv[1]) - (rospy.get_time() - t0)))
with lock:
    print(json.dumps(log), flush=True)
