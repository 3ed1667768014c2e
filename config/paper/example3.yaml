# Example 3 (section 5.3) with the paper's values as printed.
# Plant eq 25-26 with the perturbation D ~ U(-0.3, 0.3) redrawn every 3 s;
# r = 0.5 (0.5 sin t + cos 0.2t) (eq 27), yd = sin(r) (eq 28); A = 0.1, B = 0.01.
# NNI 5-5-1 (3 y, 2 u), NNC 8-6-1 (2 y, 4 u, 2 r), alpha_c = 5e-3 (constant), gamma_c 0.01.
# Not printed: the identifier's rates (Example 1's: 0.002, 0.01), the actuator range
# (+-10 as Example 1), the duration (40 s: one period of cos 0.2t and a quarter).
/**:
  ros__parameters:
    sample_time: 0.001
    seed: 0
    duration: 40.0
    mode: lockstep
    u_min: -10.0
    u_max: 10.0
    safe_command: 0.0
plant_sim:
  ros__parameters:
    model: example3
    disturbance_amplitude: 0.3
    disturbance_period: 3.0
reference_model:
  ros__parameters:
    signal: example3
    model: static_sin
    gain: 1.0
augmented_output:
  ros__parameters:
    A: [0.1]
    B: [0.01]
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
    y_scale: 0.68      # yd = sin r (eq 28), |r| <= 0.75: |yd| <= sin 0.75
    u_offset: 0.0
    u_scale: 10.0      # centre and half-width of the actuator range +-10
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
    hidden: 6
    y_taps: 2
    u_taps: 4
    r_taps: 2
    rate_a0: 0.005
    rate_a1: 0.0     # a constant rate as printed
    momentum: 0.01
    warmup: 0.2
    excitation: uniform
    excitation_amplitude: 1.0
    # Remark 2: every network input normalised as (x - offset) / scale. The paper
    # prints no scales; they come from the actuator range and the output's range.
    y_offset: 0.0
    y_scale: 0.68      # yd = sin r (eq 28), |r| <= 0.75: |yd| <= sin 0.75
    u_offset: 0.0
    u_scale: 10.0      # centre and half-width of the actuator range +-10
    r_offset: 0.0
    r_scale: 0.75      # r = 0.5 (0.5 sin t + cos 0.2t) (eq 27): |r| <= 0.75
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
