# Seed 001 (Wen & Murphy, "PID control for robot manipulators"), section 4: PID control of the
# three-link planar PUMA 560 (joints 1, 4, 6 locked) tracking eq. (4.1) from 0 to
# theta_f = (1.5708, 0.7854, 0.3927) rad.  The experiments extend this file (base: base.yaml) and
# change the gains.
#
# Gains: the seed's nominal Kp = 1, Kv = 0.5, Ki = 0.1 are motor-side gains; gear G refers them to
# the joints (joint-side gain G^2 x gain).  On the joint side they could not even hold the arm:
# the gravity load is 30-50 N m and Kp = 1 N m/rad (docs/WEN1990.md).
# dt: the motor-side Kv on joint 3 (G = 71.9, 0.125 kg m^2 with its armature) makes a velocity loop
# of Kv G^2 / M33 = 20,700 1/s; a sampled controller needs Kv G^2 dt / M33 < 2, so dt = 50 us.
# alpha = 1 1/s^2: the gross motion takes about 2 s (99 % at 2.1 s), peak speed 1.35 rad/s on joint 1.
name: wen1990
dt: 0.00005        # s
duration: 10.0     # s
# Direct wiring: one 8-byte frame takes 135 bit times, 135 us on a 1 Mbit/s CAN bus, so a bus
# cannot carry even one frame per joint each 50 us step (docs/CAN.md).  The seed's experiments are
# of the continuous-time law; a CAN-rate rehearsal of them runs at dt = 2 ms with a slower Kv.
bus: none

plant:
  model: puma560_planar3
  q0: [0.0, 0.0, 0.0]
  v0: [0.0, 0.0, 0.0]

controller:
  fmu: pid
  params:
    kp: 1.0        # motor side, N m/rad
    kv: 0.5        # motor side, N m s/rad
    ki: 0.1        # motor side, N m/(rad s)
    gear: [107.815, 53.7063, 71.923]   # seed 001 Table 2

trajectory:
  kind: exp_square
  q_initial: [0.0, 0.0, 0.0]
  q_final: [1.5708, 0.7854, 0.3927]
  alpha: 1.0       # 1/s^2

monitor:
  settle_band: 1.0e-4   # rad: the fine-motion accuracy the settling times of Fig. 2 are read at

# What every experiment of the seed states (each file adds its own): the run ends ok, with no
# safety reaction, and the nominal gains' transient error is the largest of the Kp family.
expect:
  max_tracking_error: {max: [0.0054, 0.0065, 0.00061]}   # rad, per joint: Fig. 1's Kp x1 run
