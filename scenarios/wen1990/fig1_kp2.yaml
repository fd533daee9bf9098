# Seed 001, Fig. 1: Kp x2, Kv and Ki nominal.
base: base.yaml
name: wen1990-fig1_kp2
controller:
  params: {kp: 2.0}

