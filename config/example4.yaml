# Example 4 (section 5.4). G(s) = 2s/(s^2 - 1), unstable, zero-order hold; r eq 31,
# yd = 5 sin r (eq 32). Facts only: every learning option at its default.
# Changed from config/paper/example4.yaml:
# - sample time 10 ms, not 1 ms. With ZOH, G(z) = 2 sinh(Ts) (z - 1) / (z^2 - 2 cosh(Ts) z + 1):
#   y(k+1) = 2 cosh(Ts) y(k) - y(k-1) + 2 sinh(Ts) (u(k) - u(k-1)), so dy(k+1)/du(k) is
#   2 sinh(Ts) = 0.02 at 10 ms (0.002 at 1 ms) while the unstable pole moves 1 % per sample.
# - y_min/y_max: the range of yd (Remark 2 for y and r).
# The identifier chooses predict_increment from its warm-up (ARX a1 + a2 = 1: the plant
# integrates at this sample rate); doc/results.md has the sweep.
/**:
  ros__parameters:
    sample_time: 0.01
    seed: 0
    duration: 60.0
    mode: lockstep
    u_min: -50.0
    u_max: 50.0
    safe_command: 0.0
    y_min: -5.0           # the range of yd = 5 sin r (eq 32)
    y_max: 5.0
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
orchestrator:
  ros__parameters:
    plant: sim
