"""Helpers for the tests that start real ROS 2 processes.

The tests run the installed package, as every process of a run does: the test
process and its children alike (the source tree is taken off ``sys.path`` here,
and ``PYTHONSAFEPATH`` keeps every child from putting its working directory or
script directory there). An install that differs from this source tree is
refused with one line: reinstall after an edit (``pip install --no-deps .``), or
install editable (``pip install -e .``).

Every ROS test gets its own ROS domain (140-199, claimed with a lock file so
two pytest sessions never share one), discovery limited to localhost. A fixture
kills anything a test leaves running on its domain.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
SOURCE = ROOT / "neuro_mrac"


def _off_the_source_tree() -> None:
    """Take the repository root off ``sys.path`` (``python -m pytest`` puts the cwd there)."""
    here = os.path.realpath(os.getcwd())
    sys.path[:] = [p for p in sys.path
                   if os.path.realpath(p or here) != os.path.realpath(ROOT)]
    for name in [m for m in sys.modules if m == "neuro_mrac" or m.startswith("neuro_mrac.")]:
        del sys.modules[name]
    os.environ["PYTHONSAFEPATH"] = "1"   # the children: no cwd or script dir on sys.path


def installed_differs() -> str | None:
    """The first source file the installed package lacks or holds otherwise, or None."""
    import importlib.util
    spec = importlib.util.find_spec("neuro_mrac")
    if spec is None or spec.origin is None:
        return "neuro_mrac is not installed (pip install '.[ros,test]')"
    installed = Path(spec.origin).resolve().parent
    if installed == SOURCE.resolve():
        return None   # an editable install: the source tree is the package
    for src in sorted(SOURCE.rglob("*")):
        if src.suffix not in (".py", ".c") or "__pycache__" in src.parts:
            continue
        dst = installed / src.relative_to(SOURCE)
        if not dst.is_file() or dst.read_bytes() != src.read_bytes():
            return (f"the installed neuro_mrac ({installed}) differs from the source tree at "
                    f"{src.relative_to(ROOT)}: reinstall (pip install --no-deps .) or "
                    "install editable (pip install -e .)")
    return None


_off_the_source_tree()
_STALE = installed_differs()
if _STALE:
    pytest.exit(_STALE, returncode=2)
PYTHON = sys.executable
CONFIGS = ROOT / "config"
TEST_DOMAINS = range(140, 200)
SAFETY_DOMAINS = range(200, 230)
BAG_DOMAINS = range(100, 131)
_LOCK_DIR = Path(tempfile.gettempdir()) / "neuro_mrac-test-domains"
_held: dict[int, int] = {}          # domain -> lock fd
_claimed_in_test: list[int] = []    # claimed by locked_domain() inside a test: released after it
_EXIT_WAIT_S = 5.0                  # how long processes on a domain get to exit by themselves


def claim_domain(domains: range = TEST_DOMAINS) -> int:
    """A ROS domain in ``domains`` nobody else (in any process) is using; see release_domain."""
    _LOCK_DIR.mkdir(parents=True, exist_ok=True)
    for d in domains:
        if d in _held:
            continue
        fd = os.open(_LOCK_DIR / f"{d}.lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held[d] = fd
        return d
    raise RuntimeError(f"no free test ROS domain in {domains.start}-{domains.stop - 1}")


def release_domain(domain: int) -> None:
    """Give a claimed domain back (its lock file stays, unlocked)."""
    fd = _held.pop(domain, None)
    if fd is not None:
        os.close(fd)


def locked_domain(domains: range = BAG_DOMAINS) -> int:
    """A locked domain for the rest of the current test (released, leftovers killed, after it)."""
    d = claim_domain(domains)
    _claimed_in_test.append(d)
    return d


@pytest.fixture(autouse=True)
def _release_test_domains():
    yield
    while _claimed_in_test:
        d = _claimed_in_test.pop()
        wait_domain_empty(d)
        kill_domain(d)
        release_domain(d)


def ros_env(domain: int, **extra: str) -> dict[str, str]:
    """Environment for a child process on ``domain`` (running the installed package)."""
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", PYTHONSAFEPATH="1")
    env.update(extra)
    return env


def pids_on_domain(domain: int) -> list[int]:
    """Live processes (other than us) whose environment says ``ROS_DOMAIN_ID=domain``."""
    want = f"ROS_DOMAIN_ID={domain}".encode()
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as f:
                env = f.read().split(b"\0")
            with open(f"/proc/{entry}/stat") as f:
                state = f.read().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        if want in env and state != "Z":
            out.append(int(entry))
    return out


def node_pid(domain: int, module: str) -> int | None:
    """The pid of the process running ``neuro_mrac.nodes.<module>`` on ``domain``."""
    for pid in pids_on_domain(domain):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                cmd = f.read().split(b"\0")
        except OSError:
            continue
        if f"neuro_mrac.nodes.{module}".encode() in cmd:
            return pid
    return None


def find_config(stem: str) -> Path | None:
    """``config/**/<stem>.yaml`` if the repository has it."""
    found = sorted(CONFIGS.rglob(f"{stem}.yaml"))
    return found[0] if found else None


class Orchestrator:
    """``neuro-mrac run ...`` as a child process, its stderr read line by line."""

    def __init__(self, args: list[str], domain: int, cwd: Path) -> None:
        self.domain = domain
        args = [str(a) for a in args]
        as_json = [] if "--json" in args else ["--json", "-"]   # the summary on stdout
        self.cmd = [PYTHON, "-m", "neuro_mrac.cli", "run", *args,
                    "--domain-id", str(domain), "--quiet", *as_json]
        # TMPDIR: the run's process logs (kept after a failure) land in the test's tmp_path
        self.proc = subprocess.Popen(self.cmd, cwd=cwd, env=ros_env(domain, TMPDIR=str(cwd)),
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     text=True, start_new_session=True)
        self.err_lines: list[str] = []
        self.err_times: list[float] = []    # time.monotonic() each stderr line arrived
        self._out: list[str] = []
        self._t_err = threading.Thread(target=self._read, args=(self.proc.stderr,
                                                                self.err_lines,
                                                                self.err_times), daemon=True)
        self._t_out = threading.Thread(target=self._read, args=(self.proc.stdout, self._out),
                                       daemon=True)
        self._t_err.start()
        self._t_out.start()

    @staticmethod
    def _read(stream, sink: list[str], times: list[float] | None = None) -> None:
        for line in stream:
            if times is not None:
                times.append(time.monotonic())
            sink.append(line)

    def line_time(self, text: str) -> float | None:
        """When the first stderr line containing ``text`` arrived (time.monotonic())."""
        lines = zip(self.err_times, self.err_lines, strict=False)   # a line may be arriving
        return next((t for t, ln in lines if text in ln), None)

    def wait_started(self, timeout: float | None = None) -> None:
        """Until the orchestrator says the graph is running (or it exits).

        By default as long as the orchestrator itself waits for the handshake (3 times its
        ready_timeout, a start-up restart included) and 10 s more: a test must not give
        up on a start the orchestrator would still make. 30 s, as it was, is shorter than
        the slowest connect the start-up harness measured beside other suites.
        """
        if timeout is None:
            from neuro_mrac.core.schema import SCHEMA
            from neuro_mrac.orchestrator.run import READY_TIMEOUT_CAP
            timeout = READY_TIMEOUT_CAP * SCHEMA["orchestrator"]["ready_timeout"].default + 10
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if any("started (" in ln for ln in self.err_lines):
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.02)
        raise AssertionError("orchestrator never started the graph:\n" + self.stderr)

    def wait(self, timeout: float = 90.0) -> int:
        """Exit code (the output threads drained); a teardown guard that fired is noted."""
        rc = self.proc.wait(timeout=timeout)
        self._t_err.join(5)
        self._t_out.join(5)
        _note_teardown(self.stderr, self.stdout)
        return rc

    @property
    def stderr(self) -> str:
        return "".join(self.err_lines)

    @property
    def stdout(self) -> str:
        return "".join(self._out)

    def summary(self) -> dict:
        """The JSON summary printed on stdout."""
        text = self.stdout
        if "{" not in text:
            raise AssertionError(f"no JSON summary on stdout (exit {self.proc.returncode}); "
                                 f"stderr:\n{self.stderr}")
        return json.loads(text[text.index("{"):])


# The orchestrator's teardown guards (its bounded middleware shutdown, the faulthandler
# bound on the interpreter's teardown) and a node that needed more than SIGINT to stop
# are what a teardown hang looks like: every run a test waits for is scanned, and the
# session's findings are listed at its end, so a passing suite still shows them.
_TEARDOWN_SIGNS = ("did not shut down within", "leaving without interpreter teardown",
                   "Timeout (0:")
_teardown_notes: list[str] = []
# Nodes the orchestrator started again after they died or hung in their start-up (a
# middleware failure it works around, orchestrator.run.START_RESTARTS): listed the same way.
_restart_notes: list[str] = []


def _note_teardown(stderr: str, stdout: str) -> None:
    test = os.environ.get("PYTEST_CURRENT_TEST", "?").rsplit(" ", 1)[0]
    for sign in _TEARDOWN_SIGNS:
        if sign in stderr:
            _teardown_notes.append(f"{test}: orchestrator stderr has {sign!r}")
    if "{" in stdout:
        with contextlib.suppress(ValueError):
            summary = json.loads(stdout[stdout.index("{"):])
            ended = summary.get("stopped_with") or {}
            hard = {n: how for n, how in ended.items() if how in ("SIGTERM", "SIGKILL")}
            if hard:
                _teardown_notes.append(f"{test}: nodes stopped only by {hard}")
            for r in summary.get("restarts") or []:
                _restart_notes.append(f"{test}: {r['node']} restarted ({r['reason']})")


def pytest_terminal_summary(terminalreporter, exitstatus, config):
    """List the session's teardown-guard firings, hard node stops and start-up restarts."""
    terminalreporter.section("teardown")
    terminalreporter.write_line(f"teardown guards fired or nodes needed SIGTERM/SIGKILL: "
                                f"{len(_teardown_notes)}")
    for note in _teardown_notes:
        terminalreporter.write_line("  " + note)
    terminalreporter.write_line(f"nodes restarted in their start-up: {len(_restart_notes)}")
    for note in _restart_notes:
        terminalreporter.write_line("  " + note)


