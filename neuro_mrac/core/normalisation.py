"""Remark 2: every signal a network sees is normalised, ``(s - offset) / scale``, entry by entry.

The identifier and the controller normalise their signals alike, each output and each
input by its own offset and scale: from the stated ranges where the config gives them
(the actuator's ``u_min``, ``u_max``; the output's ``y_min``, ``y_max``), otherwise as
given (``u_offset``, ``u_scale``, ``y_offset``, ``y_scale``, ``r_offset``, ``r_scale``).
Each function returns one float per entry (tuples of n outputs or r inputs).
"""

from __future__ import annotations

from neuro_mrac.core.params import ControllerParams, IdentifierParams
from neuro_mrac.core.sizes import per_entry

__all__ = ["UNBOUNDED", "actuator_normalisation", "output_normalisation",
           "reference_normalisation", "uses_actuator_range"]

# The shared default of |u_min|, |u_max|: no actuator range given.
UNBOUNDED = 1e3

# The two learning blocks, which normalise their signals alike.
Network = IdentifierParams | ControllerParams

Floats = tuple[float, ...]


def uses_actuator_range(params: Network, r: int) -> tuple[bool, ...]:
    """Per input, whether Remark 2 for u comes from the actuator range (``u_normalisation``).

    ``actuator``: every input; ``auto``: the inputs whose range was given (narrower than
    the default +-UNBOUNDED); ``manual``: none.
    """
    mode = params.u_normalisation
    return tuple(mode == "actuator" or (mode == "auto" and (lo > -UNBOUNDED or hi < UNBOUNDED))
                 for lo, hi in zip(per_entry(params.u_min, r), per_entry(params.u_max, r),
                                   strict=True))


def actuator_normalisation(params: Network, r: int) -> tuple[Floats, Floats]:
    """Remark 2 for u, input by input: ``(u_offset, u_scale)``.

    The range's centre and half-width where it is used, else as given.
    """
    offsets, scales = [], []
    for use, lo, hi, off, scale in zip(uses_actuator_range(params, r),
                                       per_entry(params.u_min, r), per_entry(params.u_max, r),
                                       per_entry(params.u_offset, r),
                                       per_entry(params.u_scale, r), strict=True):
        offsets.append(0.5 * (lo + hi) if use else off)
        scales.append(0.5 * (hi - lo) if use else scale)
    return tuple(offsets), tuple(scales)


def output_normalisation(params: Network, n: int) -> tuple[Floats, Floats]:
    """Remark 2 for y, output by output: ``(y_offset, y_scale)``.

    Where the config states ``y_min < y_max`` (the output's expected operating range)
    the offset and scale are its centre and half-width, so the networks see O(1)
    signals; otherwise ``y_offset`` and ``y_scale`` as given (default 0 and 1).
    """
    offsets, scales = [], []
    for lo, hi, off, scale in zip(per_entry(params.y_min, n), per_entry(params.y_max, n),
                                  per_entry(params.y_offset, n), per_entry(params.y_scale, n),
                                  strict=True):
        offsets.append(0.5 * (lo + hi) if hi > lo else off)
        scales.append(0.5 * (hi - lo) if hi > lo else scale)
    return tuple(offsets), tuple(scales)


def reference_normalisation(params: ControllerParams, n: int) -> tuple[Floats, Floats]:
    """Remark 2 for r, output by output: ``(r_offset, r_scale)``.

    r is the reference of y, so with a stated output range it is normalised as y is;
    otherwise ``r_offset``, ``r_scale`` as given.
    """
    y_offset, y_scale = output_normalisation(params, n)
    ranged = [hi > lo for lo, hi in zip(per_entry(params.y_min, n), per_entry(params.y_max, n),
                                        strict=True)]
    return (tuple(y if on else r for on, y, r in zip(ranged, y_offset,
                                                     per_entry(params.r_offset, n),
                                                     strict=True)),
            tuple(y if on else r for on, y, r in zip(ranged, y_scale,
                                                     per_entry(params.r_scale, n),
                                                     strict=True)))
