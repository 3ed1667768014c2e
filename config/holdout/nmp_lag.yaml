# A non-minimum-phase process, G(s) = (-0.5s+1)/((s+1)(2s+1)) (a right-half-plane zero
# at 2 rad/s: the step response first moves the wrong way), Ts = 0.1 s, u in [-5, 5].
# Steps 1, -1, 0.5, 0 every 30 s through a first-order model of time constant 3 s.
# Holdout (config/holdout/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.1
    seed: 0
    duration: 240.0
    mode: lockstep
    u_min: -5.0
    u_max: 5.0
    safe_command: 0.0
    y_min: -2.0
    y_max: 2.0
plant_sim:
  ros__parameters:
    model: lti
    lti_num: [-0.5, 1.0]
    lti_den: [2.0, 3.0, 1.0]
reference_model:
  ros__parameters:
    signal: steps
    levels: [1.0, -1.0, 0.5, 0.0]
    step_period: 30.0
    model: difference
    a: [0.9672161004820059]
    b: [0.0327838995179941]
orchestrator:
  ros__parameters:
    plant: sim
