# Example 1 (section 5.1). Plant eq 17-18, r = sin t, switching reference model eq 19-20,
# facts only (the paper's A, B, network sizes and warm-up are config/paper/'s): every
# learning option, A and B (chosen from the reference), sizes and warm-up at their
# default (NLMS steps, whose rate is the fraction of the error removed per sample, instead
# of the printed plain-gradient 0.002 and 3e-4, which learn next to nothing in 1 ms
# samples; warm-up, Remark 2 and Jacobian sanity from the actuator range; divergence guards).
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
orchestrator:
  ros__parameters:
    plant: sim
