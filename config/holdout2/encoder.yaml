# A DC motor's speed read by counting encoder pulses (holdout2_plants.EncoderMotor: a
# 0.2 s lag, 10 rad/s per V; 500 counts per revolution, so at Ts = 0.01 s the speed is
# read in steps of 1.26 rad/s), the voltage u in [-12, 12] V, the speed in [-130, 130]
# rad/s, from rest. Speeds 60, 100, 30, -50, 0, 80 rad/s every 5 s through a
# first-order model of time constant 0.3 s.
# Second holdout (config/holdout2/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.01
    seed: 0
    duration: 30.0
    mode: lockstep
    u_min: -12.0
    u_max: 12.0
    safe_command: 0.0
    y_min: -130.0
    y_max: 130.0
plant_sim:
  ros__parameters:
    model: "holdout2_plants:EncoderMotor"
reference_model:
  ros__parameters:
    signal: steps
    levels: [60.0, 100.0, 30.0, -50.0, 0.0, 80.0]
    step_period: 5.0
    model: difference
    a: [0.9672161004820059]
    b: [0.0327838995179941]
orchestrator:
  ros__parameters:
    plant: sim
