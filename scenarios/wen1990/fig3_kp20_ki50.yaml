# Seed 001, Fig. 3: Kp x20 with Ki x50, 'very good'.
base: base.yaml
name: wen1990-fig3_kp20_ki50
controller:
  params: {kp: 20.0, ki: 5.0}

