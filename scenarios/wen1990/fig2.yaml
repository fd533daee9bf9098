# Seed 001, Fig. 2: the effect of the integral gain.  Kp x10 (motor side), Ki from 0 (PD) to the
# nominal value, x5 and x10: one sweep, four runs.
#
#   testbench sweep scenarios/wen1990/fig2.yaml -o runs/fig2 && testbench report runs/fig2 -o runs/figures/fig2
#
# - PD leaves the steady error of the gravity load over the joint-side Kp (Wen & Bayard [6]):
#   e = q - q_d = -g(theta_f) / (Kp G^2), with g(theta_f) = (-14.062, -14.062, -2.719) N m on this
#   plant and Kp = 10: (1.2097e-4, 4.8753e-4, 5.2562e-5) rad.  The PD run must end within 2 % of
#   it and never settle into the 0.1 mrad band on joints 1 and 2.
# - Large Ki converges faster in the set-point region: joint 1's settling time into 0.1 mrad,
#   Ki x1 not within the 10 s run, Ki x5 8-9.7 s, Ki x10 6-7.5 s; the final errors fall with Ki.
base: base.yaml
name: wen1990-fig2
controller:
  params: {kp: 10.0}

sweep:
  zip:
    controller.params.ki: [0.0, 0.1, 0.5, 1.0]
    expect.final_tracking_error:   # rad, signed, per joint
      - {min: [1.185e-4, 4.778e-4, 5.151e-5], max: [1.234e-4, 4.973e-4, 5.361e-5]}
      - {min: [0.0001, 0.00041, 0.000044], max: [0.00013, 0.00050, 0.000054]}
      - {min: [0.000077, 0.00027, 0.000028], max: [0.000099, 0.00040, 0.000042]}
      - {min: [0.000058, 0.00018, 0.000019], max: [0.000086, 0.00027, 0.000029]}
    expect.settling_time:          # s, per joint (10 s: never, in the 10 s run)
      - {min: [10.0, 10.0, null]}
      - {min: [10.0, null, null]}
      - {min: [8.0, null, null], max: [9.7, null, null]}
      - {min: [6.0, null, null], max: [7.5, null, null]}
