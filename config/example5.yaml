# Example 5 (section 5.5): two tanks, eq 34-35, u in [-10, 10] V; volume steps 2, 5, 8, 4,
# 6, 3 gal (5 s each), yd = r.
# Changed from config/paper/: y_min/y_max, the 0-10 gal tank (Remark 2 for y and r).
# Facts only: every learning option at its default. The identifier chooses
# predict_increment from its warm-up (ARX a1 + a2 = 0.99: the volume integrates the pump
# flow); the controller's default Gauss-Newton step does not collapse where eq 35's
# slope is flat (5e-4 gal/V in the dead band, 0.28 on the drain branch).
/**:
  ros__parameters:
    sample_time: 0.001
    seed: 0
    duration: 30.0
    mode: lockstep
    u_min: -10.0
    u_max: 10.0
    safe_command: 0.0
    y_min: 0.0            # gal: the 0-10 gal tank
    y_max: 10.0
plant_sim:
  ros__parameters:
    model: two_tank
    y0: 2.0
reference_model:
  ros__parameters:
    signal: steps
    levels: [2.0, 5.0, 8.0, 4.0, 6.0, 3.0]
    step_period: 5.0
    model: identity
orchestrator:
  ros__parameters:
    plant: sim
