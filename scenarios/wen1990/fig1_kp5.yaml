# Seed 001, Fig. 1: Kp x5, Kv and Ki nominal.
base: base.yaml
name: wen1990-fig1_kp5
controller:
  params: {kp: 5.0}

# Fig. 1: the transient error falls as Kp grows: the bounds of the four runs (+-20 % of what this
# bench computes) do not overlap, so each run also states the order.
expect:
  max_tracking_error: {min: [0.0011, 0.0013, 0.00011], max: [0.0016, 0.002, 0.00016]}   # rad, per joint
