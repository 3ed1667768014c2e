# Example 5, noisy model (eq 37-38), the variant that tracks: D1 std 0.1 (pump gain),
# D2 std 0.002 gal per sample, both held 10 ms (band-limited; powers not printed).
# Volume steps 2, 5, 8, 4, 6, 3 gal (5 s each), yd = r; A = 0.8, B = 0.1 (eq 36).
# Changed from config/paper/example5_noisy.yaml: the learning rates (NLMS steps) and
# Remark 2 for the volume (offset 5 gal, scale 5 gal: the networks see O(1) signals).
# Two options beyond the defaults, both for the integrating plant:
# - identifier predict_increment: y_hat(k+1) = y(k) + 0.05 NNI(x). The volume changes by at
#   most ~0.05 gal per sample, ~1 % of the normalised output; predicting y(k+1) whole, NNI
#   learned the pump map (and so dy_hat/du) on only some seeds.
# - controller step_rule gauss_newton: Delta u = alpha_c eps / J, |J| >= 0.005 gal/V. Eq 35's
#   slope spans 5e-4 (dead band) to 0.28 gal/V (drain branch), so the eq 11 gradient
#   step stalled where the map is flat (a tank left draining at -10 V) or chattered.
# Every other robustness option of core/config.py is at its default. 10 of 10 seeds
# track (doc/results.md).
/**:
  ros__parameters:
    sample_time: 0.001
    seed: 0
    duration: 30.0
    mode: lockstep
    u_min: -10.0
    u_max: 10.0
    safe_command: 0.0
    y_min: 0.0            # gal: the 0-10 gal tank
    y_max: 10.0
plant_sim:
  ros__parameters:
    model: two_tank_noisy
    y0: 2.0
    noise_input: 0.1       # D1 (not printed)
    noise_output: 0.002    # D2 (not printed)
    noise_hold: 0.01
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
controller:
  ros__parameters:
    hidden: 5
    y_taps: 2
    u_taps: 4
    r_taps: 2
    warmup: 0.2
orchestrator:
  ros__parameters:
    plant: sim
