# Example 5's rig (config/example5_rig.yaml) as hardware behind a Modbus TCP link: the
# graph runs plant_hw with the modbus driver instead of plant_sim. Rehearse it with the
# rig simulator serving the same register map on this machine:
#   neuro-mrac rig-sim config/example5_modbus.yaml --modbus 127.0.0.1:15020
#   neuro-mrac run config/example5_modbus.yaml
# Realtime at Ts = 4 ms: the learning tracks there in process on seeds 0-9 (as at 3-10 ms);
# whether the graph keeps within 0.5 % deadline misses depends on the host's load
# (doc/hardware.md, Measured). The plant_sim section (the simulator's plant) is the rig's.
/**:
  ros__parameters:
    sample_time: 0.004
    seed: 0
    duration: 30.0
    mode: realtime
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
plant_hw:
  ros__parameters:
    driver: modbus
    modbus_transport: tcp
    modbus_host: 127.0.0.1
    modbus_port: 15020
    modbus_unit: 1
    io_timeout: 0.2         # s per transaction (slower is a device fault)
    watchdog_timeout: 0.2   # s without a valid command: pumps off
    # y: the fill tank's volume (gal), a float32 input register pair
    outputs: ["name=level table=input address=0 type=float32 word_order=big min=-0.5 max=10.5"]
    # u (V): the DC fill pump's voltage in mV (holding register 0, 0-10 V), the AC drain
    # pump on/off (coil 0, on for any negative u); both off is the safe state
    inputs: ["name=dc_pump table=holding address=0 type=uint16 scale=0.001 min=0 max=10 safe=0",
             "name=ac_pump table=coil address=0 on_below=0 safe=off"]
orchestrator:
  ros__parameters:
    plant: hardware
