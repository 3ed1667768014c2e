# Two heated zones that exchange heat (holdout2_plants.ThermalPair, 2 x 2: 1500 J/K
# each, 1 kW heaters that only heat, 0.25 K/W to the 25 deg C ambient, 0.2 K/W between
# the zones), Ts = 1 s, the heaters u in [0, 100] %, the temperatures in [20, 300] deg
# C, from ambient. Pairs (150, 150), (180, 150), (180, 200), (160, 170), (200, 180),
# (150, 150) every 600 s through a first-order model of time constant 180 s per output.
# Second holdout (config/holdout2/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 1.0
    seed: 0
    duration: 3600.0
    mode: lockstep
    u_min: 0.0
    u_max: 100.0
    safe_command: 0.0
    y_min: 20.0
    y_max: 300.0
plant_sim:
  ros__parameters:
    model: "holdout2_plants:ThermalPair"
reference_model:
  ros__parameters:
    signal: steps
    levels: [150.0, 150.0, 180.0, 150.0, 180.0, 200.0, 160.0, 170.0, 200.0, 180.0, 150.0, 150.0]
    step_period: 600.0
    model: difference
    a: [0.9944598480048967]
    b: [0.005540151995103271]
    yd0: [25.0, 25.0]
orchestrator:
  ros__parameters:
    plant: sim