def assert_timing_only(rc: int, s: dict[str, Any]) -> None:
    """The run's verdict is ok, or not ok for timing reasons alone, each named.

    Deadline misses and resynchronisations are what a busy moment of a loaded host costs;
    the plant's watchdog engaging is among them when commands were late (no valid command
    for watchdog_timeout is what a controller stalled by the host looks like to the plant,
    and safe_command is the designed answer), provided the next command released it.
    """
    late = s["deadline_misses"] > 0 or bool(s["resyncs"])
    assert rc == (0 if s["ok"] else 1) and all(
        r.startswith("deadline misses: ") or " resynchronised " in r
        or (late and r.startswith("watchdog engaged ") and "still engaged" not in r)
        for r in s["reasons"]), (rc, s["reasons"])


def run_orchestrator(args: list[str], domain: int, cwd: Path, timeout: float = 90.0
                     ) -> tuple[int, dict | None, str]:
    """Run ``neuro-mrac run`` to the end: (exit code, summary or None, stderr)."""
    o = Orchestrator(args, domain, cwd)
    rc = o.wait(timeout)
    try:
        summary = o.summary()
    except ValueError:
        summary = None
    return rc, summary, o.stderr


def sigkill(pid: int, timeout: float = 5.0) -> None:
    """SIGKILL ``pid`` and remove the Fast DDS shared-memory segments only it held.

    A killed participant never unlinks its segments; they are taken from its own
    maps before the kill, and ``orchestrator.clean_shm`` removes only those whose
    owner lock is free once it is dead (a peer's segment it mapped is left alone).
    """
    from neuro_mrac.orchestrator import clean_shm, shm_files_of
    shm = shm_files_of(pid)
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        return
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and _alive(pid):
        time.sleep(0.01)
    clean_shm(shm)


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


