# Seed 001, Fig. 2: Kp x10 with Ki x10.
base: base.yaml
name: wen1990-fig2_ki10
controller:
  params: {kp: 10.0, ki: 1.0}

# Fig. 2: large Ki converges faster (see fig2_ki1.yaml): joint 1 settles into 0.1 mrad in 6-7.5 s.
expect:
  settling_time: {min: [6.0, null, null], max: [7.5, null, null]}   # s
  final_tracking_error: {min: [0.000058, 0.00018, 0.000019], max: [0.000086, 0.00027, 0.000029]}   # rad
