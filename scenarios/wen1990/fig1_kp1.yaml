# Seed 001, Fig. 1: nominal gains (Kp x1).
base: base.yaml
name: wen1990-fig1_kp1
controller:
  params: {kp: 1.0}

