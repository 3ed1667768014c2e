"""A stranger on plant/command: a node named `intruder` publishing valid commands.

    intruder.py SECONDS

Publishes u = 7.77 (valid, inside the rig's range, a value the controller never sends
exactly) for any sample index every 10 ms for the first second, then stays, silent, as a
publisher all the same, until SECONDS have passed or SIGINT. Prints ``PUBLISHING <t>``
(time.monotonic) as it starts sending and, on its way out, ``MATCHED <n>``: the most
subscriptions its publisher ever matched.
"""

import signal
import sys
import time

import rclpy
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Float64MultiArray

from neuro_mrac import topics
from neuro_mrac.nodes.qos import qos_profile
from neuro_mrac.wire import topic_codec

COMMAND = 7.77


def main() -> None:
    stop: list[int] = []
    signal.signal(signal.SIGINT, lambda *a: stop.append(1))
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("intruder")
    pub = node.create_publisher(Float64MultiArray, topics.PLANT_COMMAND.name,
                                qos_profile(topics.LOOP_QOS))
    codec = topic_codec(topics.PLANT_COMMAND)
    start = time.monotonic()
    deadline, burst = start + float(sys.argv[1]), start + 1.0
    print("PUBLISHING", start, flush=True)
    k = matched = 0
    while time.monotonic() < deadline and not stop:
        matched = max(matched, pub.get_subscription_count())
        if time.monotonic() < burst:
            pub.publish(codec.encode(k, (COMMAND,)))
            k += 1
        time.sleep(0.01)
    print("MATCHED", matched, flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
