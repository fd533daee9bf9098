# Seed 000's robustness claim as a statement over many pushes, not one schedule (issue: campaigns).
# The seed's five 5000 N m impulses at times it does not give; impulses.yaml fixes one rule for
# them, and its results depend strongly on the times (docs/ANALYTIC_PD.md).  Here: 500 random
# schedules, one impulse of +-5000 N m at a random step in each of the five longest intervals
# between targets once the arm moves, for the analytic PD, the Hermite-spline PD and the analytic
# PD about a moving setpoint alike (grid x random: the same 500 schedules for the three).
#
#   testbench sweep scenarios/allen2011/impulses_mc.yaml -o runs/impulses_mc --junit runs/impulses_mc/junit.xml
#
# Expectations, of every run: it ends ok with exactly five impulses and no safety reaction, the
# mean position error stays below 0.02 rad and the mean velocity error below 1.5 rad/s (the worst
# of the 1,500 runs here: 0.016 rad and 1.07 rad/s, both the seed's analytic PD's).  The distributions
# (median, p90, worst) are in the README beside the seed's single figures.
base: impulses.yaml
name: allen2011-impulses-mc
description: Table I under 500 random schedules of five 5000 N m impulses, the analytic PDs against the Hermite PD

sweep:
  grid:
    controller.fmu: [analytic_pd, hermite_pd, analytic_pd_ramp]
  random:
    n: 500
    seed: 2011
    vary:   # the intervals of impulses.yaml's rule, each impulse anywhere inside its own
      impulses.0.t: {uniform: [1.252, 2.998], grid: dt}   # 1.25 - 3.0 s
      impulses.1.t: {uniform: [3.402, 4.348], grid: dt}   # 3.4 - 4.35 s
      impulses.2.t: {uniform: [4.352, 4.998], grid: dt}   # 4.35 - 5.0 s
      impulses.3.t: {uniform: [5.502, 6.758], grid: dt}   # 5.5 - 6.76 s
      impulses.4.t: {uniform: [7.262, 8.498], grid: dt}   # 7.26 - 8.5 s
      impulses.0.torque: {choice: [-5000.0, 5000.0]}
      impulses.1.torque: {choice: [-5000.0, 5000.0]}
      impulses.2.torque: {choice: [-5000.0, 5000.0]}
      impulses.3.torque: {choice: [-5000.0, 5000.0]}
      impulses.4.torque: {choice: [-5000.0, 5000.0]}

expect:            # replaces impulses.yaml's bounds, which speak of its one schedule
  mean_q_error: {max: 0.02}    # rad
  mean_v_error: {max: 1.5}     # rad/s
  events: {impulse: {min: 5, max: 5}}
