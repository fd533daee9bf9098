# Seed 000's Table I with the analytic PD as a virtual ECU (docs/LS-BUS.md): the controller's ECU
# variant, an FMI 3 FMU with event mode whose CanChannel terminal speaks FMI-LS-BUS CAN, the bench
# DBC's codec inside it.  It reads SENSOR_1, TARGET_1, TARGET_TIME and INERTIA_1 off the bus
# itself and sends COMMAND_1 with its end-to-end counter and checksum; the bench is its bus
# simulation (arbitration, bit budget, link faults) and the arm a python-can node of the same bus.
# The run is table1_multirate.yaml's to the golden tolerance (tests/test_ecubuild.py).
#
#   testbench run scenarios/systems/ls_bus_ecus.yaml
#   testbench run scenarios/systems/ls_bus_ecus.yaml --set can.corrupt=0.01   # the ECU rejects what fails its checksum
name: systems-ls-bus-ecus
description: Table I of seed 000, the analytic PD as an FMI-LS-BUS ECU on the bench's CAN bus
dt: 0.0005         # s: the master step, the plant's
duration: 8.5      # s

components:
  - name: arm
    model: arm1dof # uniform rod, I = m L^2 / 3 = 3.333 kg m^2
    params: {mass: 10.0, length: 1.0, gravity: 0.0}
  - name: ctrl
    fmu: analytic_pd         # built as its ECU variant: can: puts a controller built from source on the bus
    can: {CanChannel: can0}  # its terminal on the bench's bus can0
    period: 0.002            # s: the controller's sample time, the DBC's cycle of COMMAND_1

wiring: {arm.tau: ctrl.tau}  # (COMMAND_1 from the ECU; the controller's inputs come off the bus)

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

expect:            # this bench: 1.5e-4 rad, 4.5e-4 rad/s (table1_multirate.yaml's, to the last digit)
  mean_q_error: {max: 0.001}   # rad
  mean_v_error: {max: 0.002}   # rad/s
