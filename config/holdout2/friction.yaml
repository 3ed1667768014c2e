# A carriage's velocity under a motor force, with Coulomb friction and stiction
# (holdout2_plants.FrictionCarriage: m dv/dt = u - 0.5 v - friction, m = 1 kg, Coulomb
# 0.5 N, stiction 0.8 N: it sticks at rest until |u| > 0.8 N), Ts = 0.01 s, the force u
# in [-2, 2] N, v in [-3, 3] m/s. Speeds 0.5, 0, -0.5, 1, 0, -1, 0.3 m/s every 5 s (each
# reversal through rest) through a first-order model of time constant 0.5 s.
# Second holdout (config/holdout2/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.01
    seed: 0
    duration: 35.0
    mode: lockstep
    u_min: -2.0
    u_max: 2.0
    safe_command: 0.0
    y_min: -3.0
    y_max: 3.0
plant_sim:
  ros__parameters:
    model: "holdout2_plants:FrictionCarriage"
reference_model:
  ros__parameters:
    signal: steps
    levels: [0.5, 0.0, -0.5, 1.0, 0.0, -1.0, 0.3]
    step_period: 5.0
    model: difference
    a: [0.9801986733067553]
    b: [0.019801326693244747]
orchestrator:
  ros__parameters:
    plant: sim