class PlantWatch:
    """A probe process on ``domain`` reporting the plant's progress and its graph/status.

    What a test waits for instead of sleeping: ``wait_k`` (the plant published
    sample k), ``wait_status`` (a graph/status report satisfying a predicate).
    """

    SCRIPT = (
        "import json, sys\n"
        "from neuro_mrac.plant_contract import Probe\n"
        "p = Probe(int(sys.argv[1]))\n"
        "print('WATCHING', flush=True)\n"
        "last, n = -1, 0\n"
        "while True:\n"
        "    p.spin(0.02)\n"
        "    if p.outputs and p.outputs[-1].k >= last + 10:\n"
        "        last = p.outputs[-1].k\n"
        "        print('K', last, flush=True)\n"
        "    for _, st in p.statuses[n:]:\n"
        "        print('STATUS', json.dumps(st), flush=True)\n"
        "    n = len(p.statuses)\n")

    def __init__(self, domain: int) -> None:
        self.proc = subprocess.Popen([PYTHON, "-c", self.SCRIPT, str(domain)],
                                     env=ros_env(domain), stdout=subprocess.PIPE,
                                     stderr=subprocess.DEVNULL, text=True,
                                     start_new_session=True)
        self.k = -1
        self.statuses: list[dict] = []
        self._started = threading.Event()
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()
        if not self._started.wait(30):
            raise AssertionError("the plant watcher did not start")

    def _read(self) -> None:
        for line in self.proc.stdout:
            if line.startswith("WATCHING"):
                self._started.set()
            elif line.startswith("K "):
                self.k = int(line.split()[1])
            elif line.startswith("STATUS "):
                self.statuses.append(json.loads(line[7:]))

    def _wait(self, pred: Any, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not pred():
            if time.monotonic() > deadline:
                raise AssertionError(f"waited {timeout:g} s for {what}")
            time.sleep(0.01)

    def wait_k(self, k: int, timeout: float = 30.0) -> None:
        """Until the plant published sample ``k`` (seen within 10 samples)."""
        self._wait(lambda: self.k >= k, timeout, f"plant sample {k} (last {self.k})")

    def wait_status(self, pred: Any, timeout: float = 30.0, what: str = "a status") -> dict:
        """Until a graph/status report satisfies ``pred``; return it."""
        found: list[dict] = []
        self._wait(lambda: bool(found.extend(s for s in self.statuses if pred(s)) or found),
                   timeout, what)
        return found[0]

    def close(self) -> None:
        """Stop the probe."""
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                sigkill(self.proc.pid)


def _cmdline(pid: int) -> str:
    """What process ``pid`` runs (the tail of its command line), for a failure message."""
    try:
        args = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return "gone"
    return " ".join(a.decode(errors="replace") for a in args if a)[-120:]


_NODE_UP = """
import sys, time, rclpy
rclpy.init()
node = rclpy.create_node("node_up_probe")
deadline = time.monotonic() + float(sys.argv[2])
while sys.argv[1] not in node.get_node_names() and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
print("UP" if sys.argv[1] in node.get_node_names() else "NOT UP", flush=True)
"""


def wait_node_up(domain: int, name: str, proc: subprocess.Popen, timeout: float = 60.0,
                 env: dict[str, str] | None = None) -> None:
    """Until discovery on ``domain`` shows node ``name`` (``proc``, still running).

    A node is discoverable once rclpy is up, after its stop handlers are in: from then
    on SIGINT stops it cleanly, however long its start-up took on a loaded machine.
    """
    probe = subprocess.run([PYTHON, "-c", _NODE_UP, name, str(timeout)],
                           env=env or ros_env(domain), capture_output=True, text=True,
                           timeout=timeout + 30)
    assert proc.poll() is None, f"{name} exited early: {proc.communicate()}"
    assert "UP" in probe.stdout.split(), f"{name} never appeared on domain {domain}: " \
        f"{probe.stdout}{probe.stderr[-2000:]}"


def kill_domain(domain: int) -> list[int]:
    """SIGKILL every process left on ``domain`` (cleaning their segments); return their pids."""
    left = pids_on_domain(domain)
    for pid in left:
        sigkill(pid)
    return left


def wait_domain_empty(domain: int, timeout: float = _EXIT_WAIT_S) -> bool:
    """Until no process runs on ``domain`` (a test's processes exiting on their own)."""
    deadline = time.monotonic() + timeout
    while pids_on_domain(domain):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.02)
    return True


