# Example 3 (section 5.3). Plant eq 25-26 with D ~ U(-0.3, 0.3) every 3 s; r eq 27,
# yd = sin r (eq 28); A = 0.1, B = 0.01; NNI 5-5-1, NNC 8-6-1. Facts only: every learning
# option at its default (NLMS steps instead of the printed plain-gradient rates).
# The actuator range is +-2 (not printed; the paper config's +-10): u(k-1) multiplies the
# cubic term of eq 26, so a warm-up at half of +-10 makes the plant escape in 60 samples.
/**:
  ros__parameters:
    sample_time: 0.001
    seed: 0
    duration: 40.0
    mode: lockstep
    u_min: -2.0
    u_max: 2.0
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
    hidden: 5
    y_taps: 3
    u_taps: 2
controller:
  ros__parameters:
    hidden: 6
    y_taps: 2
    u_taps: 4
    r_taps: 2
    warmup: 0.2
orchestrator:
  ros__parameters:
    plant: sim
