# Seed 001, Fig. 2: Kp x10 with Ki x10.
base: base.yaml
name: wen1990-fig2_ki10
controller:
  params: {kp: 10.0, ki: 1.0}

