"""The Fast DDS profile every participant of the package runs with (set before it starts)."""

from __future__ import annotations

import hashlib
import os
import tempfile
from typing import Any

__all__ = ["FASTDDS_PROFILE", "HEARTBEAT_PERIOD_NS", "PROFILE_VARS", "use_middleware_profile"]

# Writers announce what they hold every 0.1 s instead of Fast DDS's 3 s. A reader that
# fell behind (its process stopped, its shared-memory queue overflowed) gets nothing
# newer until the samples it missed are repaired or declared gone, and that starts only
# at the writer's next heartbeat: with 3 s a stalled node stayed deaf for up to 3 s
# after it continued.
HEARTBEAT_PERIOD_NS = 100_000_000
# No XTypes type propagation: every endpoint here is a ROS type both ends know by name,
# which is how they match without it. With it on, Fast DDS 3.2 answers its peers'
# TypeLookup requests on a thread of its own, and its TypeLookupManager destructor deletes
# the reply writer before it stops that thread: a participant deleted while a peer asks
# ended in SIGSEGV (bench/startup_harness.py caught it: TypeLookupRequestListener::
# answer_request -> TypeLookupManager::send -> WriterHistory::create_change on a deleted
# history; later Fast DDS stops the threads first, src/cpp/fastdds/builtin/
# type_lookup_service/TypeLookupManager.cpp). And a TypeLookup reply that is lost leaves
# the endpoint waiting for it unmatched, with no timeout in 3.2.
FASTDDS_PROFILE = f"""<?xml version="1.0" encoding="UTF-8"?>
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <participant profile_name="neuro_mrac_participant" is_default_profile="true">
      <rtps>
        <propertiesPolicy>
          <properties>
            <property>
              <name>fastdds.type_propagation</name>
              <value>disabled</value>
            </property>
          </properties>
        </propertiesPolicy>
      </rtps>
    </participant>
    <data_writer profile_name="neuro_mrac_writer" is_default_profile="true">
      <times>
        <heartbeat_period><sec>0</sec><nanosec>{HEARTBEAT_PERIOD_NS}</nanosec></heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
"""
PROFILE_VARS = ("FASTDDS_DEFAULT_PROFILES_FILE", "FASTRTPS_DEFAULT_PROFILES_FILE")


def use_middleware_profile(env: Any = None) -> None:
    """Point Fast DDS at :data:`FASTDDS_PROFILE` in ``env`` (default ``os.environ``).

    A profiles file the user chose is left alone. Call before the middleware starts.
    """
    env = os.environ if env is None else env
    if any(env.get(v) for v in PROFILE_VARS):
        return
    # named by its content: another version of the package on this host writes its own
    digest = hashlib.sha256(FASTDDS_PROFILE.encode()).hexdigest()[:12]
    path = os.path.join(tempfile.gettempdir(),
                        f"neuro_mrac-fastdds-{os.getuid()}-{digest}.xml")
    try:
        with open(path) as f:
            current = f.read()
    except OSError:
        current = None
    if current != FASTDDS_PROFILE:
        tmp = f"{path}.{os.getpid()}"
        with open(tmp, "w") as f:
            f.write(FASTDDS_PROFILE)
        os.replace(tmp, path)
    env[PROFILE_VARS[0]] = path
