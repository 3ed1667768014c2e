# A double-pole lag read through a saturating sensor (holdout_plants.WienerLag: x(k+1) =
# 1.6 x(k) - 0.64 x(k-1) + 0.04 u(k), y = tanh(x)), Ts = 0.1 s, u in [-3, 3]. Steps 0.5,
# -0.5, 0.8, -0.2 every 20 s through a first-order model of time constant 1 s.
# Holdout (config/holdout/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.1
    seed: 0
    duration: 160.0
    mode: lockstep
    u_min: -3.0
    u_max: 3.0
    safe_command: 0.0
    y_min: -1.0
    y_max: 1.0
plant_sim:
  ros__parameters:
    model: "holdout_plants:WienerLag"
reference_model:
  ros__parameters:
    signal: steps
    levels: [0.5, -0.5, 0.8, -0.2]
    step_period: 20.0
    model: difference
    a: [0.9048374180359595]
    b: [0.09516258196404048]
orchestrator:
  ros__parameters:
    plant: sim
