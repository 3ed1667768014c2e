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

    ``fields`` are the payload names after ``k``; a field whose size depends on
    the configuration (the identifier's weights) is listed by name only and
    its shape travels in the message layout.
    """

    name: str
    publisher: str
    subscribers: tuple[str, ...]
    fields: tuple[str, ...]
    meaning: str


PLANT_OUTPUT = Topic(
    "plant/output", "plant_sim",
    ("identifier", "controller", "augmented_output", "reference_model", "recorder"),
    ("y", "u_applied"),
    "y(k), and u_applied = the command the plant held over [k-1, k)",
)
PLANT_COMMAND = Topic(
    "plant/command", "controller", ("plant_sim", "sensitivity", "recorder"),
    ("u",),
    "u(k), saturated to the actuator limits",
)
REFERENCE = Topic(
    "reference", "reference_model", ("controller", "augmented_output", "recorder"),
    ("r", "yd", "yd_next"),
    "r(k), yd(k), yd(k+1)",
)
AUGMENTED_OUTPUT = Topic(
    "augmented_output", "augmented_output", ("controller", "recorder"),
    ("ym_next", "A_e", "B_e_prev"),
    "ym(k+1) = yd(k+1) - A e(k) - B e(k-1) (eq 4), and its two terms A e(k), B e(k-1) "
    "(the controller evaluates eq 15 with them)",
)
IDENTIFIER_PREDICTION = Topic(
    "identifier/prediction", "identifier", ("recorder",),
    ("y_hat_next",),
    "the prediction y_hat(k+1) the identifier made at k (scored when y(k+1) arrives)",
)
IDENTIFIER_WEIGHTS = Topic(
    "identifier/weights", "identifier", ("sensitivity", "recorder"),
    ("W1", "b1", "W2", "b2", "regressor", "u_slot"),
    "NNI weights W(k) after learning from y(k); its normalised regressor x(k) with the "
    "u(k) entry still 0, and u_slot = (index of u(k) in x, u offset, u scale, y scale)",
)
SENSITIVITY = Topic(
    "sensitivity", "sensitivity", ("controller", "recorder"),
    ("dyhat_du",),
    "dy_hat(k+1)/du(k) back-propagated through NNI at W(k) (section 2.6)",
)
CONTROLLER_STATUS = Topic(
    "controller/status", "controller", ("recorder",),
    ("learning_rate", "lyapunov_dv", "safe", "eq15_margin", "switched_in"),
    "the controller's rate a_c(k), V(k)-V(k-1) of eq 13, 1.0 while in its safe output, "
    "eq 15's left minus right side for the step e(k-1) -> e(k) (> 0: it held; 0 before "
    "ym(k) exists), and 1.0 once NNC drives the plant (Remark 1)",
)

DATA_TOPICS: tuple[Topic, ...] = (
    PLANT_OUTPUT, PLANT_COMMAND, REFERENCE, AUGMENTED_OUTPUT,
    IDENTIFIER_PREDICTION, IDENTIFIER_WEIGHTS, SENSITIVITY, CONTROLLER_STATUS,
)
TOPICS_BY_NAME = {t.name: t for t in DATA_TOPICS}

# Supervisory channel (std_msgs/String carrying one JSON object), not part of the loop.
GRAPH_READY = "graph/ready"     # each node announces itself once all its links match
GRAPH_STATUS = "graph/status"   # plant progress, counters, run end
GRAPH_START = "graph/start"     # the supervisor's go: the plant publishes y(0) when it arrives

# A control loop drops nothing and queues little: reliable, keep-last, volatile.
LOOP_QOS = {"reliability": "reliable", "durability": "volatile", "history": "keep_last",
            "depth": 100}
# Writers keep more than readers queue, so a slow reader (the recorder) catches up.
WRITER_DEPTH = 1000
READY_QOS = {"reliability": "reliable", "durability": "transient_local",
             "history": "keep_last", "depth": 20}
