# The oscillator sampled at 10 ms: evidence, not part of the suite (doc/results.md).
# G(s) = 4 / (s^2 + 0.4 s + 4), zero-order hold at 10 ms; r = sin(0.5 t),
# yd(k+1) = 0.9 yd(k) + 0.1 r(k); u in [-5, 5]. Facts only. At 10 ms the one-step gain
# dy(k+1)/du(k) is 2.0e-4 and the ZOH sampling zero sits at z = -0.9987: the one-step
# inverse the scheme learns rings: no seed of 0-9 gives a smooth command (3/10 come
# within 5 % of yd's range at 60 s, u TV up to 418 /s).
/**:
  ros__parameters:
    sample_time: 0.01
    seed: 0
    duration: 60.0
    mode: lockstep
    u_min: -5.0
    u_max: 5.0
    safe_command: 0.0
plant_sim:
  ros__parameters:
    model: oscillator
reference_model:
  ros__parameters:
    signal: sin
    amplitude: 1.0
    frequency: 0.5
    model: difference
    a: [0.9]
    b: [0.1]
orchestrator:
  ros__parameters:
    plant: sim
