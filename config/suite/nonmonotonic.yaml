# An input map that is not monotonic: y(k+1) = 0.95 y(k) + 0.05 sin u(k), u in [-4, 4]
# (core/input_maps.py). The gain 0.05 cos u changes sign at u = -pi/2 and +pi/2, and at
# either limit the map gives the opposite of its middle (sin 4 = -0.76). Slow: a 2 s
# time constant at Ts = 0.1 s. y in [-1, 1] (sin u's reach at rest); r = 0.6 sin(0.05 t)
# through a first-order model of time constant 2 s, yd(k+1) = a yd(k) + (1 - a) r(k),
# a = exp(-Ts / 2 s). Facts only.
/**:
  ros__parameters:
    sample_time: 0.1
    seed: 0
    duration: 600.0
    mode: lockstep
    u_min: -4.0
    u_max: 4.0
    safe_command: 0.0
    y_min: -1.0
    y_max: 1.0
plant_sim:
  ros__parameters:
    model: nonmonotonic
reference_model:
  ros__parameters:
    signal: sin
    amplitude: 0.6
    frequency: 0.05
    model: difference
    a: [0.951229424500714]
    b: [0.048770575499285984]
orchestrator:
  ros__parameters:
    plant: sim
