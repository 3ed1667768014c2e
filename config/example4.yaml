# Example 4 (section 5.4), the variant that tracks. G(s) = 2s/(s^2 - 1), unstable,
# zero-order hold; r eq 31, yd = 5 sin r (eq 32); A = 0.1, B = 0.05; NNI 5-5-1.
# Changed from config/paper/example4.yaml; one-at-a-time ablations on seeds 0-9 or 0-39
# (doc/results.md):
#
# Sample time 10 ms, not 1 ms. With ZOH, G(z) = 2 sinh(Ts) (z - 1) / (z^2 - 2 cosh(Ts) z + 1):
# y(k+1) = 2 cosh(Ts) y(k) - y(k-1) + 2 sinh(Ts) (u(k) - u(k-1)), so dy(k+1)/du(k) is
# 2 sinh(Ts) = 0.02 at 10 ms (0.002 at 1 ms) while the unstable pole moves 1 % per sample.
# With everything below (increment_scale 0.02-0.2): 1 ms and 5 ms track 10/10 but 5-6 and 1
# of 10 seeds keep a chattering u (TV 16-29 /s); 20 ms tracks 10/10 with 3-7x the median
# error of 10 ms.
#
# The plant: 2s/(s^2-1) = 1/(s-1) + 1/(s+1); its zero at s = 0 means a slow y needs
# u = y'/2 - (1/2) int y dt + c: u wanders over ~26 (p-p) around a free constant c
# (yd = 5 sin r has zero mean over the 31.4 s period of r), and only u(k) - u(k-1)
# reaches y(k+1). Tracking u stays within -9.2..17.7 on seeds 0-9 after 5 s.
#
# Identifier: predict_increment (y_hat(k+1) = y(k) + 0.1 NNI(x)): the u-dependent part of
# y(k+1) is ~1 % of y but ~all of y(k+1) - y(k). u enters NNI as u/10 (not u/50 from the
# actuator range) so the warm-up's +-2.5 excitation is O(0.25), learning rate 0.5: J is
# 0.015-0.018 (truth 0.020) at switch-in on seeds 0-9 (u/20: 7 of seeds 0-39 chattered;
# without predict_increment 3 of 10 seeds run away).
#
# Controller: step_rule gauss_newton (Delta u = alpha_c eps / J, alpha_c 0.3, no
# exp(a1 |e|) growth: the 4.2 initial error of yd(0) = 5 sin 1 must not ask for a jump to
# the +-50 limit on an unstable plant). This learning step is itself the integrator the
# zero at s = 0 needs. y enters NNC as y/100 and NNC has 2 u taps instead of the printed 4
# (NNC 6-5-1): NNC's learned dependence on y and on its own past commands closes a feedback
# loop of its own that bursts into 10-30 rad/s oscillation. With y/5 every one of seeds 0-9
# chatters (u TV 3.4-115 /s, rmse ~0.3); with 4 u taps 4 of seeds 0-39 do (TV up to 17.5 /s).
# With these inputs small the command is carried by the learning and the r feedforward.
# Jacobian sanity: floor 0.5 x the 20 s running mean of |J|, sign from the running mean of J
# (jacobian_floor_window): the identifier's J drifts low for seconds while the tracking
# command carries little excitation, and a floor taken at switch-in (a 0.1 s mean still
# full of the gate's zeros) let eps/J blow up into bursts.
# Warm-up: excitation 0.05 of the actuator half-range (+-2.5, not +-25): on seeds 0-9 NNC
# switches in at 1.9-2.0 s (the sensitivity gate's 2 s timeout, J then 0.015-0.018 against
# 0.020), y has drifted at most 1.04 by then. Shortening it to 1 s or 0.5 s (warmup_max and
# gate_timeout) still tracked 40/40 but left 1 and 5 of 40 seeds chattering.
/**:
  ros__parameters:
    sample_time: 0.01
    seed: 0
    duration: 60.0
    mode: lockstep
    u_min: -50.0
    u_max: 50.0
    safe_command: 0.0
plant_sim:
  ros__parameters:
    model: lti
    lti_num: [2.0, 0.0]
    lti_den: [1.0, 0.0, -1.0]
reference_model:
  ros__parameters:
    signal: example4
    model: static_sin
    gain: 5.0
augmented_output:
  ros__parameters:
    A: [0.1]
    B: [0.05]
identifier:
  ros__parameters:
    hidden: 5
    y_taps: 3
    u_taps: 2
controller:
  ros__parameters:
    hidden: 5
    y_taps: 2
    u_taps: 2
    r_taps: 2
    warmup: 0.2
orchestrator:
  ros__parameters:
    plant: sim
