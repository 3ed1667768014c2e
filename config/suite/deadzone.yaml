# A dead-zone input: y(k+1) = 0.8 y(k) + 0.4 dz(u(k)), dz(u) = sign(u) max(|u| - 0.3, 0);
# u in [-2, 2]; r = 0.8 sin(0.5 t), yd(k+1) = 0.6 yd(k) + 0.4 r(k). Facts only.
/**:
  ros__parameters:
    sample_time: 0.01
    seed: 0
    duration: 60.0
    mode: lockstep
    u_min: -2.0
    u_max: 2.0
    safe_command: 0.0
plant_sim:
  ros__parameters:
    model: deadzone
reference_model:
  ros__parameters:
    signal: sin
    amplitude: 0.8
    frequency: 0.5
    model: difference
    a: [0.6]
    b: [0.4]
orchestrator:
  ros__parameters:
    plant: sim
