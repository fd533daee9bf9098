# Seed 000's Table I as a system: the 1-DOF arm integrated at 0.5 ms, the analytic PD sampled at
# 2 ms (its torque held between samples), each its own node on the bus (docs/SYSTEMS.md).
#
#   testbench run scenarios/systems/table1_multirate.yaml
#   testbench run scenarios/systems/table1_multirate.yaml --set components.1.period=0.004
name: systems-table1-multirate
description: Table I of seed 000, the plant at 2 kHz and the analytic PD at 500 Hz
dt: 0.0005         # s: the master step, the plant's
duration: 8.5      # s

components:
  - name: arm
    model: arm1dof # uniform rod, I = m L^2 / 3 = 3.333 kg m^2
    params: {mass: 10.0, length: 1.0, gravity: 0.0}
  - name: ctrl
    fmu: analytic_pd
    period: 0.002  # s: the controller's sample time; a multiple of dt

wiring: {arm.tau: ctrl.tau, ctrl.q: arm.q, ctrl.v: arm.v}

targets:           # t [s], q [rad], v [rad/s]  (Table I)
  - {t: 0.5,  q: [0.0],   v: [0.0]}
  - {t: 1.25, q: [1.37],  v: [0.35]}
  - {t: 3.0,  q: [-1.18], v: [-0.48]}
  - {t: 3.4,  q: [-1.04], v: [1.48]}
  - {t: 4.35, q: [1.31],  v: [0.15]}
  - {t: 5.0,  q: [0.46],  v: [-2.86]}
  - {t: 5.2,  q: [-0.37], v: [-0.63]}
  - {t: 5.5,  q: [0.82],  v: [0.44]}
  - {t: 6.76, q: [-1.37], v: [-0.07]}
  - {t: 7.26, q: [-0.34], v: [5.39]}
  - {t: 8.5,  q: [-0.7],  v: [-1.91]}

expect:
  mean_q_error: {max: 0.01}   # rad
  mean_v_error: {max: 0.05}   # rad/s
