# Example 2 (section 5.2). Plant eq 23; Example 1's reference (not printed for Example 2);
# u in [-10, 10]. Facts only: every learning
# option at its default (NLMS steps instead of the printed plain-gradient rates).
/**:
  ros__parameters:
    sample_time: 0.001
    seed: 0
    duration: 15.0
    mode: lockstep
    u_min: -10.0
    u_max: 10.0
    safe_command: 0.0
plant_sim:
  ros__parameters:
    model: example2
reference_model:
  ros__parameters:
    # Not printed for Example 2: Example 1's reference and reference model.
    signal: sin
    amplitude: 1.0
    frequency: 1.0
    model: difference
    a: [0.2, 0.2]
    b: [1.0]
    switch_time: 8.0
    a_after: [0.5]
    b_after: [0.5]
orchestrator:
  ros__parameters:
    plant: sim
