# A tank mixing hot (60 deg C) and cold (15 deg C) water (holdout2_plants.MixingTank,
# 2 x 2): the two valve openings u in [0, 1] (0.2 L/s each), the level h in [0, 1] m and
# the temperature T in [15, 60] deg C, from the steady state of u = (0.5, 0.5): h = 0.5
# m, T = 37.5 deg C. (h, T) pairs (0.5, 37.5), (0.6, 37.5), (0.6, 45), (0.4, 30), (0.5,
# 40), (0.45, 35) every 250 s through a first-order model of time constant 30 s per
# output. Ts = 0.5 s.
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
    y_min: [0.0, 15.0]
    y_max: [1.0, 60.0]
plant_sim:
  ros__parameters:
    model: "holdout2_plants:MixingTank"
reference_model:
  ros__parameters:
    signal: steps
    levels: [0.5, 37.5, 0.6, 37.5, 0.6, 45.0, 0.4, 30.0, 0.5, 40.0, 0.45, 35.0]
    step_period: 250.0
    model: difference
    a: [0.9834714538216175]
    b: [0.01652854617838251]
    yd0: [0.5, 37.5]
orchestrator:
  ros__parameters:
    plant: sim
