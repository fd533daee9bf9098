# Seed 001, Fig. 1: Kp x10, Kv and Ki nominal.
base: base.yaml
name: wen1990-fig1_kp10
controller:
  params: {kp: 10.0}

# Fig. 1: the transient error falls as Kp grows: the bounds of the four runs (+-20 % of what this
# bench computes) do not overlap, so each run also states the order.
expect:
  max_tracking_error: {min: [0.00056, 0.00071, 5.6e-05], max: [0.00084, 0.0011, 8.4e-05]}   # rad, per joint
