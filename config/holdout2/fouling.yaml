# A steam heater that fouls over the run (holdout2_plants.FoulingExchanger: the outlet's
# temperature rise answers the steam valve with a 20 s lag, its gain falling linearly
# from 0.6 to 0.3 deg C per % over the 1200 s), Ts = 0.5 s, the valve u in [0, 100] %,
# the rise in [0, 60] deg C, from cold. Rises 20, 28, 15, 25, 18, 27, 22, 16 deg C every
# 150 s through a first-order model of time constant 15 s.
# Second holdout (config/holdout2/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.5
    seed: 0
    duration: 1200.0
    mode: lockstep
    u_min: 0.0
    u_max: 100.0
    safe_command: 0.0
    y_min: 0.0
    y_max: 60.0
plant_sim:
  ros__parameters:
    model: "holdout2_plants:FoulingExchanger"
reference_model:
  ros__parameters:
    signal: steps
    levels: [20.0, 28.0, 15.0, 25.0, 18.0, 27.0, 22.0, 16.0]
    step_period: 150.0
    model: difference
    a: [0.9672161004820059]
    b: [0.0327838995179941]
orchestrator:
  ros__parameters:
    plant: sim
