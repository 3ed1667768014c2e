# Example 6 (config/example6.yaml: Johansson's quadruple tank, P-, Ts = 0.1 s) as hardware
# behind a Modbus TCP link: the graph runs plant_hw with the modbus driver instead of
# plant_sim, n = 2 levels read, r = 2 pumps written. Rehearse it with the rig simulator
# serving the same register map on this machine, faster than real time (a 1200 s
# experiment at 10x: 2 minutes, each sample as at 1x):
#   neuro-mrac rig-sim config/example6_modbus.yaml --modbus 127.0.0.1:15021 --speedup 10
#   neuro-mrac run config/example6_modbus.yaml --speedup 10
# The plant_sim section (the simulator's plant) is Example 6's; every learning option at
# its default, as there.
/**:
  ros__parameters:
    sample_time: 0.1
    seed: 0
    duration: 1200.0
    mode: realtime
    u_min: 0.0            # V: the pumps
    u_max: 10.0
    safe_command: 0.0     # V: both pumps off
    y_min: 0.0            # cm: the 20 cm tanks
    y_max: 20.0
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
plant_hw:
  ros__parameters:
    driver: modbus
    modbus_transport: tcp
    modbus_host: 127.0.0.1
    modbus_port: 15021
    modbus_unit: 1
    io_timeout: 0.2         # s per transaction (slower is a device fault)
    # y: the levels h1, h2 of the two lower tanks (cm), float32 input register pairs
    outputs: ["name=h1 table=input address=0 type=float32 word_order=big min=-0.5 max=20.5 index=0",
              "name=h2 table=input address=2 type=float32 word_order=big min=-0.5 max=20.5 index=1"]
    # u (V): the pumps' voltages in mV (holding registers 0 and 1, 0-10 V); both off is safe
    inputs: ["name=pump1 table=holding address=0 type=uint16 scale=0.001 min=0 max=10 safe=0 index=0",
             "name=pump2 table=holding address=1 type=uint16 scale=0.001 min=0 max=10 safe=0 index=1"]
orchestrator:
  ros__parameters:
    plant: hardware
