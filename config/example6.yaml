# Example 6 (not in the paper): Johansson's quadruple tank (IEEE TCST 8(3) 2000, eq 1), a
# 2 x 2 plant, minimum-phase setting P- (core/quadruple_tank.py), from its operating point
# h = (12.4, 12.7, 1.8, 1.4) cm at v = (3.0, 3.0) V; y = (h1, h2) in [0, 20] cm, the pumps
# u = (v1, v2) in [0, 10] V, Ts = 0.1 s. Reference, each level held 200 s: h1 steps +3 cm
# while h2 holds, then h2 -3 cm while h1 holds, then both (back, out again, back), each
# output through its own first-order model of time constant 10 s: yd(k+1) = a yd(k) +
# (1 - a) r(k), a = exp(-Ts / 10 s). Facts only: every learning option at its default,
# eq 4's A and B chosen by the block from the reference (A = a I once the reference has
# moved, B = 0).
/**:
  ros__parameters:
    sample_time: 0.1
    seed: 0
    duration: 1200.0
    mode: lockstep
    u_min: 0.0
    u_max: 10.0
    safe_command: 0.0
    y_min: 0.0            # cm: the 20 cm tanks
    y_max: 20.0
    n_outputs: 2          # (h1, h2): every node, `ros2 run` too, sizes its topics by
    n_inputs: 2           # these; the plant's own sizes must agree (checked at load)
plant_sim:
  ros__parameters:
    model: quadruple_tank
    qt_setting: minimum_phase
reference_model:
  ros__parameters:
    signal: steps         # (h1, h2) pairs in turn
    levels: [12.4, 12.7, 15.4, 12.7, 15.4, 9.7, 12.4, 12.7, 15.4, 9.7, 12.4, 12.7]
    step_period: 200.0
    model: difference
    a: [0.9900498337491681]
    b: [0.009950166250831893]
    yd0: [12.4, 12.7]
orchestrator:
  ros__parameters:
    plant: sim
