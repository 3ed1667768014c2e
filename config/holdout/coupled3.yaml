# Three first-order channels, each also driven against the mean of the other two inputs
# (decoupled, c = -0.3), Ts = 0.1 s, u in [-5, 5]. Output triples (1, 0, -1), (0, 1, 0),
# (-1, -0.5, 0.5) every 20 s through a first-order model of time constant 1 s per
# output.
# Holdout (config/holdout/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.1
    seed: 0
    duration: 120.0
    mode: lockstep
    u_min: -5.0
    u_max: 5.0
    safe_command: 0.0
    y_min: -3.0
    y_max: 3.0
plant_sim:
  ros__parameters:
    model: decoupled
    channels: 3
    coupling: -0.3
reference_model:
  ros__parameters:
    signal: steps
    levels: [1.0, 0.0, -1.0, 0.0, 1.0, 0.0, -1.0, -0.5, 0.5]
    step_period: 20.0
    model: difference
    a: [0.9048374180359595]
    b: [0.09516258196404048]
orchestrator:
  ros__parameters:
    plant: sim
