"""The orchestrator's bounded middleware shutdown: when it does not finish, it says so."""

import threading
import types

from neuro_mrac.orchestrator import supervisor


def test_a_stuck_middleware_shutdown_is_bounded_logged_and_dumped(monkeypatch, capfd):
    release = threading.Event()
    node = types.SimpleNamespace(destroy_node=lambda: release.wait(10))
    sup = types.SimpleNamespace(node=node, _ctx=None, _ws=object(), shutdown_stuck=False)
    monkeypatch.setattr(supervisor, "ROS_SHUTDOWN_S", 0.2)
    supervisor.Supervisor.shutdown(sup)
    release.set()
    err = capfd.readouterr().err
    assert sup.shutdown_stuck
    assert "the middleware did not shut down within 0.2 s" in err
    assert "ros-shutdown" in err or "Thread 0x" in err     # every thread's stack follows
    assert sup._ws is None


def test_a_prompt_shutdown_is_silent(capfd):
    calls = []
    node = types.SimpleNamespace(destroy_node=lambda: calls.append("node"))
    ctx = types.SimpleNamespace(try_shutdown=lambda: calls.append("ctx"))
    sup = types.SimpleNamespace(node=node, _ctx=ctx, _ws=object(), shutdown_stuck=False)
    supervisor.Supervisor.shutdown(sup)
    assert calls == ["node", "ctx"] and not sup.shutdown_stuck
    assert capfd.readouterr().err == ""
