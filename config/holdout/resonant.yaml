# A lightly damped resonance with a zero, G(s) = (2s+4)/(s^2+0.8s+4) (natural frequency
# 2 rad/s, damping 0.2, unit DC gain), Ts = 0.02 s, u in [-3, 3]. Reference r = 0.8
# sin(0.3 t) through a first-order model of time constant 0.5 s.
# Holdout (config/holdout/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.02
    seed: 0
    duration: 120.0
    mode: lockstep
    u_min: -3.0
    u_max: 3.0
    safe_command: 0.0
    y_min: -2.0
    y_max: 2.0
plant_sim:
  ros__parameters:
    model: lti
    lti_num: [2.0, 4.0]
    lti_den: [1.0, 0.8, 4.0]
reference_model:
  ros__parameters:
    signal: sin
    amplitude: 0.8
    frequency: 0.3
    model: difference
    a: [0.9607894391523232]
    b: [0.03921056084767682]
orchestrator:
  ros__parameters:
    plant: sim
