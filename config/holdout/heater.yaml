# A heated vessel whose heating gain falls as it warms (holdout_plants.Heater: dT/dt =
# -(T - 20)/60 + u (100 - T)/600), Ts = 1 s, the power u in [0, 10], T in [20, 100] deg
# C, from 20 deg C. Temperatures 30, 50, 40, 55 every 300 s through a first-order model
# of time constant 30 s.
# Holdout (config/holdout/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 1.0
    seed: 0
    duration: 1200.0
    mode: lockstep
    u_min: 0.0
    u_max: 10.0
    safe_command: 0.0
    y_min: 20.0
    y_max: 100.0
plant_sim:
  ros__parameters:
    model: "holdout_plants:Heater"
    y0: 20.0
reference_model:
  ros__parameters:
    signal: steps
    levels: [30.0, 50.0, 40.0, 55.0]
    step_period: 300.0
    model: difference
    a: [0.9672161004820059]
    b: [0.0327838995179941]
    yd0: 20.0
orchestrator:
  ros__parameters:
    plant: sim
