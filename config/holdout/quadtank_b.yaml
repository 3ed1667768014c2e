# Johansson's quadruple tank (quadruple_tank) at other valve and pump settings: g =
# (0.75, 0.65), k = (3.0, 3.5) cm^3/(V s), minimum phase; its operating point at v = (3,
# 3) V is h = (10.99, 12.92, 1.37, 0.79) cm. Ts = 0.1 s, pumps in [0, 10] V, levels in
# [0, 20] cm. Level pairs (11, 12.9), (13, 12.9), (13, 10.9), (11, 10.9), (12, 13.9),
# (11, 12.9) held 150 s each through a first-order model of time constant 15 s per
# output.
# Holdout (config/holdout/README.md): facts only, committed once, never tuned on.
/**:
  ros__parameters:
    sample_time: 0.1
    seed: 0
    duration: 900.0
    mode: lockstep
    u_min: 0.0
    u_max: 10.0
    safe_command: 0.0
    y_min: 0.0
    y_max: 20.0
plant_sim:
  ros__parameters:
    model: quadruple_tank
    qt_setting: minimum_phase
    qt_gamma: [0.75, 0.65]
    qt_k: [3.0, 3.5]
    qt_h0: [10.99, 12.92, 1.37, 0.79]
reference_model:
  ros__parameters:
    signal: steps
    levels: [11.0, 12.9, 13.0, 12.9, 13.0, 10.9, 11.0, 10.9, 12.0, 13.9, 11.0, 12.9]
    step_period: 150.0
    model: difference
    a: [0.9933555062550344]
    b: [0.006644493744965563]
    yd0: [11.0, 12.9]
orchestrator:
  ros__parameters:
    plant: sim
