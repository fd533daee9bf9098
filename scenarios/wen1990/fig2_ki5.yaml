# Seed 001, Fig. 2: Kp x10 with Ki x5.
base: base.yaml
name: wen1990-fig2_ki5
controller:
  params: {kp: 10.0, ki: 0.5}

