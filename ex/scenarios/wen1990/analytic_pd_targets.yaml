# Seed 000's analytic PD on seed 001's three-link planar PUMA 560 (issue: PUMA, part 4): per joint,
# with the joint's inertia m(t) = M_ii(q) from the plant (seed 000 III-B) and gravity compensation
# g(q) as feed-forward, interpolating target states of seed 001's trajectory (eq. 4.1 at the
# times below).  `testbench compare scenarios/wen1990/analytic_pd_targets.yaml
# scenarios/wen1990/pid_targets.yaml --controllers analytic_pd pid` is not the comparison: the PID
# needs its own gains and trajectory; run both files and compare their target tables.
name: wen1990-analytic-pd-targets
# dt = 2 ms, the bench DBC's cycle of the sensor and command frames: at 1 ms the three joints'
# frames (inertia every step, the rest every other step) need 102 % of the 1 Mbit/s bus, and the
# controller would see a new state only every other step anyway.  Without a bus, at 1 ms, the mean
# position error is 2.4e-4 rad; at this 2 ms step it is 7.0e-4 rad, with the bus or without.
dt: 0.002          # s: the analytic PD's stiffness stays below lambda_max = 150 1/s (lambda h <= 0.3)
duration: 4.0
plant:
  model: puma560_planar3
  q0: [0.0, 0.0, 0.0]
controller:
  fmu: analytic_pd
gravity_compensation: true
targets:
  - {t: 0.25, q: [0.095170, 0.047585, 0.023792], v: [0.737815, 0.368908, 0.184454]}
  - {t: 0.5, q: [0.347460, 0.173730, 0.086865], v: [1.223340, 0.611670, 0.305835]}
  - {t: 0.75, q: [0.675785, 0.337893, 0.168946], v: [1.342522, 0.671261, 0.335631]}
  - {t: 1.0, q: [0.992935, 0.496467, 0.248234], v: [1.155730, 0.577865, 0.288933]}
  - {t: 1.5, q: [1.405239, 0.702619, 0.351310], v: [0.496683, 0.248342, 0.124171]}
  - {t: 2.0, q: [1.542030, 0.771015, 0.385507], v: [0.115081, 0.057540, 0.028770]}
  - {t: 3.0, q: [1.570606, 0.785303, 0.392652], v: [0.001163, 0.000582, 0.000291]}
  - {t: 4.0, q: [1.570800, 0.785400, 0.392700], v: [0.000001, 0.000001, 0.000000]}

expect:
  mean_q_error: {max: 0.001}    # rad (this bench: 7.1e-4)
  mean_v_error: {max: 0.06}     # rad/s (0.047: 1074 plans are unreachable in velocity, the inertia varies)
