# Example 4 (section 5.4), the variant that tracks. G(s) = 2s/(s^2 - 1), unstable,
# zero-order hold; r eq 31, yd = 5 sin r (eq 32); A = 0.1, B = 0.05; NNI 5-5-1, NNC 8-5-1.
# Changed from config/paper/example4.yaml: the learning rates (NLMS steps; the paper
# prints none for this example) and the sample time.
# Sample time 10 ms, not 1 ms: with ZOH, G(z) = 2 sinh(Ts) (z - 1) / (z^2 - 2 cosh(Ts) z + 1),
# so the input gain dy(k+1)/du(k) is 2 sinh(Ts): 0.002 at 1 ms, 0.02 at 10 ms. At 1 ms the
# identifier's Jacobian is 1e-3 of its other weights' effect and drowns; at 10 ms the
# unstable pole (+1 rad/s) still moves only 1 % per sample and yd (0.2 and 1 rad/s) has
# 300+ samples per period. 5 ms and 20 ms were worse in a 4-seed scan (0/4 tracked).
# NOT RELIABLE: 5 of 10 seeds track, 4 run away (doc/results.md).
# Every robustness option of core/config.py is at its default (warm-up amplitude
# from the actuator range, Remark 2 for u from the actuator range, NLMS steps,
# Jacobian sanity, eq 13-15 rate check, divergence guards).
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
    learning_rate: 0.1    # NLMS step (default); printed 0.002 is a plain-gradient rate that learns little at 1 ms
    momentum: 0.01
controller:
  ros__parameters:
    hidden: 5
    y_taps: 2
    u_taps: 4
    r_taps: 2
    rate_a0: 0.3          # NLMS step (default); printed 3e-4 is a plain-gradient rate
    rate_a1: 0.3
    momentum: 0.01
    warmup: 0.2
orchestrator:
  ros__parameters:
    plant: sim
