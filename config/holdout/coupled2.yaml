# Two first-order channels with strong input coupling (decoupled, c = 0.6: y_i(k+1) =
# 0.9 y_i(k) + 0.1 (u_i(k) + 0.6 u_j(k))), Ts = 0.1 s, u in [-5, 5]. Output pairs (1,
# 0), (1, -1), (-0.5, 0.5), (0, 1) every 20 s through a first-order model of time
# constant 2 s per output.
# Holdout (config/holdout/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.1
    seed: 0
    duration: 160.0
    mode: lockstep
    u_min: -5.0
    u_max: 5.0
    safe_command: 0.0
    y_min: -3.0
    y_max: 3.0
plant_sim:
  ros__parameters:
    model: decoupled
    channels: 2
    coupling: 0.6
reference_model:
  ros__parameters:
    signal: steps
    levels: [1.0, 0.0, 1.0, -1.0, -0.5, 0.5, 0.0, 1.0]
    step_period: 20.0
    model: difference
    a: [0.951229424500714]
    b: [0.048770575499285984]
orchestrator:
  ros__parameters:
    plant: sim
