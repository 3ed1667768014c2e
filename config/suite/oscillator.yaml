# A lightly damped plant G(s) = 4 / (s^2 + 0.4 s + 4), zero-order hold, sampled at 0.1 s;
# r = sin(0.5 t); u in [-5, 5]. Facts only.
# Sample time 0.1 s, not 10 ms: at 10 ms the one-step gain dy(k+1)/du(k) is 2.0e-4 and the
# ZOH sampling zero sits at z = -0.9987, so the one-step inverse the scheme learns rings
# (config/suite/evidence/oscillator_10ms.yaml: 0 of 10 seeds track). At 0.1 s the gain is
# 0.0197 (zero at -0.987). The reference model is the 10 ms one, yd(k+1) = 0.9 yd(k) +
# 0.1 r(k), at the new sample time: the same time constant (0.095 s), a = 0.9^10 = 0.3487.
# 600 s: 6000 samples (at 60 s, 600 samples, the identifier has not learned the plant).
/**:
  ros__parameters:
    sample_time: 0.1
    seed: 0
    duration: 600.0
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
    a: [0.3487]
    b: [0.6513]
orchestrator:
  ros__parameters:
    plant: sim
