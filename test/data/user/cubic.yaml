# y(k+1) = y(k) / (1 + y(k)^2) + u(k)^3, u in [-2, 2]: a cubic input gain.
# Sampled at 1 s. Facts only: no learning option is set (the defaults carry over).
/**:
  ros__parameters:
    sample_time: 1.0
    seed: 0
    duration: 1000.0
    mode: lockstep
    u_min: -2.0
    u_max: 2.0
    safe_command: 0.0
plant_sim:
  ros__parameters:
    model: "user_plant:CubicGainPlant"
reference_model:
  ros__parameters:
    signal: sin
    amplitude: 0.5
    frequency: 0.1256637
    model: difference
    a: [0.6]
    b: [0.4]
augmented_output:
  ros__parameters:
    A: [0.1]
    B: [0.01]
orchestrator:
  ros__parameters:
    plant: sim
