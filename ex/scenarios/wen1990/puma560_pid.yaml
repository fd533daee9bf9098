# The full six-joint PUMA 560 (Corke & Armstrong-Helouvry parameters) under joint-side PID with
# gravity compensation, moving from the zero pose to the Robotics Toolbox's nominal pose qn along
# seed 001's eq. (4.1).  Gains: about 20 rad/s of bandwidth per joint from M_ii(qn) (kp = M w^2,
# kv = 2 M w, ki = kp: a 1 s integral time), so dt = 1 ms is plenty.  Used by
# benchmarks/bench_puma.py for the real-time factor of a full six-joint run.
#
# The bus: six joints' frames need 203 % of one 1 Mbit/s bus at 1 ms (26 frames of 135 bits
# worst-case every ms or two).  At the bench DBC's 2 ms cycle, on two buses as a real arm would
# wire them: the drive bus (commands and sensors, 12 frames every 2 ms, 81 %) and the auxiliary
# bus (targets, gravity feed-forward, 88 %).  20 rad/s of bandwidth needs no faster step.
name: puma560-pid
dt: 0.002
duration: 5.0
plant:
  model: puma560
  q0: [0, 0, 0, 0, 0, 0]
controller:
  fmu: pid
  params:
    kp: [1464.0, 1765.0, 375.0, 77.0, 68.0, 78.0]   # N m/rad
    kv: [146.0, 176.0, 38.0, 7.7, 6.8, 7.8]          # N m s/rad
    ki: [1464.0, 1765.0, 375.0, 77.0, 68.0, 78.0]   # N m/(rad s)
gravity_compensation: true
can:
  buses: {drive: ["COMMAND_*", "SENSOR_*"], aux: ["*"]}
trajectory:
  q_final: [0.0, 0.7853981634, 3.1415926536, 0.0, 0.7853981634, 0.0]   # qn
  alpha: 2.0
targets:
  - {t: 5.0, q: [0.0, 0.7853981634, 3.1415926536, 0.0, 0.7853981634, 0.0], v: [0, 0, 0, 0, 0, 0]}

expect:
  target_q_error: {max: 0.0002}  # rad, at qn (this bench: 1.0e-4)
  target_v_error: {max: 0.0002}  # rad/s (1.1e-4)
  max_tracking_error: {max: [0.0023, 0.0083, 0.029, 0.00001, 0.0071, 0.00001]}   # rad (+25 % of this bench's)
