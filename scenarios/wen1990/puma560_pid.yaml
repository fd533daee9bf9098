# The full six-joint PUMA 560 (Corke & Armstrong-Helouvry parameters) under joint-side PID with
# gravity compensation, moving from the zero pose to the Robotics Toolbox's nominal pose qn along
# seed 001's eq. (4.1).  Gains: about 20 rad/s of bandwidth per joint from M_ii(qn) (kp = M w^2,
# kv = 2 M w, ki = kp: a 1 s integral time), so dt = 1 ms is plenty.  Used by
# benchmarks/bench_puma.py for the real-time factor of a full six-joint run.
name: puma560-pid
dt: 0.001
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
trajectory:
  q_final: [0.0, 0.7853981634, 3.1415926536, 0.0, 0.7853981634, 0.0]   # qn
  alpha: 2.0
targets:
  - {t: 5.0, q: [0.0, 0.7853981634, 3.1415926536, 0.0, 0.7853981634, 0.0], v: [0, 0, 0, 0, 0, 0]}
