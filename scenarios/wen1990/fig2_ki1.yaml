# Seed 001, Fig. 2: Kp x10 with Ki x1.
base: base.yaml
name: wen1990-fig2_ki1
controller:
  params: {kp: 10.0, ki: 0.1}

# Fig. 2: large Ki converges faster in the set-point region.  Joint 1's settling time into the
# 0.1 mrad band: Ki x1 not within the 10 s run, Ki x5 8-9.7 s, Ki x10 6-7.5 s.
expect:
  settling_time: {min: [10.0, null, null]}   # s
  final_tracking_error: {min: [0.0001, 0.00041, 0.000044], max: [0.00013, 0.00050, 0.000054]}   # rad
