"""The parameter schema of every node: each parameter's default, range and meaning.

``SCHEMA`` is the one source of truth for every parameter. Nodes declare their
ROS parameters from it, ``core.config`` validates a config against it and
``core.params`` reads its sections into typed records; the README's parameter
tables are generated from it. ``SHARED`` holds the values every node reads from
``/**``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from neuro_mrac.errors import UsageError

__all__ = [
    "CONFIG_FACTS", "NODE_NAMES", "PLANT_MODELS", "SCHEMA", "SHARED", "TIMEOUT_MIN_SAMPLES",
    "WARMUP_MIN_SAMPLES", "WINDOW_MIN_SAMPLES", "ConfigError", "Param", "samples_of_seconds",
]


class ConfigError(UsageError, ValueError):
    """A config that cannot run: the message names the file, section and key."""


@dataclass(frozen=True)
class Param:
    """One parameter: default (its type is the parameter's type), meaning and bounds."""

    default: Any
    description: str
    minimum: float | None = None
    maximum: float | None = None
    choices: tuple[str, ...] | None = None
    shared: bool = False  # lives in `/**`: every node that declares it reads the same value
    # "n" (one per plant output) or "r" (one per input): a number means the same for every
    # entry, a list gives one per entry (checked against the plant's sizes at load).
    per_entry: str | None = None
    # May change while the node runs (``ros2 param set``): the block takes the new value
    # from its next sample. Everything else (sizes, taps, Ts, the plant, the topology) is
    # fixed when the node starts, and its ROS parameter is read-only.
    dynamic: bool = False

    @property
    def kind(self) -> type:
        return type(self.default)


def _p(default: Any, description: str, lo: float | None = None, hi: float | None = None,
       choices: tuple[str, ...] | None = None, per_entry: str | None = None,
       dynamic: bool = False) -> Param:
    return Param(default, description, lo, hi, choices, per_entry=per_entry, dynamic=dynamic)


# Values every node may read; one copy in `/**`.
SHARED: dict[str, Param] = {
    "sample_time": Param(1e-3, "sample time Ts in seconds", 1e-5, 10.0, shared=True),
    "seed": Param(0, "seed of every random generator (weights, excitation, disturbance)",
                  0, 2**31 - 1, shared=True),
    "duration": Param(20.0, "length of the experiment in seconds", 0.0, 1e6, shared=True),
    "mode": Param("lockstep", "lockstep: every block waits for its inputs of sample k; "
                  "realtime: the plant samples on its own clock", shared=True,
                  choices=("lockstep", "realtime")),
    "pipelined": Param(False, "the controller learns with the Jacobian of sample k-2 instead "
                       "of k-1, so it never waits for the sensitivity", shared=True),
    "u_min": Param(-1e3, "actuator lower limit (per input: a number, or one per input)",
                   -1e9, 1e9, shared=True, per_entry="r"),
    "u_max": Param(1e3, "actuator upper limit (per input)", -1e9, 1e9, shared=True,
                   per_entry="r"),
    "safe_command": Param(0.0, "command applied when the controller or the link fails "
                          "(per input)", -1e9, 1e9, shared=True, per_entry="r", dynamic=True),
    "y_min": Param(0.0, "expected lower end of the plant output (Remark 2 normalisation "
                   "of y and r when y_max > y_min; equal: not given; per output)", -1e9, 1e9,
                   shared=True, per_entry="n"),
    "y_max": Param(0.0, "expected upper end of the plant output (see y_min; per output)",
                   -1e9, 1e9, shared=True, per_entry="n"),
    "horizon": Param(1, "samples h the controller learns over, through the identifier "
                     "rolled forward with u held (1: eq 11's one step ahead)", 1, 2000,
                     shared=True),
    "input_delay": Param(0, "known dead time in whole samples d: u(k) first reaches "
                         "y(k+1+d)", 0, 1000, shared=True),
    # Every node sizes its topic fields by these (topics.py); a simulated plant's own sizes
    # must agree (core.sizes), and a config of a plant of several outputs or inputs states
    # them here so that `ros2 run ... --params-file` alone starts every node at its size.
    "n_outputs": Param(1, "n, the plant's outputs: y, r, yd, ym, y_hat have n entries",
                       1, 64, shared=True),
    "n_inputs": Param(1, "r, the plant's inputs: u has r entries, dyhat_du is n x r", 1, 64,
                      shared=True),
}

# What a config under config/ (other than config/paper/) may state: facts about the plant
# and the experiment, never a learning option (those stay at their defaults, or are
# chosen from measurements by the blocks themselves: eq 4's A and B, the network sizes,
# taps and warm-up too). None: every key of the section; a section not listed: no key.
CONFIG_FACTS: dict[str, frozenset[str] | None] = {
    "/**": frozenset(("sample_time", "duration", "seed", "mode", "u_min", "u_max",
                      "safe_command", "y_min", "y_max", "input_delay", "n_outputs",
                      "n_inputs")),
    "plant_sim": None,
    "plant_hw": None,          # the device: driver, link, register map, safe state
    "reference_model": None,
    "orchestrator": None,
}


def samples_of_seconds(seconds: float, sample_time: float, floor: int) -> int:
    """``seconds`` as whole samples of ``sample_time``, at least ``floor`` (0 stays 0).

    Durations of the learning blocks are given in seconds sized for 1 ms sampling;
    the floor keeps them meaningful at a slow sample time (0.2 s at Ts = 1 s is no
    sample at all).
    """
    if seconds <= 0.0:
        return 0
    return max(int(floor), int(round(seconds / sample_time)))


# Floors (in samples) of the learning blocks' durations given in seconds.
WARMUP_MIN_SAMPLES = 200
TIMEOUT_MIN_SAMPLES = 200
WINDOW_MIN_SAMPLES = 100

PLANT_MODELS = ("example1", "example2", "example3", "lti", "two_tank", "two_tank_noisy",
                "two_tank_rig", "tank", "oscillator", "deadzone", "gain_drop", "delay",
                "decoupled", "quadruple_tank", "nonmonotonic")

_NETWORK_NORMALISATION = {
    "y_offset": _p(0.0, "plant output normalisation offset (Remark 2; per output)", -1e9, 1e9,
                   per_entry="n"),
    "y_scale": _p(1.0, "plant output normalisation scale (Remark 2; per output)", 1e-12, 1e9,
                  per_entry="n"),
    "u_offset": _p(0.0, "command normalisation offset (Remark 2; per input)", -1e9, 1e9,
                   per_entry="r"),
    "u_scale": _p(1.0, "command normalisation scale (Remark 2; per input)", 1e-12, 1e9,
                  per_entry="r"),
    "init_scale": _p(1.0, "initial weights uniform in +-init_scale/sqrt(fan_in)", 0.0, 100.0),
}

# Robustness options of the learning blocks. Each is off in config/paper/ (the paper's
# scheme as printed) and on by default, with defaults that track every example.
_ROBUST_COMMON = {
    "u_normalisation": _p("auto", "Remark 2 for the command: actuator (u_offset, u_scale = "
                          "centre and half-width of [u_min, u_max]), manual (u_offset, u_scale "
                          "as given), auto (actuator when the range is narrower than the "
                          "default +-1e3, i.e. an actuator range was given; else manual)",
                          choices=("auto", "actuator", "manual")),
    "rate_normalisation": _p(True, "NLMS step: the eq 8 rate is divided by "
                             "2 (rate_delta + |d out/d w|^2 g^2), g the output gain, so "
                             "learning_rate / rate_a0 is the fraction of the error corrected "
                             "per step whatever the signal scales"),
    "weight_limit": _p(1e4, "divergence guard: a non-finite weight vector, or one of norm "
                       "above this, is a failure (0 disables)", 0.0, 1e300),
}

# What every plant node (plant_sim, plant_hw) reads besides the shared values.
_PLANT_CONTRACT = {
    "autostart": _p(False, "lockstep: start publishing y(0) once every link of this node "
                    "matched, without waiting for graph/start (for ros2 run)"),
    "watchdog_timeout": _p(0.5, "seconds without a valid command before the plant "
                           "applies safe_command until commands return (realtime: "
                           "steps with it; lockstep: holds it as the applied command "
                           "and reports it; 0 disables)", 0.0, 1e3, dynamic=True),
}

SCHEMA: dict[str, dict[str, Param]] = {
    "plant_sim": {
        "model": _p("example1", "built-in plant (" + ", ".join(PLANT_MODELS) + ") or a user "
                    "plant 'package.module:Class'"),
        "y0": _p(0.0, "initial output y(0) (per output)", -1e9, 1e9, per_entry="n"),
        "disturbance_amplitude": _p(0.0, "example3: D ~ U(-a, a) added to y(k+1)", 0.0, 1e9),
        "disturbance_period": _p(3.0, "example3: seconds between redraws of D", 1e-6, 1e9),
        "lti_num": _p([2.0, 0.0], "lti: numerator of G(s), highest power first"),
        "lti_den": _p([1.0, 0.0, -1.0], "lti: denominator of G(s), highest power first"),
        "noise_input": _p(0.0, "two_tank_noisy: std of D1, the relative pump-gain noise (eq 37)",
                          0.0, 10.0),
        "noise_output": _p(0.0, "two_tank_noisy: std of D2, additive level noise (eq 37)",
                           0.0, 1e3),
        "noise_hold": _p(0.01, "band-limited noise: seconds each noise value is held",
                         1e-6, 1e3),
        "capacity": _p(10.0, "two_tank_rig: fill-tank capacity (gallons)", 1e-6, 1e9),
        "dead_band": _p(1.0, "two_tank_rig: DC pump dead band (V)", 0.0, 10.0),
        "channels": _p(2, "decoupled: N, the outputs and inputs (N copies of y(k+1) = "
                       "0.9 y(k) + 0.1 u(k))", 1, 64),
        "coupling": _p(0.0, "decoupled: c, each copy also gets c times the mean of the other "
                       "inputs", -1.0, 1.0),
        "qt_setting": _p("minimum_phase", "quadruple_tank: Johansson's setting, giving the "
                         "valves, pump gains and initial levels (minimum_phase: P-, "
                         "nonminimum_phase: P+)", choices=("minimum_phase", "nonminimum_phase")),
        "qt_gamma": _p([], "quadruple_tank: valve fractions g1, g2 in [0, 1] (empty: the "
                       "setting's)"),
        "qt_k": _p([], "quadruple_tank: pump gains k1, k2 in cm^3/(V s), > 0 (empty: the "
                   "setting's)"),
        "qt_h0": _p([], "quadruple_tank: initial levels h1..h4 in cm, in [0, 20] (empty: the "
                    "setting's operating point)"),
        "qt_substeps": _p(4, "quadruple_tank: RK4 steps per sample", 1, 10000),
        **_PLANT_CONTRACT,
        **{k: SHARED[k] for k in ("sample_time", "seed", "duration", "mode", "u_min", "u_max",
                                  "safe_command", "input_delay")},
    },
    "plant_hw": {
        "driver": _p("modbus", "device driver: modbus, serial (built in) or a user driver "
                     "'package.module:Class' (doc/hardware.md)"),
        "io_timeout": _p(0.05, "seconds one device transaction (read or write) may take before "
                         "it is a fault", 1e-4, 60.0),
        "reconnect_retries": _p(0, "reconnect policy: reconnect attempts after a device fault "
                                "before the run fails (0: the first fault fails it)", 0, 1000),
        "reconnect_backoff": _p(0.1, "reconnect policy: seconds before the first attempt, "
                                "doubled after each failed one", 0.0, 60.0),
        "max_missed_samples": _p(0, "reconnect policy: consecutive samples with a device "
                                 "fault (a failed read or write) tolerated (each publishes the "
                                 "last reading, u_applied = safe_command) before the run fails",
                                 0, 10**6),
        "modbus_transport": _p("tcp", "modbus: tcp (modbus_host, modbus_port) or rtu "
                               "(serial_device, serial_baudrate)", choices=("tcp", "rtu")),
        "modbus_host": _p("127.0.0.1", "modbus tcp: the device's address"),
        "modbus_port": _p(502, "modbus tcp: the device's port", 1, 65535),
        "modbus_unit": _p(1, "modbus: device (unit) id of an entry without unit=", 0, 247),
        "outputs": _p([""], "modbus: register map of y, one 'key=value ...' entry per output "
                      "(table=input|holding address type=int16|uint16|int32|uint32|float32 "
                      "word_order scale offset unit min max)"),
        "inputs": _p([""], "modbus: register map of u, one entry per actuator (table=holding "
                     "as outputs, or table=coil with on_below|on_above; safe= required)"),
        "serial_device": _p("/dev/ttyUSB0", "serial, modbus rtu: the serial port"),
        "serial_baudrate": _p(115200, "serial, modbus rtu: baud rate", 50, 10**7),
        "line_terminator": _p("\\n", "serial: end of every line (escapes such as \\n, \\r\\n)"),
        "read_request": _p("R", "serial: the line that asks for y"),
        "read_response": _p("Y {y}", "serial: the answer's format, {y} (or {y0}, {y1}, ...) a "
                            "number"),
        "write_request": _p("U {u:.4f}", "serial: the line that sets u ({u} or {u0}, ...; "
                            "Python format spec)"),
        "write_response": _p("OK", "serial: the acknowledgement of a write"),
        "driver_args": _p([""], "a user driver's own settings, 'key=value' strings "
                          "(neuro_mrac.hardware.driver.parse_fields)"),
        **_PLANT_CONTRACT,
        **{k: SHARED[k] for k in ("sample_time", "seed", "duration", "mode", "u_min", "u_max",
                                  "safe_command")},
    },
    "reference_model": {
        "signal": _p("sin", "reference input r(t)", choices=("sin", "example3", "example4",
                                                             "steps")),
        "amplitude": _p(1.0, "sin: amplitude of r", -1e9, 1e9),
        "frequency": _p(1.0, "sin: angular frequency of r (rad/s)", 0.0, 1e9),
        "levels": _p([1.0], "steps: levels r takes in turn (n outputs: n-vectors one after "
                     "the other, level j of output i at index j n + i)"),
        "step_period": _p(2.0, "steps: seconds each level is held", 1e-6, 1e9),
        "model": _p("difference", "reference model: difference (eq 19/20, optionally switching),"
                    " static_sin (yd = gain sin r, eq 28/32), identity (yd = r), state_space "
                    "(eq 6)", choices=("difference", "static_sin", "identity", "state_space")),
        "a": _p([0.2, 0.2], "difference: yd(k+1) = sum a_i yd(k-i) + sum b_i r(k-i)"),
        "b": _p([1.0], "difference: input coefficients b_0, b_1, ..."),
        "switch_time": _p(-1.0, "difference: from this time on use a_after/b_after "
                          "(negative: never)", -1.0, 1e9),
        "a_after": _p([0.5], "difference: output coefficients after switch_time"),
        "b_after": _p([0.5], "difference: input coefficients after switch_time"),
        "gain": _p(1.0, "static_sin: yd = gain sin(r)", -1e9, 1e9),
        "ss_A": _p([0.5], "state_space: A (n x n, row-major)"),
        "ss_B": _p([0.5], "state_space: B (n x 1)"),
        "ss_C": _p([1.0], "state_space: C (1 x n)"),
        "yd0": _p(0.0, "difference: the model rests at yd0 at k = 0 (per output)", -1e9, 1e9,
                  per_entry="n"),
        **{k: SHARED[k] for k in ("sample_time", "duration", "mode")},
    },
    "augmented_output": {
        "A": _p([], "eq 4: A (n x n, row-major; one number a: a I); roots of z^2 - A z - B "
                "inside the unit disc (empty: chosen by the block, a I with a the reference "
                "model's slowest pole, at least 0.6, measured from r and yd; core.defaults)"),
        "B": _p([], "eq 4: B (n x n, row-major; one number b: b I; empty: 0)"),
        **{k: SHARED[k] for k in ("sample_time", "mode")},
    },
    "identifier": {
        "hidden": _p(5, "hidden tanh units of NNI (per network)", 1, 1000),
        "networks": _p("per_output", "n outputs (n > 1): per_output = n single-output "
                       "networks of `hidden` units on the same regressor, each learning from "
                       "its own output's error; shared = one network with n outputs "
                       "(doc/results.md, Example 6, measures both)",
                       choices=("per_output", "shared")),
        "y_taps": _p(3, "past outputs in the regressor: y(k) .. y(k-y_taps+1)", 1, 100),
        "u_taps": _p(2, "past commands in the regressor: u(k) .. u(k-u_taps+1)", 1, 100),
        "learning_rate": _p(0.1, "alpha_i of eq 8, paper 0.002 (with rate_normalisation: "
                            "the NLMS step size, stable in (0, 2))", 0.0, 100.0, dynamic=True),
        "momentum": _p(0.01, "gamma_i of eq 8", 0.0, 0.999, dynamic=True),
        **_NETWORK_NORMALISATION,
        **_ROBUST_COMMON,
        "init_output_scale": _p(1.0, "initial output-layer weights multiplied by this",
                                0.0, 100.0),
        "rate_delta": _p(0.1, "rate_normalisation: regulariser delta of the NLMS step",
                         1e-12, 1e9),
        "predict_increment": _p(False, "skip connection: y_hat(k+1) = y(k) + increment_scale"
                                " NNI(x), NNI trained on the increment normalised by "
                                "increment_scale (for integrating plants such as eq 34, whose"
                                " u-dependent part is a small fraction of y)"),
        "increment_scale": _p(1.0, "predict_increment: scale of y(k+1) - y(k) (e.g. its largest"
                              " magnitude per sample)", 1e-12, 1e9),
        "increment_detection": _p(True, "choose predict_increment from the first 100 samples "
                                  "(the warm-up's): on, with increment_scale the largest "
                                  "|y(k+1) - y(k)| seen, when a least-squares ARX(2, 2) fit's "
                                  "a1 + a2 >= 0.8 (a pole near or past 1: the plant "
                                  "integrates, is slow or unstable); logged"),
        **{k: SHARED[k] for k in ("sample_time", "seed", "mode", "u_min", "u_max", "y_min",
                                  "y_max", "input_delay")},
    },
    "sensitivity": {
        "gate_error_ratio": _p(0.5, "Jacobian sanity (section 2.6): publish J = 0 until the "
                               "identifier's one-step error, tracked from the weights payload,"
                               " is below this fraction of the output's own change "
                               "(RMS over gate_window); latched open once passed (0: off)",
                               0.0, 1e3),
        "gate_window": _p(100, "samples of the RMS the gate compares", 1, 10**7),
        "gate_timeout": _p(2.0, "seconds after which the gate opens regardless, at least "
                           "TIMEOUT_MIN_SAMPLES samples (must equal the controller's "
                           "warmup_max, checked at load; 0: never)", 0.0, 1e6),
        **{k: SHARED[k] for k in ("sample_time", "mode", "input_delay", "horizon")},
    },
    "controller": {
        "hidden": _p(8, "hidden tanh units of NNC", 1, 1000),
        "y_taps": _p(2, "past outputs in the regressor: y(k) ..", 1, 100),
        "u_taps": _p(2, "past commands in the regressor: u(k-1) ..", 0, 100),
        "r_taps": _p(2, "reference inputs in the regressor: r(k) ..", 0, 100),
        "rate_a0": _p(0.3, "alpha_c = rate_a0 exp(rate_a1 |e(k)|), paper 3e-4 (with "
                      "rate_normalisation: the NLMS step size)", 0.0, 100.0, dynamic=True),
        "rate_a1": _p(0.3, "alpha_c = rate_a0 exp(rate_a1 |e(k)|)", 0.0, 100.0, dynamic=True),
        "momentum": _p(0.01, "gamma_c of eq 8", 0.0, 0.999, dynamic=True),
        "warmup": _p(0.2, "seconds of random excitation before NNC is switched in (Remark 1)"
                     ", at least WARMUP_MIN_SAMPLES samples", 0.0, 1e6),
        "excitation": _p("uniform", "warm-up excitation: uniform (new value every hold) or "
                         "prbs (+-amplitude)", choices=("uniform", "prbs")),
        "excitation_amplitude": _p(1.0, "warm-up excitation amplitude around "
                                   "excitation_center (per input)", 0.0, 1e9, per_entry="r"),
        "excitation_center": _p(0.0, "warm-up excitation centre (0 with u normalised from the "
                                "actuator range: the range's centre; per input)", -1e9, 1e9,
                                per_entry="r"),
        "excitation_hold": _p(1, "samples each excitation value is held", 1, 1000000),
        "r_offset": _p(0.0, "reference normalisation offset (Remark 2; per output)", -1e9, 1e9,
                       per_entry="n"),
        "r_scale": _p(1.0, "reference normalisation scale (Remark 2; per output)", 1e-12, 1e9,
                      per_entry="n"),
        **_NETWORK_NORMALISATION,
        **_ROBUST_COMMON,
        "init_output_scale": _p(0.0, "initial output-layer weights multiplied by this (0: "
                                "NNC starts at u = u_offset, no random kick at switch-in)",
                                0.0, 100.0),
        "rate_delta": _p(1e-3, "rate_normalisation: regulariser delta of the NLMS step",
                         1e-12, 1e9),
        "rate_max": _p(1.0, "rate_normalisation: cap on rate_a0 exp(rate_a1 |e|)", 0.0, 100.0,
                       dynamic=True),
        "excitation_range_fraction": _p(0.5, "warm-up amplitude = this fraction of the "
                                        "actuator half-range (u_max - u_min)/2, clipped to "
                                        "the range (0: use excitation_amplitude)", 0.0, 1.0),
        "warmup_max": _p(2.0, "Jacobian sanity: keep exciting past warmup until J(k-1) is "
                         "non-zero with a consistent sign, for at most this many seconds, "
                         "at least TIMEOUT_MIN_SAMPLES samples (0: no extension)", 0.0, 1e6),
        "jacobian_window": _p(0.1, "seconds of the running means of J and |J| behind the "
                              "sign check and the floor, at least WINDOW_MIN_SAMPLES samples",
                              1e-6, 1e6),
        "limit_reexcite": _p(2.0, "seconds (at least WARMUP_MIN_SAMPLES samples) NNC's command "
                             "may sit at an actuator limit before the loop returns to the "
                             "warm-up to re-identify the plant (0: never); logged", 0.0, 1e6),
        "feedback_detection": _p(True, "choose NNC's initial feedback paths from the first "
                                 "100 samples (the warm-up's): when a least-squares ARX(2, 2) "
                                 "fit of y on u has a spectral radius >= 1 (an unstable plant),"
                                 " NNC's first-layer weights on its y and u taps start 0.1 "
                                 "times as large; logged"),
        "branch_keeping": _p(False, "keep each input's command on the branch of the input map "
                             "around its operating point where the identified gain keeps "
                             "its learned sign (core.branch: running means of J per "
                             "twentieth of the actuator range; an edge of it counts as a "
                             "limit); logged when it narrows. Off: on the shipped plants it "
                             "narrowed only the linear oscillator's range (doc/results.md)"),
        "jacobian_consistency": _p(0.9, "switch-in needs |mean J| >= this * mean |J|",
                                   0.0, 1.0),
        "jacobian_floor": _p(0.1, "after switch-in J is replaced by sign * max(sign J, floor *"
                             " |mean J at switch-in|), sign = the sign of the running mean "
                             "of J (0: J used as given)", 0.0, 1e3),
        "jacobian_floor_window": _p(0.0, "when > 0: the floor's reference magnitude and the "
                                    "sign are running means of |J| and J over this many "
                                    "seconds (a plain mean from the first non-zero J until "
                                    "the window is full) instead of the switch-in means "
                                    "(0: switch-in)", 0.0, 1e6),
        "step_rule": _p("gauss_newton", "gradient: eq 8 with the eq 11 gradient -2 eps J; "
                        "gauss_newton: NNC's output at x_c(k-1) is moved (one unit NLMS step)"
                        " toward u(k-1) + alpha_c eps(k) / J(k-1), |J| floored at "
                        "jacobian_min with its sign kept, clipped to [u_min, u_max]",
                        choices=("gradient", "gauss_newton")),
        "jacobian_min": _p(0.0, "gauss_newton: floor on |J| (output units per command unit)",
                           0.0, 1e9),
        "horizon_free": _p("linear", "horizon > 1: the free response (y with u(k-1) held) "
                           "the held move is taken against: linear = an ARX(2, 2) in "
                           "increment form fitted online by RLS to y and u, run from the "
                           "measured y(k) (core.free_response); identifier = NNI rolled "
                           "forward on its own predictions, corrected by its one-step error",
                           choices=("linear", "identifier")),
        "updates_per_sample": _p(1, "controller steps per plant sample (a controller "
                                 "sampled this many times faster than y, Example 1: 10): "
                                 "y, r, ym and J hold over the sample, so each step is one "
                                 "learning step on eps(k) with J(k-1) at x_c(k-1), redone "
                                 "at the updated weights; the plant gets the command of the "
                                 "last one, u(k)", 1, 1000),
        "anti_windup": _p(True, "skip a learning step that would push NNC's output further "
                          "past the actuator limit u(k-1) was clipped at"),
        "adaptation_dead_zone": _p(0.0, "a stated dead zone of adaptation: no learning step "
                                   "of NNC while every output's |eps(k)| = |ym(k) - y(k)| "
                                   "is within this (y's units, per output; an output within "
                                   "it is learned from as eps = 0); > 0 wins over "
                                   "noise_detection (0: as noise_detection chooses)",
                                   0.0, 1e9, per_entry="n"),
        "noise_detection": _p(True, "choose the dead zone of adaptation from the noise the "
                              "loop shows after switch-in (core.noise): least-squares "
                              "ARX(2, 2) fits of y on u over 5 windows of 200 samples; an "
                              "output whose smallest residual is 1e-6 of its scale or more "
                              "and at least 0.2 of eps's RMS (median) is noisy, its zone "
                              "the median of the windows' largest "
                              "residuals (of the last 100 windows from then on); none where no "
                              "noise is seen; logged"),
        "stability_check": _p(False, "a heuristic, not in the paper (eq 13-15 prescribe no "
                              "rate rule): when |e| grew (e(k)^2 > e(k-1)^2) with |e(k)| "
                              "above stability_dead_zone, the rate is multiplied by "
                              "stability_shrink; it recovers by stability_recover per sample "
                              "|e| did not grow (off by default: on every config of config/ "
                              "and config/suite/ it only slowed learning, doc/results.md; "
                              "eq 15 itself is reported in controller/status)"),
        "stability_dead_zone": _p(0.01, "|e| (in y_scale units) below which Delta V > 0 is "
                                  "not counted", 0.0, 1e9),
        "stability_shrink": _p(0.8, "rate factor applied when the check fails", 0.0, 1.0),
        "stability_recover": _p(0.02, "fraction of the gap to 1 the rate factor recovers per "
                                "passing sample", 0.0, 1.0),
        "stability_min_factor": _p(0.1, "lowest rate factor (0: learning may pause)",
                                   0.0, 1.0),
        **{k: SHARED[k] for k in ("sample_time", "seed", "mode", "pipelined", "u_min", "u_max",
                                  "safe_command", "y_min", "y_max", "input_delay", "horizon")},
    },
    "orchestrator": {
        "plant": _p("sim", "sim: start plant_sim; hardware: start plant_hw (its driver in the "
                    "plant_hw section); external: wait for a plant that honours the plant "
                    "topics", choices=("sim", "hardware", "external")),
        "record": _p(True, "record every run to a bag"),
        "bag_dir": _p("bags", "directory the bags are written under"),
        "ready_timeout": _p(20.0, "seconds the start-up handshake may go without progress "
                            "(a node reporting, a link matching) before the run fails; "
                            "3 times this in all",
                            0.1, 1e4),
        "stall_timeout": _p(5.0, "seconds a lockstep run may make no progress", 0.1, 1e4),
        "deadline_miss_budget": _p(0.01, "realtime: a run with more deadline misses than "
                                   "this fraction of its samples is not ok", 0.0, 1.0,
                                   dynamic=True),
        "rosout": _p(True, "the nodes' log lines also go to /rosout (rate-limited); false "
                     "starts every node with --disable-rosout-logs"),
        "discovery": _p("localhost", "DDS discovery of every node it starts: localhost (this "
                         "host only, so nothing elsewhere on the network can command "
                         "the plant) or subnet (e.g. a plant on another host)",
                         choices=("localhost", "subnet")),
        "static_peers": _p("", "ROS_STATIC_PEERS for the nodes it starts: ';'-separated "
                           "addresses of hosts to discover (e.g. the plant's), also "
                           "with discovery: localhost; empty: none"),
        **{k: SHARED[k] for k in ("sample_time", "seed", "duration", "mode", "pipelined")},
    },
}
NODE_NAMES = tuple(n for n in SCHEMA if n != "orchestrator")
