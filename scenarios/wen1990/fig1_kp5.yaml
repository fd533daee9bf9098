# Seed 001, Fig. 1: Kp x5, Kv and Ki nominal.
base: base.yaml
name: wen1990-fig1_kp5
controller:
  params: {kp: 5.0}

