# Example 4 (section 5.4) with the paper's values as printed.
# G(s) = 2s / (s^2 - 1), unstable (pole at +1), zero-order hold at 1 ms as the other
# examples; r = 0.5 sin t + cos 0.2t (eq 31), yd = 5 sin(r) (eq 32); A = 0.1, B = 0.05.
# NNI 5-5-1 (3 y, 2 u), NNC 8-5-1 (2 y, 4 u, 2 r).
# Not printed: the learning rates (Example 1's: alpha_i 0.002, alpha_c 3e-4 exp(0.3|e|)),
# the actuator range (+-50: yd = 5 sin r needs |u| up to ~15), the duration (60 s).
/**:
  ros__parameters:
    sample_time: 0.001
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
    increment_detection: false   # the printed scheme predicts y(k+1) whole
    hidden: 5
    y_taps: 3
    u_taps: 2
    learning_rate: 0.002   # not printed: Example 1's
    momentum: 0.01
    # Remark 2: every network input normalised as (x - offset) / scale. The paper
    # prints no scales; they come from the actuator range and the output's range.
    y_offset: 0.0
    y_scale: 5.0      # yd = 5 sin r (eq 32): |yd| <= 5
    u_offset: 0.0
    u_scale: 50.0      # centre and half-width of the actuator range +-50
    # The robustness options of this package, off: the scheme as printed.
    u_normalisation: manual   # the u_offset, u_scale above
    rate_normalisation: false
    init_output_scale: 1.0
    weight_limit: 0.0
sensitivity:
  ros__parameters:
    gate_error_ratio: 0.0    # Jacobian sanity gate off
controller:
  ros__parameters:
    limit_reexcite: 0.0          # no return to the warm-up at a limit
    feedback_detection: false    # NNC's first layer as drawn
    noise_detection: false       # no dead zone of adaptation: every eps is learned from
    step_rule: gradient          # eq 8 with the eq 11 gradient, as printed
    hidden: 5
    y_taps: 2
    u_taps: 4
    r_taps: 2
    rate_a0: 0.0003  # not printed: Example 1's
    rate_a1: 0.3
    momentum: 0.01
    warmup: 0.2
    excitation: uniform
    excitation_amplitude: 1.0
    # Remark 2: every network input normalised as (x - offset) / scale. The paper
    # prints no scales; they come from the actuator range and the output's range.
    y_offset: 0.0
    y_scale: 5.0      # yd = 5 sin r (eq 32): |yd| <= 5
    u_offset: 0.0
    u_scale: 50.0      # centre and half-width of the actuator range +-50
    r_offset: 0.0
    r_scale: 1.5      # r = 0.5 sin t + cos 0.2t (eq 31): |r| <= 1.5
    # The robustness options of this package, off: the scheme as printed.
    u_normalisation: manual   # the u_offset, u_scale above
    rate_normalisation: false
    init_output_scale: 1.0
    weight_limit: 0.0
    excitation_range_fraction: 0.0
    warmup_max: 0.0
    jacobian_floor: 0.0
    stability_check: false   # the rate heuristic (not eq 15)
    anti_windup: false
orchestrator:
  ros__parameters:
    plant: sim
