# Example 6 with dead time (not in the paper): the quadruple tank of config/example6.yaml
# (P-, from its operating point, the same reference) whose pumps act
# one sample late: a transport delay of 0.1 s between the command and the pumps
# (core/quadruple_tank.py: u(k) drives the tanks over [k+1, k+2); before the start the
# pumps ran at v0). Stated as the fact input_delay: 1, which the blocks use: the
# identifier's regressor holds u(k) .. u(k-2) and predicts y(k+2), the controller pairs
# eps(k) with J(k-2) and x_c(k-2). Facts only: every learning option at its default.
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
    input_delay: 1        # samples: the pumps act 0.1 s after the command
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
