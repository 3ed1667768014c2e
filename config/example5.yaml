# Example 5 (section 5.5), the variant that tracks: two tanks, eq 34-35, u in [-10, 10] V;
# volume steps 2, 5, 8, 4, 6, 3 gal (5 s each), yd = r; A = 0.8, B = 0.1 (eq 36).
# Changed from config/paper/example5.yaml: the learning rates (NLMS steps) and
# Remark 2 for the volume (offset 5 gal, scale 5 gal: the networks see O(1) signals).
# Every robustness option of core/config.py is at its default (warm-up amplitude
# from the actuator range, Remark 2 for u from the actuator range, NLMS steps,
# Jacobian sanity, eq 13-15 rate check, divergence guards).
# NOT RELIABLE: only some seeds track (doc/results.md); the fine pump map near u = 0
# (dead band above 0 V, steep drain below) is not learned reliably in the 2 s warm-up.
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
    hidden: 6
    y_taps: 3
    u_taps: 2
    learning_rate: 0.1    # NLMS step (default); printed 0.001
    momentum: 0.1
    y_offset: 5.0         # Remark 2: volume (gal) centred on the 0-10 gal tank
    y_scale: 5.0
controller:
  ros__parameters:
    hidden: 5
    y_taps: 2
    u_taps: 4
    r_taps: 2
    rate_a0: 0.3          # NLMS step (default); printed 5e-4
    rate_a1: 0.0     # a constant rate as printed
    momentum: 0.01
    warmup: 0.2
    y_offset: 5.0         # Remark 2, as the identifier's
    y_scale: 5.0
    r_offset: 5.0
    r_scale: 5.0
orchestrator:
  ros__parameters:
    plant: sim
