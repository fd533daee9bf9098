# Compliance against velocity under random pushes: the analytic PD about a moving setpoint at
# several stiffnesses (its lambda_c: k = m lambda_c^2), beside the seed's analytic PD and the
# Hermite-spline PD, over the 500 push schedules of impulses_mc.yaml (the same draws).
#
#   testbench sweep scenarios/allen2011/impulses_tradeoff.yaml -o runs/tradeoff
#   testbench report runs/tradeoff -o runs/tradeoff/figures   # sweep_tradeoff.png among them
#
# The trade-off figure plots each controller's mean stiffness (its logged k output) against the
# median of its runs' mean velocity error (docs/ANALYTIC_PD.md).
base: impulses_mc.yaml
name: allen2011-impulses-tradeoff
description: Mean stiffness against median velocity error under 500 random push schedules

sweep:
  grid: null
  zip:   # (null: the parameter is not set; the seed's and the Hermite PD have no lambda_c)
    controller.fmu: [analytic_pd, hermite_pd, analytic_pd_ramp, analytic_pd_ramp, analytic_pd_ramp, analytic_pd_ramp, analytic_pd_ramp, analytic_pd_ramp]
    controller.params.lambda_c: [null, null, 0.0, 2.0, 5.0, 10.0, 20.0, 50.0]
