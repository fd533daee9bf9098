# Seed 000 (Allen, Neff & Faloutsos, "Analytic PD control"), section VI and Table I:
# the 1-DOF 10 kg arm interpolating eleven target states, integrated at dt = 0.002 s, perturbed by
# five impulses of 5000 N m, each acting for one 0.002 s step.
#
# The seed does not give the impulse times; it reports that under them the target at 4.35 s lost
# its velocity (section VII).  Rule used here: one impulse at the midpoint (rounded up to the step
# grid) of each of the five longest intervals between targets once the arm is moving, i.e. after
# the target at 1.25 s: 1.25-3.0, 5.5-6.76, 7.26-8.5, 3.4-4.35, 4.35-5.0.  None falls on a target
# time.  (With an impulse in the first interval, 0.876 s, no critically damped trajectory can
# reach the 1.25 s target's velocity better than 0.265 rad/s: see docs/ANALYTIC_PD.md.)
#
#   testbench run scenarios/allen2011/impulses.yaml                              # analytic PD
#   testbench run scenarios/allen2011/impulses.yaml --set controller.fmu=hermite_pd
#   testbench compare scenarios/allen2011/table1.yaml scenarios/allen2011/impulses.yaml
name: allen2011-impulses
description: Table I of seed 000 with five 5000 N m impulses
dt: 0.002          # s
duration: 8.5      # s: the last target's time

plant:
  model: arm1dof   # uniform rod, I = m L^2 / 3 = 3.333 kg m^2
  params: {mass: 10.0, length: 1.0, gravity: 0.0}
  q0: [0.0]        # rad
  v0: [0.0]        # rad/s

controller:
  fmu: analytic_pd # built-in (fmus/analytic_pd); its defaults are documented in docs/ANALYTIC_PD.md
  fmi: 3

targets:           # t [s], q [rad], v [rad/s]  (Table I)
  - {t: 0.5,  q: [0.0],   v: [0.0]}
  - {t: 1.25, q: [1.37],  v: [0.35]}
  - {t: 3.0,  q: [-1.18], v: [-0.48]}
  - {t: 3.4,  q: [-1.04], v: [1.48]}
  - {t: 4.35, q: [1.31],  v: [0.15]}
  - {t: 5.0,  q: [0.46],  v: [-2.86]}
  - {t: 5.2,  q: [-0.37], v: [-0.63]}
  - {t: 5.5,  q: [0.82],  v: [0.44]}
  - {t: 6.76, q: [-1.37], v: [-0.07]}
  - {t: 7.26, q: [-0.34], v: [5.39]}
  - {t: 8.5,  q: [-0.7],  v: [-1.91]}

impulses:          # t [s] (start of the step it acts in), joint, torque [N m]
  - {t: 2.126, joint: 1, torque: 5000.0}
  - {t: 3.876, joint: 1, torque: 5000.0}
  - {t: 4.676, joint: 1, torque: 5000.0}
  - {t: 6.13,  joint: 1, torque: 5000.0}
  - {t: 7.88,  joint: 1, torque: 5000.0}

expect:            # the seed: 0.0029 rad, 0.0335 rad/s; the aim of this bench as for Table I
  mean_q_error: {max: 0.0015}   # rad
  mean_v_error: {max: 0.010}    # rad/s
  events: {impulse: {min: 5, max: 5}}
