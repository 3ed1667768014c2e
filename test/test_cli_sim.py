import json
import subprocess
import sys
from pathlib import Path

import pytest

from neuro_mrac.cli import build_parser

pytestmark = pytest.mark.kernel   # the CI's numpy pass runs it too (test_numpy_pass.py)

ROOT = Path(__file__).resolve().parent.parent
EXAMPLE1 = ROOT / "config" / "paper" / "example1.yaml"


def cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "neuro_mrac.cli", *map(str, args)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120, **kw)


def subcommands():
    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    return sorted(action.choices)


def test_every_subcommand_has_help():
    """`neuro-mrac X --help` works for every subcommand and exits 0."""
    names = subcommands()
    assert "sim" in names
    for name in names:
        out = cli(name, "--help")
        assert out.returncode == 0, (name, out.stderr)
        assert "usage: neuro-mrac" in out.stdout


def test_sim_writes_the_summary_json_and_plot(tmp_path):
    """sim prints a summary, writes the JSON fields and a plot."""
    js, png = tmp_path / "s.json", tmp_path / "p.png"
    out = cli("sim", EXAMPLE1, "--duration", "0.5", "--seed", "2", "--json", js, "--plot", png)
    assert out.returncode == 0, out.stderr
    assert "rmse_last_third" in out.stdout
    s = json.loads(js.read_text())
    for key in ("rmse", "rmse_last_third", "max_abs_error_last_third",
                "identifier_rmse_last_third", "diverged", "samples", "wall_s",
                "samples_per_s"):
        assert key in s, key
    assert s["samples"] == 500 and s["seed"] == 2 and s["diverged"] is False
    assert png.stat().st_size > 10_000


def test_sim_json_dash_prints_the_summary_instead_of_a_file(tmp_path):
    """sim --json - prints the JSON summary on stdout (as run does) and writes no file '-'."""
    out = subprocess.run([sys.executable, "-m", "neuro_mrac.cli", "sim", str(EXAMPLE1),
                          "--duration", "0.2", "--json", "-"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["samples"] == 200
    assert not (tmp_path / "-").exists()


@pytest.mark.parametrize("content, match", [
    (None, "no such config file"),
    ("identifier:\n  ros__parameters:\n    hidden_units: 3\n", "unknown parameter 'hidden_units'"),
    ("identifier:\n  ros__parameters:\n    learning_rate: -1.0\n", "below its minimum"),
])
def test_bad_config_is_one_line_exit_2(tmp_path, content, match):
    """a bad config exits 2 with a single error line naming the problem, no traceback."""
    path = tmp_path / "c.yaml"
    if content is not None:
        path.write_text(content)
    out = cli("sim", path)
    assert out.returncode == 2
    assert match in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and "Traceback" not in out.stderr


def test_diverging_run_exits_1(tmp_path):
    """a loop that runs away is reported and exits 1."""
    path = tmp_path / "c.yaml"
    path.write_text(EXAMPLE1.read_text().replace("learning_rate: 0.002", "learning_rate: 50.0")
                    .replace("rate_a0: 0.0003", "rate_a0: 50.0"))
    out = cli("sim", path, "--duration", "2", "--json", tmp_path / "s.json")
    s = json.loads((tmp_path / "s.json").read_text())
    assert out.returncode == 1 and s["diverged"] is True
