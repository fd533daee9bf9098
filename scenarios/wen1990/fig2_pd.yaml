# Seed 001, the PD case beside Fig. 2 (Kp x10, Ki = 0): a steady error of the gravity load over Kp.
base: base.yaml
name: wen1990-fig2_pd
controller:
  params: {kp: 10.0, ki: 0.0}

# PD leaves the steady error of the gravity load over the joint-side Kp (Wen & Bayard [6]):
# e = q - q_d = -g(theta_f) / (Kp G^2), with g(theta_f) = (-14.062, -14.062, -2.719) N m on this
# plant and Kp = 10: (1.2097e-4, 4.8753e-4, 5.2562e-5) rad.  The run must end within 2 % of it
# and never settle into the 0.1 mrad band on joints 1 and 2.
expect:
  final_tracking_error: {min: [1.185e-4, 4.778e-4, 5.151e-5], max: [1.234e-4, 4.973e-4, 5.361e-5]}   # rad
  settling_time: {min: [10.0, 10.0, null]}   # s: never, in the 10 s run
