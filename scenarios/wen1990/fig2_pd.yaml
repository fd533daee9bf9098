# Seed 001, the PD case beside Fig. 2 (Kp x10, Ki = 0): a steady error of the gravity load over Kp.
base: base.yaml
name: wen1990-fig2_pd
controller:
  params: {kp: 10.0, ki: 0.0}

