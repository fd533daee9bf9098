# The six-joint PUMA 560 as a system (issue: systems): the Pinocchio arm (seed 001's parameters,
# rotor inertia J_m G^2 as armature), one drive FMU per joint (fmus/drive: current loop with a
# 0.5 ms lag, current limit, torque constant and gear, a 1000-count encoder on the motor), and a
# central PID controller FMU at 1 kHz reading the encoders, with gravity feed-forward; the
# controller, the drives and the arm's velocity sensor on a CAN FD drive bus, the feed-forward and
# the trajectory on an auxiliary one.
#
#   testbench run scenarios/systems/puma560_drives.yaml
#   testbench report runs/puma560_drives.mcap
#   testbench rehearse scenarios/systems/puma560_drives.yaml   # the controller and the drive unit (ecu:) as processes
#
# Gear ratios G (signed, as the Robotics Toolbox gives them) are seed 001's table's; the torque
# constants km are those reported for the PUMA 560's motors (Corke & Armstrong-Helouvry 1995, as
# recalled here: check them against the paper before relying on them); the current limits and
# encoder resolution are chosen here, not published. docs/SYSTEMS.md says more.
name: puma560-drives
description: PUMA 560, six drive FMUs and a 1 kHz PID FMU, from the zero pose to qn
dt: 0.0005         # s: the arm and the drives (their current loops)
duration: 5.0
bus: lockstep      # CAN FD: 1 Mbit/s arbitration, 5 Mbit/s data (classic CAN cannot carry this at 1 kHz)
can:
  dbc: puma560_drives.dbc      # generated: python -m testbench.can.dbcgen
  data_bitrate: 5000000
  buses: {drive: [DRIVE_COMMAND, "ENCODER_*", ARM_VELOCITY], aux: ["*"]}
  direct: ["arm.tau", "drive*.q", "gravity.q"]   # physical links: the drives on the joints, the shafts the encoders read; g(q) from the arm
  signals: {"drive1.q_enc[1]": ENCODER_1.q_enc_1, "drive2.q_enc[1]": ENCODER_2.q_enc_2, "drive3.q_enc[1]": ENCODER_3.q_enc_3,
            "drive4.q_enc[1]": ENCODER_4.q_enc_4, "drive5.q_enc[1]": ENCODER_5.q_enc_5, "drive6.q_enc[1]": ENCODER_6.q_enc_6}
  watchdog: null   # (the arm receives no frame: its torque comes from the drives, directly)
arm: arm
gravity_compensation: true   # g(q) into the controller's tau_ff

components:
  - name: arm
    model: puma560
  - name: ctrl
    fmu: pid
    ecu: controller   # testbench rehearse: its own node process
    period: 0.001  # s: 1 kHz
    params:
      kp: [1464.0, 1765.0, 375.0, 77.0, 68.0, 78.0]   # N m/rad (as scenarios/wen1990/puma560_pid.yaml)
      kv: [146.0, 176.0, 38.0, 7.7, 6.8, 7.8]          # N m s/rad
      ki: [1464.0, 1765.0, 375.0, 77.0, 68.0, 78.0]   # N m/(rad s)
  - {name: drive1, fmu: drive, ecu: drives, params: {gear: -62.6111, km: 0.189, i_max: 4.0, cpr: 1000, t_current: 0.0005}}
  - {name: drive2, fmu: drive, ecu: drives, params: {gear: 107.815, km: 0.219, i_max: 4.0, cpr: 1000, t_current: 0.0005}}
  - {name: drive3, fmu: drive, ecu: drives, params: {gear: -53.7063, km: 0.202, i_max: 4.0, cpr: 1000, t_current: 0.0005}}
  - {name: drive4, fmu: drive, ecu: drives, params: {gear: 76.0364, km: 0.075, i_max: 2.0, cpr: 1000, t_current: 0.0005}}
  - {name: drive5, fmu: drive, ecu: drives, params: {gear: 71.923, km: 0.066, i_max: 2.0, cpr: 1000, t_current: 0.0005}}
  - {name: drive6, fmu: drive, ecu: drives, params: {gear: 76.686, km: 0.066, i_max: 2.0, cpr: 1000, t_current: 0.0005}}

wiring:
  drive1.tau_cmd: "ctrl.tau[1]"
  "arm.tau[1]": drive1.tau
  drive1.q: "arm.q[1]"
  "ctrl.q[1]": drive1.q_enc
  drive1.enable: null
  drive2.tau_cmd: "ctrl.tau[2]"
  "arm.tau[2]": drive2.tau
  drive2.q: "arm.q[2]"
  "ctrl.q[2]": drive2.q_enc
  drive2.enable: null
  drive3.tau_cmd: "ctrl.tau[3]"
  "arm.tau[3]": drive3.tau
  drive3.q: "arm.q[3]"
  "ctrl.q[3]": drive3.q_enc
  drive3.enable: null
  drive4.tau_cmd: "ctrl.tau[4]"
  "arm.tau[4]": drive4.tau
  drive4.q: "arm.q[4]"
  "ctrl.q[4]": drive4.q_enc
  drive4.enable: null
  drive5.tau_cmd: "ctrl.tau[5]"
  "arm.tau[5]": drive5.tau
  drive5.q: "arm.q[5]"
  "ctrl.q[5]": drive5.q_enc
  drive5.enable: null
  drive6.tau_cmd: "ctrl.tau[6]"
  "arm.tau[6]": drive6.tau
  drive6.q: "arm.q[6]"
  "ctrl.q[6]": drive6.q_enc
  drive6.enable: null
  ctrl.v: arm.v

trajectory:
  q_final: [0.0, 0.7853981634, 3.1415926536, 0.0, 0.7853981634, 0.0]   # qn
  alpha: 2.0
targets:
  - {t: 5.0, q: [0.0, 0.7853981634, 3.1415926536, 0.0, 0.7853981634, 0.0], v: [0, 0, 0, 0, 0, 0]}

expect:            # this bench: target 1.3e-4 rad, 3.6e-4 rad/s; tracking as the plain PID's within 10 % (joint 4: the encoder)
  target_q_error: {max: 0.0002}  # rad, at qn
  target_v_error: {max: 0.0005}  # rad/s
  max_tracking_error: {max: [0.0023, 0.0098, 0.034, 0.0001, 0.0082, 0.000001]}   # rad (+25 % of this bench's; joint 4: about one encoder count)
