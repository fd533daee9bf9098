# Seed 001, Fig. 1: Kp x10, Kv and Ki nominal.
base: base.yaml
name: wen1990-fig1_kp10
controller:
  params: {kp: 10.0}

