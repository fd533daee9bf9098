# Seed 001, nominal Kp with a large Ki: the unstable oscillation of section 4.
# The seed reports it at Ki x50; with its own Tables 1-2 the linearized loop at theta_f stays stable
# up to Ki = 618 (x6,200, docs/WEN1990.md), so this run uses Ki = 1500 (x15,000): the oscillation
# grows (about x2 every 0.45 s), the monitor logs an instability event and stops the run (exit 1).
base: base.yaml
name: wen1990-unstable
controller:
  params: {kp: 1.0, ki: 1500.0}

# The seed's unstable set: the oscillation monitor must detect it and stop the run (1 event),
# which is this scenario's pass.
expect:
  status: failed
  events: {instability: {min: 1, max: 1}}
