# Example 1 (section 5.1) with the paper's values as printed.
# Plant eq 17-18, reference r = sin t, switching reference model eq 19-20.
/**:
  ros__parameters:
    sample_time: 0.001
    seed: 0
    duration: 20.0
    mode: lockstep
    u_min: -10.0
    u_max: 10.0
    safe_command: 0.0
plant_sim:
  ros__parameters:
    model: example1
reference_model:
  ros__parameters:
    signal: sin
    amplitude: 1.0
    frequency: 1.0
    model: difference
    a: [0.2, 0.2]
    b: [1.0]
    switch_time: 8.0
    a_after: [0.5]
    b_after: [0.5]
augmented_output:
  ros__parameters:
    A: [0.01]
    B: [0.001]
identifier:
  ros__parameters:
    increment_detection: false   # the printed scheme predicts y(k+1) whole
    hidden: 5
    y_taps: 3
    u_taps: 2
    learning_rate: 0.002
    momentum: 0.01
    # Remark 2: every network input normalised as (x - offset) / scale. The paper
    # prints no scales; they come from the actuator range and the output's range.
    y_offset: 0.0
    y_scale: 1.67      # yd's reach: |r| <= 1 through eq 19's DC gain 1/(1 - 0.2 - 0.2)
    u_offset: 0.0
    u_scale: 10.0      # centre and half-width of the actuator range +-10 V
    # The robustness options of this package, off: the scheme as printed.
    u_normalisation: manual   # the u_offset, u_scale above
    rate_normalisation: false
    init_output_scale: 1.0
    weight_limit: 0.0
sensitivity:
  ros__parameters:
    gate_error_ratio: 0.0
controller:
  ros__parameters:
    limit_reexcite: 0.0          # no return to the warm-up at a limit
    feedback_detection: false    # NNC's first layer as drawn
    noise_detection: false       # no dead zone of adaptation: every eps is learned from
    step_rule: gradient          # eq 8 with the eq 11 gradient, as printed
    hidden: 8
    y_taps: 2
    u_taps: 2
    r_taps: 2
    rate_a0: 0.0003
    rate_a1: 0.3
    momentum: 0.01
    warmup: 0.2
    # The controller at 0.1 ms, the plant and identifier at 1 ms (section 5.1):
    # 10 controller learning steps per plant sample on that sample's error.
    updates_per_sample: 10
    excitation: uniform
    excitation_amplitude: 1.0
    # Remark 2: every network input normalised as (x - offset) / scale. The paper
    # prints no scales; they come from the actuator range and the output's range.
    y_offset: 0.0
    y_scale: 1.67      # yd's reach: |r| <= 1 through eq 19's DC gain 1/(1 - 0.2 - 0.2)
    u_offset: 0.0
    u_scale: 10.0      # centre and half-width of the actuator range +-10 V
    r_offset: 0.0
    r_scale: 1.0      # r = sin t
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
