"""The topic contract of the graph: names, payload fields and QoS, in one place.

Every data topic is ``std_msgs/msg/Float64MultiArray``; ``data[0]`` is the sample
index ``k`` and ``data[1:]`` the payload named by ``fields``. Names are relative,
so a namespace (``--ros-args -r __ns:=/rig1``) or a remap moves the whole graph.
Nothing here imports ROS: nodes build their QoS profiles from ``LOOP_QOS``.
"""

from __future__ import annotations

from dataclasses import dataclass

MSG_TYPE = "std_msgs/msg/Float64MultiArray"
STATUS_TYPE = "std_msgs/msg/String"


@dataclass(frozen=True)
class Topic:
    """One data topic of the loop.

    ``fields`` are the payload names after ``k``; ``sizes`` gives each field's
    size for a plant of n outputs and r inputs: ``"1"``, ``"n"``, ``"r"``,
    ``"n*r"`` (an n x r matrix, row-major) or ``"var"`` (the identifier's weights,
    listed by name only: their shapes travel in the message layout).
    """

    name: str
    publisher: str
    subscribers: tuple[str, ...]
    fields: tuple[str, ...]
    meaning: str
    sizes: tuple[str, ...] = ()

    def columns(self, n: int = 1, r: int = 1) -> tuple[str, ...]:
        """The payload's column names for n outputs and r inputs (``columns`` below)."""
        return columns(self, n, r)


PLANT_OUTPUT = Topic(
    "plant/output", "plant_sim",
    ("identifier", "controller", "augmented_output", "reference_model", "recorder"),
    ("y", "u_applied"),
    "y(k), and u_applied = the command the plant held over [k-1, k)",
    ("n", "r"),
)
PLANT_COMMAND = Topic(
    "plant/command", "controller", ("plant_sim", "sensitivity", "recorder"),
    ("u",),
    "u(k), saturated to the actuator limits",
    ("r",),
)
REFERENCE = Topic(
    "reference", "reference_model", ("controller", "augmented_output", "recorder"),
    ("r", "yd", "yd_next"),
    "r(k), yd(k), yd(k+1)",
    ("n", "n", "n"),
)
AUGMENTED_OUTPUT = Topic(
    "augmented_output", "augmented_output", ("controller", "recorder"),
    ("ym_next", "A_e", "B_e_prev"),
    "ym(k+1) = yd(k+1) - A e(k) - B e(k-1) (eq 4), and its two terms A e(k), B e(k-1) "
    "(the controller evaluates eq 15 with them)",
    ("n", "n", "n"),
)
IDENTIFIER_PREDICTION = Topic(
    "identifier/prediction", "identifier", ("recorder",),
    ("y_hat_next",),
    "the prediction y_hat(k+1) the identifier made at k (scored when y(k+1) arrives)",
    ("n",),
)
IDENTIFIER_WEIGHTS = Topic(
    "identifier/weights", "identifier", ("sensitivity", "recorder"),
    ("W1", "b1", "W2", "b2", "regressor", "u_slot"),
    "NNI weights W(k) after learning from y(k); its normalised regressor x(k) with the "
    "u(k) entry still 0, and u_slot = (index of u(k) in x, u offset, u scale, y scale); "
    "r inputs, n outputs: (r indices, r u offsets, r u scales, n y scales)",
    ("var",) * 6,
)
SENSITIVITY = Topic(
    "sensitivity", "sensitivity", ("controller", "recorder"),
    ("dyhat_du",),
    "dy_hat(k+1)/du(k) back-propagated through NNI at W(k) (section 2.6); n x r, "
    "row-major",
    ("n*r",),
)
CONTROLLER_STATUS = Topic(
    "controller/status", "controller", ("recorder",),
    ("learning_rate", "lyapunov_dv", "safe", "eq15_margin", "switched_in"),
    "the controller's rate a_c(k), V(k)-V(k-1) of eq 13, 1.0 while in its safe output, "
    "eq 15's left minus right side for the step e(k-1) -> e(k) (> 0: it held; 0 before "
    "ym(k) exists), and 1.0 once NNC drives the plant (Remark 1)",
    ("1",) * 5,
)

DATA_TOPICS: tuple[Topic, ...] = (
    PLANT_OUTPUT, PLANT_COMMAND, REFERENCE, AUGMENTED_OUTPUT,
    IDENTIFIER_PREDICTION, IDENTIFIER_WEIGHTS, SENSITIVITY, CONTROLLER_STATUS,
)
TOPICS_BY_NAME = {t.name: t for t in DATA_TOPICS}


def field_size(size: str, n: int, r: int) -> int:
    """The number of columns of a field of ``size`` for n outputs and r inputs."""
    return {"1": 1, "n": n, "r": r, "n*r": n * r}[size]


def columns(topic: Topic, n: int = 1, r: int = 1) -> tuple[str, ...]:
    """A topic's payload columns for n outputs and r inputs.

    A field of size 1 keeps its name (so n = r = 1 gives exactly ``fields``); a
    vector field of size m > 1 is ``name.0 .. name.(m-1)``, an n x r field
    ``name.i.j`` row-major. A ``var`` field (the weights) keeps its name.
    """
    out: list[str] = []
    for name, size in zip(topic.fields, topic.sizes or ("1",) * len(topic.fields),
                          strict=True):
        if size == "var":
            out.append(name)
        elif size == "n*r" and n * r > 1:
            out += [f"{name}.{i}.{j}" for i in range(n) for j in range(r)]
        else:
            m = field_size(size, n, r)
            out += [name] if m == 1 else [f"{name}.{i}" for i in range(m)]
    return tuple(out)

# Supervisory channel (std_msgs/String carrying one JSON object), not part of the loop.
GRAPH_READY = "graph/ready"     # each node announces itself once all its links match
GRAPH_STATUS = "graph/status"   # plant progress, counters, run end
GRAPH_START = "graph/start"     # the supervisor's go: the plant publishes y(0) when it arrives
# graph/status also carries events, each an object with an "event" key (a parameter
# change, a safe stop, a lifecycle transition); a report without one is the plant's
# progress.
STATUS_EVENT_KEY = "event"

# Where ROS tools look, absolute as every ROS node publishes them (a namespace does not
# move them): diagnostic_msgs/DiagnosticArray at ~1 Hz from every loop node (rqt_robot_monitor,
# diagnostic_aggregator), rcl_interfaces/Log from rclpy's logger (rqt_console).
DIAGNOSTICS = "/diagnostics"
DIAGNOSTICS_TYPE = "diagnostic_msgs/msg/DiagnosticArray"
DIAGNOSTICS_QOS = {"reliability": "reliable", "durability": "volatile", "history": "keep_last",
                   "depth": 10}
ROSOUT = "/rosout"

# A control loop drops nothing and queues little: reliable, keep-last, volatile.
LOOP_QOS = {"reliability": "reliable", "durability": "volatile", "history": "keep_last",
            "depth": 100}
# Writers keep more than readers queue, so a slow reader (the recorder) catches up.
WRITER_DEPTH = 1000
READY_QOS = {"reliability": "reliable", "durability": "transient_local",
             "history": "keep_last", "depth": 20}
