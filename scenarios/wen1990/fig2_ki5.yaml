# Seed 001, Fig. 2: Kp x10 with Ki x5.
base: base.yaml
name: wen1990-fig2_ki5
controller:
  params: {kp: 10.0, ki: 0.5}

# Fig. 2: large Ki converges faster (see fig2_ki1.yaml): joint 1 settles into 0.1 mrad in 8-9.7 s.
expect:
  settling_time: {min: [8.0, null, null], max: [9.7, null, null]}   # s
  final_tracking_error: {min: [0.000077, 0.00027, 0.000028], max: [0.000099, 0.00040, 0.000042]}   # rad
