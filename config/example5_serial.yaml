# Example 5's rig (config/example5_rig.yaml) as hardware behind a serial line to a DAQ
# board speaking the ASCII line protocol of doc/hardware.md (R -> Y <gal>, U <V> -> OK).
# Rehearse it with the rig simulator on a pty pair:
#   neuro-mrac rig-sim config/example5_serial.yaml --serial pty     # prints /dev/pts/N
#   neuro-mrac run config/example5_serial.yaml -p serial_device:=/dev/pts/N
# Realtime at Ts = 4 ms, as config/example5_modbus.yaml (doc/hardware.md, Measured).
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
    driver: serial
    serial_device: /dev/ttyUSB0   # rig-sim --serial pty prints the device to use instead
    serial_baudrate: 115200
    io_timeout: 0.2               # s per request/response (slower is a device fault)
    watchdog_timeout: 0.2         # s without a valid command: pumps off
    line_terminator: "\\n"
    read_request: "R"             # -> "Y 3.217": the volume in gal
    read_response: "Y {y}"
    write_request: "U {u:.4f}"    # u in V: >= 0 the DC pump, < 0 the AC pump at full power
    write_response: "OK"
orchestrator:
  ros__parameters:
    plant: hardware
