# Seed 001, Fig. 1: Kp x2, Kv and Ki nominal.
base: base.yaml
name: wen1990-fig1_kp2
controller:
  params: {kp: 2.0}

# Fig. 1: the transient error falls as Kp grows: the bounds of the four runs (+-20 % of what this
# bench computes) do not overlap, so each run also states the order.
expect:
  max_tracking_error: {min: [0.0023, 0.0028, 0.00023], max: [0.0034, 0.0042, 0.00034]}   # rad, per joint
