# Example 3 (section 5.3). Plant eq 25-26 with D ~ U(-0.3, 0.3) every 3 s; r eq 27,
# yd = sin r (eq 28). Facts only: every learning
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
orchestrator:
  ros__parameters:
    plant: sim
