# A quick-opening valve feeding a first-order process (holdout_plants.ValveLag: y(k+1) =
# 0.9 y(k) + 0.2 sqrt(u(k))), Ts = 0.5 s, the opening u in [0, 1]: the gain falls
# tenfold from nearly shut to wide open. Levels 0.5, 1.5, 1.0, 1.8 every 60 s through a
# first-order model of time constant 5 s.
# Holdout (config/holdout/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.5
    seed: 0
    duration: 480.0
    mode: lockstep
    u_min: 0.0
    u_max: 1.0
    safe_command: 0.0
    y_min: 0.0
    y_max: 2.0
plant_sim:
  ros__parameters:
    model: "holdout_plants:ValveLag"
    y0: 0.5
reference_model:
  ros__parameters:
    signal: steps
    levels: [0.5, 1.5, 1.0, 1.8]
    step_period: 60.0
    model: difference
    a: [0.9048374180359595]
    b: [0.09516258196404048]
    yd0: 0.5
orchestrator:
  ros__parameters:
    plant: sim
