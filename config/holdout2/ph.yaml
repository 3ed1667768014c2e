# A stirred neutralisation tank (holdout2_plants.Neutraliser: 10 L, an acid stream of
# 0.05 L/s with a weak buffer of pKa 6.8, the base flow u in [0, 0.1] L/s, residence
# time 67-200 s), its pH measured: the titration curve's gain dpH/du runs from about 30
# to 700 pH per L/s across the range. Ts = 1 s, pH in [2, 12], from the steady state at
# u = 0.055 L/s (pH 6.43). pH 7.0, 6.5, 7.5, 6.8 every 600 s through a first-order
# model of time constant 60 s.
# Second holdout (config/holdout2/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 1.0
    seed: 0
    duration: 2400.0
    mode: lockstep
    u_min: 0.0
    u_max: 0.1
    safe_command: 0.0
    y_min: 2.0
    y_max: 12.0
plant_sim:
  ros__parameters:
    model: "holdout2_plants:Neutraliser"
reference_model:
  ros__parameters:
    signal: steps
    levels: [7.0, 6.5, 7.5, 6.8]
    step_period: 600.0
    model: difference
    a: [0.9834714538216175]
    b: [0.01652854617838251]
    yd0: 6.43
orchestrator:
  ros__parameters:
    plant: sim
