# Seed 001, Fig. 1: nominal gains (Kp x1).
base: base.yaml
name: wen1990-fig1_kp1
controller:
  params: {kp: 1.0}

# Fig. 1: the transient error falls as Kp grows: the bounds of the four runs (+-20 % of what this
# bench computes) do not overlap, so each run also states the order.
expect:
  max_tracking_error: {min: [0.0035, 0.0043, 0.0004], max: [0.0053, 0.0065, 0.00061]}   # rad, per joint
