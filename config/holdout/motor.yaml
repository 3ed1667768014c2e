# A motor's shaft angle, G(s) = 1/(s(0.5s+1)) (an integrator and a 0.5 s lag), Ts = 0.02
# s; the voltage u in [-3, 3]. Angle steps 1, -1, 2, 0 rad every 10 s through a first-
# order model of time constant 1 s.
# Holdout (config/holdout/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.02
    seed: 0
    duration: 80.0
    mode: lockstep
    u_min: -3.0
    u_max: 3.0
    safe_command: 0.0
    y_min: -3.0
    y_max: 3.0
plant_sim:
  ros__parameters:
    model: lti
    lti_num: [1.0]
    lti_den: [0.5, 1.0, 0.0]
reference_model:
  ros__parameters:
    signal: steps
    levels: [1.0, -1.0, 2.0, 0.0]
    step_period: 10.0
    model: difference
    a: [0.9801986733067553]
    b: [0.019801326693244747]
orchestrator:
  ros__parameters:
    plant: sim
