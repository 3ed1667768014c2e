# y(k+1) = 0.6 y + 0.3 sin y + 0.5 tanh u + 0.1 u, u in [-5, 5].
# Sampled at 1 s. Facts only: no learning option is set (the defaults carry over).
/**:
  ros__parameters:
    sample_time: 1.0
    seed: 0
    duration: 1000.0
    mode: lockstep
    u_min: -5.0
    u_max: 5.0
    safe_command: 0.0
plant_sim:
  ros__parameters:
    model: "user_plant:SaturatingPlant"
reference_model:
  ros__parameters:
    signal: sin
    amplitude: 0.8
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
