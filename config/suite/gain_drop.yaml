# A gain that drops: y(k+1) = 0.5 y(k) + g tanh(u(k)), g = 1 for the first half of the
# run, 0.3 after (the controller must re-adapt); u in [-3, 3]; r steps between +0.5 and
# -0.5 every 5 s, yd(k+1) = 0.8 yd(k) + 0.2 r(k). Facts only.
/**:
  ros__parameters:
    sample_time: 0.01
    seed: 0
    duration: 60.0
    mode: lockstep
    u_min: -3.0
    u_max: 3.0
    safe_command: 0.0
plant_sim:
  ros__parameters:
    model: gain_drop
reference_model:
  ros__parameters:
    signal: steps
    levels: [0.5, -0.5]
    step_period: 5.0
    model: difference
    a: [0.8]
    b: [0.2]
orchestrator:
  ros__parameters:
    plant: sim
