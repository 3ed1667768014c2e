"""``neuro-mrac run``: start the node graph, run one experiment, record it, stop, summarise.

One module per concern: ``cli`` (arguments, entry point), ``plan`` (which nodes,
their exact commands, environment and priority), ``run`` (``GraphRun``: start,
handshake, go, supervise, stop, report), ``handshake`` (every link matched from both
ends), ``supervisor`` (the orchestrator's own rclpy node), ``children`` (processes,
scheduling, stop order), ``domains`` (the ROS domain lock, discovery), ``lookup``
(the installed executables), ``shm`` (Fast DDS segment cleanup), ``capture`` (the
trajectory from the bag or live), ``calibration`` (the sustainable realtime rate),
``summary`` (the summary, its reasons and text). What others use is re-exported here.
"""

from neuro_mrac.orchestrator.calibration import REALTIME_MARGIN, calibration_key
from neuro_mrac.orchestrator.capture import BagSource
from neuro_mrac.orchestrator.shm import clean_shm, shm_files_of
from neuro_mrac.orchestrator.summary import signal_gaps

__all__ = ["BagSource", "REALTIME_MARGIN", "calibration_key", "clean_shm", "shm_files_of",
           "signal_gaps"]
