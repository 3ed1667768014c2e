"""Every command in the README's ```bash blocks runs, on the installed package, and exits 0.

The README is parsed here, so a command added to it is covered without editing this
file. What a command needs to run in a test is stated once, in ``RULES`` (one line
per rule, matched in order and combined): a shorter run, a placeholder filled in
from an earlier step's output, a process beside it, the exit code it documents.
A block whose lines are all ``ros2 run`` is one step: its nodes run together.

The commands run verbatim in a scratch directory laid out like the repository
root (``.venv`` is the venv running the tests, a non-editable install: CI's fresh
one), each on the test's own ROS domain. The set-up and test commands themselves
are what ``.ci/run`` runs, which is checked instead of running them again.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest
from conftest import ROOT, SOURCE, claim_domain, kill_domain

import neuro_mrac

README = ROOT / "README.md"
SHORT = "0.3"   # seconds of a graph or in-process run


@dataclass(frozen=True)
class Rule:
    """How to run the commands matching ``pattern`` (a regex) in a test."""

    pattern: str
    add: str = ""                       # appended arguments
    sub: tuple[str, str] = ("", "")     # (regex, replacement)
    beside: str = ""                    # a process running during the command, then SIGINT
    expect: int = 0                     # the exit code the README documents for it
    refused: str = ""                   # or exit 2 with this message, as the README documents
    behind: bool = False                # a realtime run: exit 1 that names only timing
                                        # reasons passes too (see fell_behind)
    ci: str = ""                        # not run here: .ci/run must run it, verbatim
    skip: str = ""                      # cannot run here: why
    note: str = ""


RULES: tuple[Rule, ...] = (
    Rule(r"^python3 -m venv \.venv", ci="the set-up: CI's fresh venv is what runs these"),
    Rule(r"/python -m pytest$", ci="the test command: these tests are part of it"),
    Rule(r"^NEURO_MRAC_KERNEL=numpy .*/python -m pytest -m kernel$",
         ci="the numpy pass: part of the test command's set, again on the reference"),
    Rule(r"neuro-mrac (run|sim) ", add=f"--duration {SHORT}"),
    # A short realtime run is mostly its start-up, whose first samples can miss: the
    # budget of test_graph_realtime (5 %) instead of the 1 % a full run is held to.
    Rule(r"neuro-mrac run .*--mode realtime", add="-p deadline_miss_budget:=0.05",
         # The README: below what this machine sustains, a realtime run is refused (exit 2)
         # with one line naming the figure; on a slow host that is the documented outcome.
         refused=r"^neuro-mrac run: error: realtime at Ts = [\d.]+ ms is more than this machine "
                 r"sustains", behind=True),
    Rule(r"example5_modbus|example5_serial|example6_modbus|rig-sim",
         skip="needs the rig simulator serving the link: test/test_hardware_graph.py "
              "starts one and runs the link configs, check-plant and plant_hw against it"),
    Rule(r"neuro-mrac sweep ", sub=(r"--seeds 0-9", "--seeds 0"),
         note="full length: a short run does not track (exit 1)"),
    Rule(r"--scheduler tcp://HOST", skip="needs a dask cluster at HOST"),
    Rule(r"neuro-mrac replay ", beside=".venv/lib/neuro_mrac/recorder --ros-args "
         "-p bag_path:=bags/replayed-<n>", note="a listener on every topic"),
    Rule(r"bench/core_bench\.py", add="--help",
         note="minutes: builds the baseline commit, alternates rounds of every example"),
    Rule(r"bench/bag_bench\.py", add="--seconds 0.5 --rates 1000"),
    Rule(r"bench/cost_curve\.py", add="--duration 0.05 --repeat 1 --no-graph",
         note="~4 min with the graph runs"),
    Rule(r"bench/horizon_oracle\.py", add="-p duration:=0.5", note="four 60 s runs"),
    Rule(r"bench/horizon_free\.py", add="--duration 0.5", note="three 60 s runs"),
    Rule(r"bench/graph_bench\.py", add="--help", note="~30 s even at --duration 0.3"),
    Rule(r"bench/graph_cost\.py", add="--help",
         note="minutes: builds the baseline commit, alternates 10 s runs"),
    Rule(r"bench/realtime_bench\.py", add="--help",
         note="minutes: 18 realtime runs and a baseline install"),
    Rule(r"bench/cpu_per_sample\.py", add="--help",
         note="builds and installs the baseline commit, then minutes of graph runs"),
    Rule(r"bench/log_cost\.py", add="--lines 50"),
    Rule(r"^ros2 run neuro_mrac ", sub=(r"^ros2 run neuro_mrac (\w+)", r".venv/lib/neuro_mrac/\1"),
         note="ros2cli is not installed: the same executables, as the README says"),
    Rule(r"^ros2 run neuro_mrac (?!recorder)", add=f"-p duration:={SHORT}"),
)
# Placeholders, filled from what earlier steps printed (or a stand-in plant).
PLACEHOLDERS = {
    "bags/<run>": lambda state: state["bag"],
    "<plant command>": lambda state: (".venv/lib/neuro_mrac/plant_sim --ros-args "
                                      "--params-file config/example5_rig.yaml"),
}
BAG_LINE = re.compile(r"^\s*bag\s+(/\S+)\s*$", re.M)


@dataclass
class Step:
    """One README command (or a block of ``ros2 run`` nodes run together)."""

    lines: list[str]
    rules: list[Rule] = field(default_factory=list)

    @property
    def id(self) -> str:
        words = self.lines[0].split()
        return " ".join(w.rsplit("/", 1)[-1] for w in words[:3]) + (
            f" (+{len(self.lines) - 1})" if len(self.lines) > 1 else "")


def readme_steps(text: str) -> list[Step]:
    """The commands of every ```bash block, comments dropped, with the rules that match."""
    steps = []
    for block in re.findall(r"```bash\n(.*?)```", text, re.S):
        lines = [re.sub(r"\s+#.*$", "", ln).strip() for ln in block.splitlines()]
        lines = [ln for ln in lines if ln]
        if lines and all(ln.startswith("ros2 run ") for ln in lines):
            groups = [lines]
        else:
            groups = [[ln] for ln in lines]
        for group in groups:
            step = Step(group)
            step.rules = [r for r in RULES if any(re.search(r.pattern, ln) for ln in group)]
            steps.append(step)
    return steps


def prepare(line: str, state: dict) -> str:
    """The command as run: placeholders filled, the rules matching the README's line applied."""
    original = line
    for rule in RULES:
        if re.search(rule.pattern, original):
            if rule.sub[0]:
                line = re.sub(rule.sub[0], rule.sub[1], line)
            if rule.add:
                line = f"{line} {rule.add}"
    for holder, fill in PLACEHOLDERS.items():
        if holder in line:
            line = line.replace(holder, fill(state))
    return line


STEPS = readme_steps(README.read_text())


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A scratch repository root: .venv (this venv), config/, bench/; one ROS domain."""
    if Path(neuro_mrac.__file__).resolve().parent == SOURCE.resolve():
        pytest.skip("the README commands are checked on a non-editable install")
    ws = tmp_path_factory.mktemp("readme")
    (ws / ".venv").symlink_to(sys.prefix)
    for name in ("config", "bench", "test"):
        (ws / name).symlink_to(ROOT / name)
    domain = claim_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               PYTHONUNBUFFERED="1", MPLBACKEND="Agg")
    yield {"dir": ws, "env": env, "domain": domain}
    left = kill_domain(domain)
    assert not left, f"README commands left processes behind: {left}"


def start(cmd: str, ws: dict) -> subprocess.Popen:
    return subprocess.Popen(["bash", "-c", cmd], cwd=ws["dir"], env=ws["env"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def stop(proc: subprocess.Popen, timeout: float = 15) -> tuple[int, str, str]:
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGINT)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def wait_for_done(ws: dict, timeout: float = 60) -> bool:
    """Until the plant says on graph/status that the run is done."""
    code = ("import sys; from neuro_mrac.plant_contract import Probe; p = Probe(int(sys.argv[1]));"
            "ok = p.spin_until(lambda: any(s.get('done') for _, s in p.statuses), "
            f"{timeout}); p.close(); sys.exit(0 if ok else 1)")
    return subprocess.run([sys.executable, "-c", code, str(ws["domain"])], env=ws["env"],
                          capture_output=True, timeout=timeout + 30).returncode == 0


def fell_behind(proc: subprocess.CompletedProcess) -> str:
    """The reasons of a realtime run that only fell behind the wall clock, else "".

    The README's realtime command runs on whatever host runs the tests: a busy moment
    after its start-up check can make a short run miss deadlines. What is held instead
    is what the README promises any machine: no failure, no traceback, nothing lost
    from the bag, and every reason named, each a timing one (deadline misses,
    resynchronisations). That the command ends ok on a quiet host is a
    measurement (README, Benchmarks), not a test.
    """
    if "Traceback" in proc.stderr:
        return ""
    line = re.search(r"^neuro-mrac run: not ok: (.+)$", proc.stderr, re.M)
    lost = re.search(r"^\s*data_lost\s+(.+)$", proc.stdout, re.M)
    failure = re.search(r"^\s*failure\s+(.+)$", proc.stdout, re.M)
    if not line or not lost or lost.group(1).strip() != "none" or not failure or (
            failure.group(1).strip() != "None"):
        return ""
    reasons = line.group(1).split("; ")
    timing = all(r.startswith("deadline misses: ") or " resynchronised " in r for r in reasons)
    return line.group(1) if timing else ""


def test_ci_runs_the_readme_set_up_and_test_commands():
    """the commands not run here are the ones .ci/run runs, verbatim."""
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    skipped = [s for s in STEPS if any(r.ci for r in s.rules)]
    assert len(skipped) == 3, [s.lines for s in skipped]
    for step in skipped:
        assert step.lines[0] in [ln.strip() for ln in ci], step.lines[0]


@pytest.mark.ros
@pytest.mark.parametrize("step", [s for s in STEPS if not any(r.ci for r in s.rules)],
                         ids=lambda s: s.id)
def test_readme_command(step, workspace):
    skip = next((r.skip for r in step.rules if r.skip), "")
    if skip:
        pytest.skip(skip)
    expect = next((r.expect for r in step.rules if r.expect), 0)
    if any("bags/<run>" in line for line in step.lines) and "bag" not in workspace:
        pytest.fail("no earlier `neuro-mrac run` printed the path of its bag")
    cmds = [prepare(line, workspace) for line in step.lines]
    t0 = time.monotonic()
    if len(cmds) > 1:   # nodes of one graph, started by hand: they run until stopped
        procs = [start(c, workspace) for c in cmds]
        done = wait_for_done(workspace)
        results = [stop(p) for p in procs]
        assert done, "\n".join(err[-800:] for _, _, err in results)
        for cmd, (rc, _, err) in zip(cmds, results, strict=True):
            assert rc == expect, f"{cmd}: exit {rc}\n{err[-2000:]}"
    else:
        workspace["n"] = workspace.get("n", 0) + 1
        beside = next((r.beside for r in step.rules if r.beside), "").replace(
            "<n>", str(workspace["n"]))
        companion = start(beside, workspace) if beside else None
        proc = subprocess.run(["bash", "-c", cmds[0]], cwd=workspace["dir"],
                              env=workspace["env"], capture_output=True, text=True, timeout=120)
        if companion is not None:
            rc, _, err = stop(companion)
            assert rc == 0, f"{beside}: exit {rc}\n{err[-2000:]}"
        refused = next((r.refused for r in step.rules if r.refused), "")
        if refused and proc.returncode == 2 and re.search(refused, proc.stderr, re.M):
            assert "Traceback" not in proc.stderr, proc.stderr
            why = re.search(refused + ".*$", proc.stderr, re.M).group(0)
            print(f"{step.id}: refused as documented: {why}")
            return
        if any(r.behind for r in step.rules) and proc.returncode == 1 and fell_behind(proc):
            print(f"{step.id}: fell behind the wall clock, every reason named: "
                  f"{fell_behind(proc)}")
            return
        assert proc.returncode == expect, (f"{cmds[0]}: exit {proc.returncode}\n"
                                           f"{proc.stderr[-3000:]}{proc.stdout[-2000:]}")
        found = BAG_LINE.search(proc.stdout)
        if found and "bag" not in workspace:
            workspace["bag"] = shlex.quote(found.group(1))
    print(f"{step.id}: {time.monotonic() - t0:.1f} s")
