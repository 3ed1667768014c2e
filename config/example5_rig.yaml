# Example 5 against the rig as section 5.5.1 describes it (model two_tank_rig): DC pump
# with a 1 V dead band, AC pump on/off at full power for any negative u, volume held in
# [0, 10] gal, pump-gain noise D1 and level measurement noise D2. The graph this file
# configures is the one pointed at the hardware: same limits, same safe command.
# Volume steps 2, 5, 8, 4, 6, 3 gal (5 s each), yd = r.
# Facts only, as config/example5.yaml (the rate-shrinking stability_check, which lost
# the volume on the rig's dead band, is off by default).
/**:
  ros__parameters:
    sample_time: 0.001
    seed: 0
    duration: 30.0
    mode: lockstep
    u_min: -10.0          # V: any negative u runs the AC (drain) pump at full power
    u_max: 10.0           # V: DC (fill) pump
    safe_command: 0.0     # V: inside the DC dead band and not negative: both pumps off
    y_min: 0.0            # gal: the 0-10 gal tank
    y_max: 10.0
plant_sim:
  ros__parameters:
    model: two_tank_rig
    y0: 2.0
    capacity: 10.0        # gal
    dead_band: 1.0        # V
    noise_input: 0.1      # D1: relative pump-gain noise (std)
    noise_output: 0.002   # D2: level measurement noise (gal, std)
    noise_hold: 0.01      # s: band-limited (each value held 10 ms)
    watchdog_timeout: 0.2 # s without a valid command: pumps off
reference_model:
  ros__parameters:
    signal: steps
    levels: [2.0, 5.0, 8.0, 4.0, 6.0, 3.0]
    step_period: 5.0
    model: identity
orchestrator:
  ros__parameters:
    plant: sim
