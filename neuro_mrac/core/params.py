"""Typed, frozen parameter records of the core blocks, one per node section.

Each record's fields are exactly its section's keys in ``core.schema.SCHEMA``,
typed as SCHEMA types them (a list parameter as a tuple). A record has no
defaults of its own: ``of(section)`` takes a resolved section, as
``core.config.resolve`` or ``Config.params`` return it, whose defaults came
from SCHEMA, the one place they are written. The meaning and range of every
field is its SCHEMA entry (also in the README's parameter tables).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar, TypeVar

from neuro_mrac.core.schema import SCHEMA, ConfigError

__all__ = [
    "AugmentedParams", "ControllerParams", "Entries", "IdentifierParams", "PlantParams",
    "ReferenceParams", "SectionParams", "SensitivityParams",
]

S = TypeVar("S", bound="SectionParams")
# A per-entry parameter (``Param.per_entry``): a number for every entry, or one per entry.
Entries = float | tuple[float, ...]


@dataclass(frozen=True)
class SectionParams:
    """A resolved node section as a typed record (the base of every record here)."""

    SECTION: ClassVar[str]

    @classmethod
    def of(cls: type[S], params: Mapping[str, Any]) -> S:
        """The record of a resolved section: every key of the section, no other.

        Raises
        ------
        ConfigError
            A key of the section is missing (the section was not resolved) or an
            unknown key is present.
        """
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in params]
        if missing:
            raise ConfigError(f"{cls.SECTION}: no value for '{missing[0]}' (a section is "
                              "resolved first: core.config.resolve)")
        unknown = sorted(set(params) - set(names))
        if unknown:
            raise ConfigError(f"{cls.SECTION}: unknown parameter '{unknown[0]}'")
        return cls(**{n: tuple(params[n]) if isinstance(params[n], list) else params[n]
                      for n in names})

    def retuned(self: S, changes: Mapping[str, Any]) -> S:
        """A copy with new values of the section's dynamic parameters (``Param.dynamic``).

        What a running block takes from ``ros2 param set``; the values were checked
        against SCHEMA by the caller.

        Raises
        ------
        ConfigError
            A parameter that is not dynamic (fixed when the block is built).
        """
        fixed = sorted(k for k in changes if not SCHEMA[self.SECTION][k].dynamic)
        if fixed:
            raise ConfigError(f"{self.SECTION}: '{fixed[0]}' is fixed when the block is built")
        return replace(self, **{k: tuple(v) if isinstance(v, list) else v
                                for k, v in changes.items()})


@dataclass(frozen=True)
class PlantParams(SectionParams):
    """The ``plant_sim`` section: a built-in plant of section 5 and the plant contract.

    Attributes
    ----------
    model : str
        A name of ``core.schema.PLANT_MODELS`` or a user plant ``package.module:Class``.
    y0 : float
        The initial output y(0).
    disturbance_amplitude, disturbance_period : float
        Example 3's D ~ U(-a, a), redrawn every period seconds (eq 25).
    lti_num, lti_den : tuple of float
        ``lti``: G(s), highest power first (Example 4: 2s / (s^2 - 1)), ZOH at Ts.
    noise_input, noise_output, noise_hold : float
        The stds of D1 and D2 of eq 37-38 and how long each value is held.
    capacity, dead_band : float
        ``two_tank_rig``: the fill tank and the DC pump's dead band (section 5.5.1).
    channels, coupling : int, float
        ``decoupled``: N outputs and inputs, and the weak coupling between them.
    qt_setting, qt_gamma, qt_k, qt_h0, qt_substeps
        ``quadruple_tank``: Johansson's setting and its overrides, the RK4 sub-steps
        (``core.quadruple_tank``).
    autostart, watchdog_timeout
        The plant contract (doc/plant_contract.md).
    sample_time, seed, duration, mode, u_min, u_max, safe_command, input_delay
        Shared values (``/**``).
    """

    SECTION: ClassVar[str] = "plant_sim"

    model: str
    y0: Entries
    disturbance_amplitude: float
    disturbance_period: float
    lti_num: tuple[float, ...]
    lti_den: tuple[float, ...]
    noise_input: float
    noise_output: float
    noise_hold: float
    capacity: float
    dead_band: float
    channels: int
    coupling: float
    qt_setting: str
    qt_gamma: tuple[float, ...]
    qt_k: tuple[float, ...]
    qt_h0: tuple[float, ...]
    qt_substeps: int
    autostart: bool
    watchdog_timeout: float
    sample_time: float
    seed: int
    duration: float
    mode: str
    u_min: Entries
    u_max: Entries
    safe_command: Entries
    input_delay: int


@dataclass(frozen=True)
class ReferenceParams(SectionParams):
    """The ``reference_model`` section: r(t) and the model giving yd.

    Attributes
    ----------
    signal : str
        r(t): ``sin`` (Examples 1-2), ``example3`` (eq 27), ``example4`` (eq 31), ``steps``.
    amplitude, frequency : float
        ``sin``: r = amplitude sin(frequency t).
    levels, step_period
        ``steps``: the levels r takes in turn, each for step_period seconds (Example 5).
    model : str
        ``difference`` (eq 19-20), ``static_sin`` (eq 28, 32), ``identity`` (Example 5),
        ``state_space`` (eq 6).
    a, b, switch_time, a_after, b_after
        ``difference``: yd(k+1) = sum a_i yd(k-i) + sum b_j r(k-j), the coefficients
        switching at switch_time (eq 19 before, eq 20 after).
    gain : float
        ``static_sin``: yd = gain sin(r).
    ss_A, ss_B, ss_C : tuple of float
        ``state_space``: eq 6's A (n x n, row-major), B, C.
    yd0 : float or tuple of float
        ``difference``: where the model rests at k = 0 (one per output, or one for all).
    sample_time, duration, mode
        Shared values (``/**``).
    """

    SECTION: ClassVar[str] = "reference_model"

    signal: str
    amplitude: float
    frequency: float
    levels: tuple[float, ...]
    step_period: float
    model: str
    a: tuple[float, ...]
    b: tuple[float, ...]
    switch_time: float
    a_after: tuple[float, ...]
    b_after: tuple[float, ...]
    gain: float
    ss_A: tuple[float, ...]  # noqa: N815 (the SCHEMA key, after eq 6's A)
    ss_B: tuple[float, ...]  # noqa: N815
    ss_C: tuple[float, ...]  # noqa: N815
    yd0: Entries
    sample_time: float
    duration: float
    mode: str


@dataclass(frozen=True)
class AugmentedParams(SectionParams):
    """The ``augmented_output`` section: the error dynamics of eq 4 and eq 12.

    Attributes
    ----------
    A, B : tuple of float
        ym(k+1) = yd(k+1) - A e(k) - B e(k-1) (eq 4), n x n row-major; the roots of
        z^2 - A z - B lie inside the unit disc (eq 12).
    sample_time, mode
        Shared values (``/**``).
    """

    SECTION: ClassVar[str] = "augmented_output"

    A: tuple[float, ...]
    B: tuple[float, ...]
    sample_time: float
    mode: str


@dataclass(frozen=True)
class IdentifierParams(SectionParams):
    """The ``identifier`` section: NNI, the series-parallel identifier (section 2.3, 2.5).

    Attributes
    ----------
    hidden, y_taps, u_taps : int
        NNI's hidden tanh units and the taps y(k).., u(k).. of its regressor.
    networks : str
        For n outputs: ``shared`` (one network) or ``per_output`` (n networks).
    learning_rate, momentum : float
        alpha_i and gamma_i of eq 8 (with rate_normalisation: the NLMS step size).
    y_offset, y_scale, u_offset, u_scale : float
        Remark 2's normalisation, as given (see u_normalisation, y_min, y_max).
    init_scale, init_output_scale : float
        The initial weights' range, and the output layer's factor.
    u_normalisation : str
        Remark 2 for u: ``actuator``, ``manual`` or ``auto``.
    rate_normalisation, rate_delta
        The NLMS form of eq 8 and its regulariser.
    weight_limit : float
        The divergence guard (0: off).
    predict_increment, increment_scale, increment_detection
        The skip connection y_hat(k+1) = y(k) + increment_scale NNI(x) for
        integrating plants (eq 34), and its choice from the warm-up.
    sample_time, seed, mode, u_min, u_max, y_min, y_max, input_delay
        Shared values (``/**``).
    """

    SECTION: ClassVar[str] = "identifier"

    hidden: int
    networks: str
    y_taps: int
    u_taps: int
    learning_rate: float
    momentum: float
    y_offset: Entries
    y_scale: Entries
    u_offset: Entries
    u_scale: Entries
    init_scale: float
    u_normalisation: str
    rate_normalisation: bool
    weight_limit: float
    init_output_scale: float
    rate_delta: float
    predict_increment: bool
    increment_scale: float
    increment_detection: bool
    sample_time: float
    seed: int
    mode: str
    u_min: Entries
    u_max: Entries
    y_min: Entries
    y_max: Entries
    input_delay: int

    def inputs(self, n: int = 1, r: int = 1) -> int:
        """NNI's input count for n outputs and r inputs (SISO: the 5 of 5-5-1).

        y_taps per output, u_taps plus input_delay more per input.
        """
        return n * self.y_taps + r * (self.u_taps + self.input_delay)


@dataclass(frozen=True)
class SensitivityParams(SectionParams):
    """The ``sensitivity`` section: the Jacobian through NNI (eq 11, section 2.6).

    Attributes
    ----------
    gate_error_ratio, gate_window, gate_timeout
        The Jacobian sanity gate: J = 0 until NNI's one-step error is below
        gate_error_ratio of the output's own change over gate_window samples, or
        gate_timeout seconds have passed (gate_error_ratio 0: no gate).
    sample_time, mode, input_delay
        Shared values (``/**``).
    horizon
        Shared: h > 1 appends the identifier's held-step rollout to J (``core.rollout``).
    """

    SECTION: ClassVar[str] = "sensitivity"

    gate_error_ratio: float
    gate_window: int
    gate_timeout: float
    sample_time: float
    mode: str
    input_delay: int
    horizon: int


@dataclass(frozen=True)
class ControllerParams(SectionParams):
    """The ``controller`` section: NNC, the neuro-controller (eq 3, 7, 8, 11).

    Attributes
    ----------
    hidden, y_taps, u_taps, r_taps : int
        NNC's hidden tanh units and the taps y(k).., u(k-1).., r(k).. of x_c (eq 3).
    rate_a0, rate_a1, rate_max : float
        alpha_c = rate_a0 exp(rate_a1 |e(k)|) (Example 1), capped at rate_max when
        normalised.
    momentum : float
        gamma_c of eq 8.
    warmup, warmup_max : float
        Remark 1's excitation period in seconds, and its extension until J is sane.
    excitation, excitation_amplitude, excitation_center, excitation_hold,
    excitation_range_fraction
        The warm-up excitation of Remark 1.
    r_offset, r_scale, y_offset, y_scale, u_offset, u_scale : float
        Remark 2's normalisation, as given (see u_normalisation, y_min, y_max).
    init_scale, init_output_scale : float
        The initial weights' range, and the output layer's factor.
    u_normalisation, rate_normalisation, rate_delta, weight_limit
        As the identifier's: Remark 2 for u, the NLMS form of eq 8, the guard.
    jacobian_window, jacobian_consistency, jacobian_floor, jacobian_floor_window
        The Jacobian sanity of section 2.6: J(k-1) of eq 11 checked and floored.
    step_rule, jacobian_min : str, float
        ``gradient`` (eq 8 with eq 11's -2 eps J) or ``gauss_newton``.
    limit_reexcite : float
        Seconds at an actuator limit before the loop returns to the warm-up.
    feedback_detection : bool
        Weak initial feedback paths for a plant the warm-up shows unstable.
    branch_keeping : bool
        Each input's command kept on its branch of a non-monotonic input map.
    updates_per_sample : int
        Controller steps per plant sample (Example 1's 0.1 ms controller: 10).
    anti_windup : bool
        No step past the limit u(k-1) was clipped at.
    adaptation_dead_zone, noise_detection : Entries, bool
        The dead zone of adaptation (``core.noise``), stated per output, or chosen from
        the noise seen after switch-in.
    stability_check, stability_dead_zone, stability_shrink, stability_recover,
    stability_min_factor
        A rate heuristic on eq 13's Delta V (not eq 15, which is reported only).
    sample_time, seed, mode, pipelined, u_min, u_max, safe_command, y_min, y_max,
    input_delay, horizon
        Shared values (``/**``); h > 1: the step is the held move over the horizon
        (``core.horizon``).
    horizon_free : str
        h > 1: the horizon's free response from ``linear`` (``core.free_response``) or
        the ``identifier``'s own rollout.
    """

    SECTION: ClassVar[str] = "controller"

    hidden: int
    y_taps: int
    u_taps: int
    r_taps: int
    rate_a0: float
    rate_a1: float
    momentum: float
    warmup: float
    excitation: str
    excitation_amplitude: Entries
    excitation_center: Entries
    excitation_hold: int
    r_offset: Entries
    r_scale: Entries
    y_offset: Entries
    y_scale: Entries
    u_offset: Entries
    u_scale: Entries
    init_scale: float
    u_normalisation: str
    rate_normalisation: bool
    weight_limit: float
    init_output_scale: float
    rate_delta: float
    rate_max: float
    excitation_range_fraction: float
    warmup_max: float
    jacobian_window: float
    limit_reexcite: float
    feedback_detection: bool
    branch_keeping: bool
    jacobian_consistency: float
    jacobian_floor: float
    jacobian_floor_window: float
    step_rule: str
    jacobian_min: float
    horizon_free: str
    updates_per_sample: int
    anti_windup: bool
    adaptation_dead_zone: Entries
    noise_detection: bool
    stability_check: bool
    stability_dead_zone: float
    stability_shrink: float
    stability_recover: float
    stability_min_factor: float
    sample_time: float
    seed: int
    mode: str
    pipelined: bool
    u_min: Entries
    u_max: Entries
    safe_command: Entries
    y_min: Entries
    y_max: Entries
    input_delay: int
    horizon: int

    def inputs(self, n: int = 1, r: int = 1) -> int:
        """NNC's input count for n outputs and r inputs (SISO: the 6 of Example 1's 6-8-1).

        y_taps and r_taps per output, u_taps per input.
        """
        return n * (self.y_taps + self.r_taps) + r * self.u_taps
