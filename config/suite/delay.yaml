# One sample of dead time: y(k+1) = 0.9 y(k) + 0.2 u(k-1), stated as input_delay: 1;
# u in [-5, 5]; r = sin(t), yd(k+1) = 0.7 yd(k) + 0.3 r(k). Facts only.
/**:
  ros__parameters:
    sample_time: 0.01
    seed: 0
    duration: 40.0
    mode: lockstep
    u_min: -5.0
    u_max: 5.0
    safe_command: 0.0
    input_delay: 1
plant_sim:
  ros__parameters:
    model: delay
reference_model:
  ros__parameters:
    signal: sin
    amplitude: 1.0
    frequency: 1.0
    model: difference
    a: [0.7]
    b: [0.3]
orchestrator:
  ros__parameters:
    plant: sim
