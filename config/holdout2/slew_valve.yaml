# A tank level fed through a motorised valve that strokes in 30 s
# (holdout2_plants.SlewValveLevel: the valve moves at most 1/30 of its stroke per
# second; h = p^2 at rest, a 40-80 s lag), Ts = 0.5 s, the valve command u in [0, 1],
# the level in [0, 1] m, from h = 0.25 m. Levels 0.25, 0.5, 0.35, 0.6, 0.3 m every 300 s
# through a first-order model of time constant 60 s.
# Second holdout (config/holdout2/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.5
    seed: 0
    duration: 1500.0
    mode: lockstep
    u_min: 0.0
    u_max: 1.0
    safe_command: 0.0
    y_min: 0.0
    y_max: 1.0
plant_sim:
  ros__parameters:
    model: "holdout2_plants:SlewValveLevel"
reference_model:
  ros__parameters:
    signal: steps
    levels: [0.25, 0.5, 0.35, 0.6, 0.3]
    step_period: 300.0
    model: difference
    a: [0.991701292638876]
    b: [0.008298707361124036]
    yd0: 0.25
orchestrator:
  ros__parameters:
    plant: sim
