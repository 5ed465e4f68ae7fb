"""Drives a UR controller (here: cellflow's robot/ur-sim) with SDU's ur_rtde Python client.

Usage: python drive_sim.py HOST
Exits 0 and prints "ur_rtde client: all checks passed" when RTDEReceiveInterface and
RTDEControlInterface (moveJ, moveL, servoL, servoStop, stopScript) behave as on a real controller.
The ports are UR's fixed ones (30004 RTDE, 29999 dashboard, 30003 script): ur_rtde's Python
constructors do not take others for all three.
"""

import sys
import time

import rtde_control
import rtde_receive


def check(condition, what):
    if not condition:
        print(f"ur_rtde client: FAILED: {what}", flush=True)
        sys.exit(1)
    print(f"ur_rtde client: ok: {what}", flush=True)


def main():
    host = sys.argv[1] if len(sys.argv) > 1 else "127.0.0.1"
    receive = rtde_receive.RTDEReceiveInterface(host)
    check(receive.isConnected(), "RTDEReceiveInterface connected with the default variable set")
    start_pose = receive.getActualTCPPose()
    check(len(start_pose) == 6, f"actual TCP pose {start_pose}")
    check(receive.getRuntimeState() == 1, "runtime state STOPPED before the control script")

    control = rtde_control.RTDEControlInterface(host)
    check(control.isConnected(), "RTDEControlInterface connected and uploaded its script")
    check(control.isProgramRunning(), "control script running")

    start_q = receive.getActualQ()
    q_target = list(start_q)
    q_target[0] += 0.1
    q_target[5] -= 0.2
    check(control.moveJ(q_target, 1.05, 1.4), "moveJ returned success")
    q = receive.getActualQ()
    err = max(abs(a - b) for a, b in zip(q, q_target))
    check(err < 1e-3, f"moveJ reached the target joints (error {err:.2e} rad)")
    check(control.moveJ(start_q, 1.05, 1.4), "moveJ back to the start joints")

    target = list(start_pose)
    target[2] += 0.05
    check(control.moveL(target, 0.25, 1.2), "moveL returned success")
    pose = receive.getActualTCPPose()
    err = max(abs(a - b) for a, b in zip(pose[:3], target[:3]))
    check(err < 1e-3, f"moveL reached the target (position error {err:.2e} m)")

    # servoL: 1 s of setpoints at 500 Hz, moving 2 cm along x.
    dt = 0.002
    servo_target = list(pose)
    for i in range(500):
        t0 = control.initPeriod()
        servo_target[0] = pose[0] + 0.02 * (i + 1) / 500.0
        control.servoL(servo_target, 0.5, 0.5, dt, 0.1, 300)
        control.waitPeriod(t0)
    time.sleep(0.05)
    check(control.servoStop(), "servoStop returned success")
    after = receive.getActualTCPPose()
    err = abs(after[0] - servo_target[0])
    check(err < 2e-3, f"servoL followed the setpoints (x error {err:.2e} m)")

    control.stopScript()
    time.sleep(0.1)
    check(not control.isProgramRunning(), "stopScript ended the control script")
    control.disconnect()

    # The upper register range (24-47), as a client beside a fieldbus would use it.
    flags = rtde_control.RTDEControlInterface.FLAG_UPLOAD_SCRIPT | rtde_control.RTDEControlInterface.FLAG_UPPER_RANGE_REGISTERS
    upper = rtde_control.RTDEControlInterface(host, 500.0, flags)
    check(upper.isProgramRunning(), "control script running with the upper register range")
    check(upper.moveL(start_pose, 0.25, 1.2), "moveL back to the start pose (registers 24-47)")
    pose = receive.getActualTCPPose()
    err = max(abs(a - b) for a, b in zip(pose[:3], start_pose[:3]))
    check(err < 1e-3, f"back at the start pose (position error {err:.2e} m)")
    upper.stopScript()
    upper.disconnect()
    receive.disconnect()
    print("ur_rtde client: all checks passed", flush=True)


if __name__ == "__main__":
    main()
