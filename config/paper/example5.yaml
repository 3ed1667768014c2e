# Example 5 (section 5.5) with the paper's values as printed: the two-tank process,
# L(k+1) = L(k) + fp(u(k)) (eq 34-35), u in [-10, 10] V, volume in gallons.
# Step commands for the volume, yd = r (no reference model): levels 2, 5, 8, 4, 6, 3 gal,
# 5 s each (not printed: a sequence over 0-10 gal). A = 0.8, B = 0.1 (eq 36).
# NNI 5-6-1 (3 y, 2 u: "three plant and three input delays" does not fit 5 inputs),
# alpha_i 0.001, gamma_i 0.1; NNC 8-5-1 (2 y, 4 u, 2 r), alpha_c 5e-4 constant, gamma_c 0.01.
/**:
  ros__parameters:
    sample_time: 0.001
    seed: 0
    duration: 30.0
    mode: lockstep
    u_min: -10.0
    u_max: 10.0
    safe_command: 0.0
plant_sim:
  ros__parameters:
    model: two_tank
    y0: 2.0
reference_model:
  ros__parameters:
    signal: steps
    levels: [2.0, 5.0, 8.0, 4.0, 6.0, 3.0]
    step_period: 5.0
    model: identity
augmented_output:
  ros__parameters:
    A: [0.8]
    B: [0.1]
identifier:
  ros__parameters:
    increment_detection: false   # the printed scheme predicts y(k+1) whole
    hidden: 6
    y_taps: 3
    u_taps: 2
    learning_rate: 0.001
    momentum: 0.1
    # Remark 2: every network input normalised as (x - offset) / scale. The paper
    # prints no scales; they come from the actuator range and the output's range.
    y_offset: 5.0
    y_scale: 5.0      # the commanded volumes span 0-10 gal: centre 5, half-width 5
    u_offset: 0.0
    u_scale: 10.0      # centre and half-width of the pump range +-10 V (eq 34)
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
    rate_a0: 0.0005
    rate_a1: 0.0     # a constant rate as printed
    momentum: 0.01
    warmup: 0.2
    excitation: uniform
    excitation_amplitude: 1.0
    # Remark 2: every network input normalised as (x - offset) / scale. The paper
    # prints no scales; they come from the actuator range and the output's range.
    y_offset: 5.0
    y_scale: 5.0      # the commanded volumes span 0-10 gal: centre 5, half-width 5
    u_offset: 0.0
    u_scale: 10.0      # centre and half-width of the pump range +-10 V (eq 34)
    r_offset: 5.0
    r_scale: 5.0      # r is a volume command (yd = r): as y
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
