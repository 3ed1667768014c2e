# A flow loop whose valve stem has backlash (holdout2_plants.BacklashValve: 6 % of the
# stroke of play between the actuator and the plug, then a first-order flow lag of 4 s,
# 2 L/s wide open), Ts = 0.1 s, the valve command u in [0, 1], the flow in [0, 2] L/s,
# from rest with the valve shut. Flows 0.6, 1.2, 0.9, 1.4, 0.7 L/s every 60 s (up and
# down: each reversal crosses the play) through a first-order model of time constant 5 s.
# Second holdout (config/holdout2/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.1
    seed: 0
    duration: 300.0
    mode: lockstep
    u_min: 0.0
    u_max: 1.0
    safe_command: 0.0
    y_min: 0.0
    y_max: 2.0
plant_sim:
  ros__parameters:
    model: "holdout2_plants:BacklashValve"
reference_model:
  ros__parameters:
    signal: steps
    levels: [0.6, 1.2, 0.9, 1.4, 0.7]
    step_period: 60.0
    model: difference
    a: [0.9801986733067553]
    b: [0.019801326693244747]
orchestrator:
  ros__parameters:
    plant: sim
