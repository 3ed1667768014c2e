# One tank of a quadruple-tank rig (Torricelli): A dh/dt = k u - a sqrt(2 g h),
# A = 28 cm^2, a = 0.071 cm^2, k = 3.33 cm^3/(V s); h in [0, 20] cm, pump u in [0, 10] V
# (it only fills; the outlet drains). Level steps 8, 12, 6, 14 cm every 150 s through
# yd(k+1) = 0.98 yd(k) + 0.02 r(k). Facts only: every learning option at its default.
/**:
  ros__parameters:
    sample_time: 0.1
    seed: 0
    duration: 600.0
    mode: lockstep
    u_min: 0.0
    u_max: 10.0
    safe_command: 0.0
    y_min: 0.0
    y_max: 20.0
plant_sim:
  ros__parameters:
    model: tank
    y0: 5.0
reference_model:
  ros__parameters:
    signal: steps
    levels: [8.0, 12.0, 6.0, 14.0]
    step_period: 150.0
    model: difference
    a: [0.98]
    b: [0.02]
orchestrator:
  ros__parameters:
    plant: sim