def _private_domain(domains: range = TEST_DOMAINS):
    d = claim_domain(domains)
    try:
        yield d
        wait_domain_empty(d)
        left = [f"{pid} ({_cmdline(pid)})" for pid in pids_on_domain(d)]
        kill_domain(d)
        assert not left, f"processes outlived the test on domain {d} by {_EXIT_WAIT_S:g} s: {left}"
    finally:
        release_domain(d)


@pytest.fixture
def domain():
    """A private ROS domain; whatever still runs on it afterwards is killed (and fails)."""
    yield from _private_domain()


@pytest.fixture(scope="module")
def module_domain():
    """A private ROS domain for one run that a module's tests share."""
    yield from _private_domain()


@pytest.fixture
def domain2():
    """A second private ROS domain (for two graphs at once)."""
    yield from _private_domain()


@pytest.fixture
def safety_domain():
    """A private ROS domain in 200-229 (plant contract, safety, two-host tests)."""
    yield from _private_domain(SAFETY_DOMAINS)


# --------------------------------------------------------------------------- injection

def inject_main() -> None:
    """Publish malformed messages on every loop input topic (run in a child process).

    argv: JSON list of [topic, kind] with kind in length, nan, layout, stale, index;
    then the config (for the identifier's weight shapes).
    Waits until each publisher matched every subscription discovery shows on its
    topic, the contract's non-recorder subscribers among them.
    """
    import rclpy
    from std_msgs.msg import Float64MultiArray

    from neuro_mrac import topics
    from neuro_mrac.nodes.qos import qos_profile
    from neuro_mrac.wire import Codec

    plan = json.loads(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node("injector")
    qos = qos_profile(topics.LOOP_QOS)
    pubs = {t: node.create_publisher(Float64MultiArray, t, qos) for t in {p[0] for p in plan}}
    # "stale" sends k = 0: it is stale only once every node has served sample 0, which
    # the plant's y(2) shows (the plant publishes y(k+1) after it applied u(k))
    plant_k = [-1]
    node.create_subscription(Float64MultiArray, topics.PLANT_OUTPUT.name,
                             lambda m: plant_k.__setitem__(0, int(m.data[0])), qos)
    from neuro_mrac.core.config import load_config
    from neuro_mrac.core.identifier import Identifier
    params = load_config(sys.argv[2]).params("identifier")
    shapes = Identifier.from_params(params, 0).weights_shapes
    # every message built before the wait, so they go out the moment the links hold
    raws = []
    for name, kind in plan:
        t = topics.TOPICS_BY_NAME[name]
        good = (Codec.of(t.fields, shapes) if name == topics.IDENTIFIER_WEIGHTS.name
                else Codec.of(t.fields))
        n = good.payload_size
        valid = [0.5] * n
        if name == topics.IDENTIFIER_WEIGHTS.name:
            valid[-4:] = [0, 0.0, 1.0, 1.0]   # u_slot: u is x[0], unscaled
        if kind == "length":
            raw = _bare(5, [0.5] * (n + 1))
        elif kind == "nan":
            raw = good.encode(5, [float("nan")] * n)
        elif kind == "layout":
            raw = Codec.of(tuple(f"bogus{i}" for i in range(len(t.fields))),
                           good.shapes).encode(5, [0.5] * n)
        elif kind == "stale":
            raw = good.encode(0, valid)
        elif kind == "index":
            raw = _bare(-3, [0.5] * n)
        else:
            raise ValueError(kind)
        raws.append((name, raw))
    if not wait_links(node, pubs, 15, until=lambda: plant_k[0] >= 2):
        sys.exit("the injector's publishers never matched every graph node "
                 f"(or the plant never reached sample 2: last {plant_k[0]})")
    for name, raw in raws:
        pubs[name].publish(raw)
    at = plant_k[0]
    # a reliable writer destroyed before its readers acknowledged can take unrepaired
    # samples with it (a starved reader's receive thread): wait for every ack
    unacked = [name for name, p in pubs.items()
               if not p.wait_for_all_acked(rclpy.duration.Duration(seconds=30))]
    if unacked:
        sys.exit(f"the injector's messages were not acknowledged within 30 s on {unacked}")
    print("INJECTED", len(plan), "at plant sample", at, flush=True)
    node.destroy_node()
    rclpy.shutdown()


def wait_links(node: Any, pubs: dict[str, Any], timeout: float,
               until: Any = None) -> bool:
    """Spin ``node`` until each of its publishers matched every graph node, from both ends.

    Our end: every subscription discovery shows on the topic, the contract's
    non-recorder subscribers among them (``nodes.discovery.discovered_subscribers``).
    Their end: each of those nodes reports on ``graph/ready`` as many matched
    publishers on the topic as discovery shows (ours included). ``until`` (a
    callable) must hold too.
    """
    import rclpy
    from std_msgs.msg import String

    from neuro_mrac import topics
    from neuro_mrac.nodes.discovery import discovered_subscribers
    from neuro_mrac.nodes.qos import qos_profile

    reports: dict[str, dict] = {}

    def on_ready(msg: Any) -> None:
        with contextlib.suppress(ValueError, TypeError):
            data = json.loads(msg.data)
            if isinstance(data, dict) and isinstance(data.get("node"), str):
                reports[data["node"].rsplit("/", 1)[-1]] = data

    sub = node.create_subscription(String, topics.GRAPH_READY, on_ready,
                                   qos_profile(topics.READY_QOS))

    def matched(t: str, p: Any) -> bool:
        count, seen = discovered_subscribers(node, t)
        graph = {s for s in topics.TOPICS_BY_NAME[t].subscribers if s != "recorder"} \
            if t in topics.TOPICS_BY_NAME else set()
        writers = node.count_publishers(t)
        return (graph <= seen and p.get_subscription_count() >= count
                and all(reports.get(s, {}).get("subs", {}).get(t, 0) >= writers for s in graph))

    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            if all(matched(t, p) for t, p in pubs.items()) and (until is None or until()):
                return True
            rclpy.spin_once(node, timeout_sec=0.05)
        return False
    finally:
        node.destroy_subscription(sub)


def _bare(k: float, values: list[float]) -> bytes:
    """A Float64MultiArray with no layout (as `ros2 topic pub` sends)."""
    import struct
    data = [float(k), *values]
    body = struct.pack("<II", 0, 0) + struct.pack("<I", len(data))
    body += b"\0" * ((-len(body)) % 8)
    return b"\x00\x01\x00\x00" + body + struct.pack(f"<{len(data)}d", *data)
