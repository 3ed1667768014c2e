"""The orchestrator's bounded middleware shutdown: when it does not finish, it says so."""

import threading
import types

from neuro_mrac import orchestrator


def test_a_stuck_middleware_shutdown_is_bounded_logged_and_dumped(monkeypatch, capfd):
    release = threading.Event()
    node = types.SimpleNamespace(destroy_node=lambda: release.wait(10))
    run = types.SimpleNamespace(node=node, _ctx=None, _ws=object(), shutdown_stuck=False)
    monkeypatch.setattr(orchestrator, "ROS_SHUTDOWN_S", 0.2)
    orchestrator.Run._shutdown_ros(run)
    release.set()
    err = capfd.readouterr().err
    assert run.shutdown_stuck
    assert "the middleware did not shut down within 0.2 s" in err
    assert "ros-shutdown" in err or "Thread 0x" in err     # every thread's stack follows
    assert run._ws is None


def test_a_prompt_shutdown_is_silent(capfd):
    calls = []
    node = types.SimpleNamespace(destroy_node=lambda: calls.append("node"))
    ctx = types.SimpleNamespace(try_shutdown=lambda: calls.append("ctx"))
    run = types.SimpleNamespace(node=node, _ctx=ctx, _ws=object(), shutdown_stuck=False)
    orchestrator.Run._shutdown_ros(run)
    assert calls == ["node", "ctx"] and not run.shutdown_stuck
    assert capfd.readouterr().err == ""
