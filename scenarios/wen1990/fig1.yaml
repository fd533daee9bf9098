# Seed 001, Fig. 1: the effect of the proportional gain on joint 1's tracking.  Kp from the nominal
# value to x2, x5 and x10 (motor side), Kv and Ki nominal: one sweep, four runs.
#
#   testbench sweep scenarios/wen1990/fig1.yaml -o runs/fig1 && testbench report runs/fig1 -o runs/figures/fig1
#
# The transient error falls as Kp grows: each run states the range of its own largest tracking
# error (+-20 % of what this bench computes), and the four ranges do not overlap, so the sweep
# states the order.  (testbench run fig1.yaml runs the nominal gains of base.yaml alone.)
base: base.yaml
name: wen1990-fig1

sweep:
  zip:
    controller.params.kp: [1.0, 2.0, 5.0, 10.0]
    expect.max_tracking_error:     # rad, per joint
      - {min: [0.0035, 0.0043, 0.0004], max: [0.0053, 0.0065, 0.00061]}
      - {min: [0.0023, 0.0028, 0.00023], max: [0.0034, 0.0042, 0.00034]}
      - {min: [0.0011, 0.0013, 0.00011], max: [0.0016, 0.002, 0.00016]}
      - {min: [0.00056, 0.00071, 5.6e-05], max: [0.00084, 0.0011, 8.4e-05]}
