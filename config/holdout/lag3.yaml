# Three lags in series, G(s) = 1/((s+1)(0.5s+1)(0.25s+1)), Ts = 0.05 s (20 samples per
# dominant time constant, relative degree 3); u in [-5, 5]. Level steps 1, -1, 0.5, -0.5
# every 20 s through a first-order model of time constant 1 s.
# Holdout (config/holdout/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.05
    seed: 0
    duration: 160.0
    mode: lockstep
    u_min: -5.0
    u_max: 5.0
    safe_command: 0.0
    y_min: -2.0
    y_max: 2.0
plant_sim:
  ros__parameters:
    model: lti
    lti_num: [1.0]
    lti_den: [0.125, 0.875, 1.75, 1.0]
reference_model:
  ros__parameters:
    signal: steps
    levels: [1.0, -1.0, 0.5, -0.5]
    step_period: 20.0
    model: difference
    a: [0.951229424500714]
    b: [0.048770575499285984]
orchestrator:
  ros__parameters:
    plant: sim
