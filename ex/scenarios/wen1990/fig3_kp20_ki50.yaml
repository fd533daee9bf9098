# Seed 001, Fig. 3: Kp x20 with Ki x50, 'very good'.
base: base.yaml
name: wen1990-fig3_kp20_ki50
controller:
  params: {kp: 20.0, ki: 5.0}

# Fig. 3: with both gains large the response is very good: half Fig. 1's best transient error, and
# joint 1 settles into 0.1 mrad in 2.2 s (Ki x10 alone: 6.8 s).
expect:
  max_tracking_error: {max: [0.00042, 0.00054, 0.000042]}   # rad
  final_tracking_error: {min: [-0.00002, -0.00005, -0.000005], max: [0.00002, 0.00005, 0.000005]}   # rad
  settling_time: {max: [2.6, 6.8, 0.1]}   # s
