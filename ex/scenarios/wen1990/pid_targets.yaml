# The PID of Fig. 3 (Kp x20, Ki x50) tracking eq. (4.1), scored at the same target states as
# analytic_pd_targets.yaml (the trajectory drives the PID; the targets only score the run).
base: base.yaml
name: wen1990-pid-targets
duration: 4.0
controller:
  params: {kp: 20.0, ki: 5.0}
targets:
  - {t: 0.25, q: [0.095170, 0.047585, 0.023792], v: [0.737815, 0.368908, 0.184454]}
  - {t: 0.5, q: [0.347460, 0.173730, 0.086865], v: [1.223340, 0.611670, 0.305835]}
  - {t: 0.75, q: [0.675785, 0.337893, 0.168946], v: [1.342522, 0.671261, 0.335631]}
  - {t: 1.0, q: [0.992935, 0.496467, 0.248234], v: [1.155730, 0.577865, 0.288933]}
  - {t: 1.5, q: [1.405239, 0.702619, 0.351310], v: [0.496683, 0.248342, 0.124171]}
  - {t: 2.0, q: [1.542030, 0.771015, 0.385507], v: [0.115081, 0.057540, 0.028770]}
  - {t: 3.0, q: [1.570606, 0.785303, 0.392652], v: [0.001163, 0.000582, 0.000291]}
  - {t: 4.0, q: [1.570800, 0.785400, 0.392700], v: [0.000001, 0.000001, 0.000000]}

expect:
  mean_q_error: {max: 0.0003}   # rad (this bench: 2.3e-4; the analytic PD on the same targets: 7.1e-4)
  mean_v_error: {max: 0.0005}   # rad/s (3.4e-4)
