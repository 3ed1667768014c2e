"""A fixed commit of this repository, installed beside the working tree, for benchmarks.

A speed figure means something only next to a baseline measured in the same run on the
same machine, so each benchmark runs the code under test and a fixed earlier commit side
by side. ``build(commit)`` exports that commit (``git archive``) and installs it into a
virtualenv of its own, once: the result is cached under ``NEURO_MRAC_BASELINES``
(default ``~/.cache/neuro_mrac/baselines/<sha>``) and later calls return at once. The
tree under test is ``current()``: the interpreter running the benchmark.

    from baseline import build, current
    for b in (build("8d17618"), current()):
        subprocess.run([str(b.cli), "run", "config/example1.yaml"], cwd=b.root)
"""

from __future__ import annotations

import fcntl
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = ["Build", "build", "current", "resolve"]

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Build:
    """One installed version of the package: its source tree, interpreter and CLI."""

    label: str      # the commit as given, or "HEAD" (with a '+' when the tree is dirty)
    commit: str     # full SHA of the commit (for the working tree: HEAD's)
    root: Path      # its source tree (configs, bench/, test/)
    python: Path    # the virtualenv's interpreter
    cli: Path       # its `neuro-mrac`


def _git(*args: str) -> str:
    return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True,
                          text=True).stdout.strip()


def resolve(commit: str) -> str:
    """The full SHA of ``commit`` (a ValueError naming it when it is no commit here)."""
    try:
        return _git("rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}")
    except subprocess.CalledProcessError:
        raise ValueError(f"baseline {commit!r} is not a commit of {ROOT}") from None


def _cache() -> Path:
    return Path(os.environ.get("NEURO_MRAC_BASELINES")
                or Path.home() / ".cache" / "neuro_mrac" / "baselines")


def build(commit: str, extras: str = "ros", quiet: bool = True) -> Build:
    """``commit`` exported and installed (with ``extras``) in its own virtualenv, cached.

    Builds of the same commit by two benchmarks at once wait for each other (a lock
    file); a build that failed half-way is redone.
    """
    sha = resolve(commit)
    home = _cache() / f"{sha[:12]}-{extras.replace(',', '_')}"
    src, venv, done = home / "src", home / "venv", home / "installed"
    home.mkdir(parents=True, exist_ok=True)
    with open(home / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not done.exists():
            if not quiet:
                print(f"baseline {commit}: exporting {sha[:12]} and installing into {venv}",
                      file=sys.stderr)
            subprocess.run(["rm", "-rf", str(src), str(venv)], check=True)
            src.mkdir()
            archive = subprocess.run(["git", "-C", str(ROOT), "archive", sha],
                                     check=True, capture_output=True).stdout
            subprocess.run(["tar", "-x", "-C", str(src)], input=archive, check=True)
            subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
            pip = subprocess.run([str(venv / "bin" / "pip"), "install", "-q",
                                  f"{src}[{extras}]"], cwd=str(home), capture_output=True,
                                 text=True)
            if pip.returncode:
                raise RuntimeError(f"baseline {commit}: pip install failed:\n{pip.stderr}")
            done.write_text(sha + "\n")
    return Build(commit, sha, src, venv / "bin" / "python", venv / "bin" / "neuro-mrac")


def current() -> Build:
    """The tree under test: this repository, run by the interpreter running the benchmark."""
    dirty = bool(_git("status", "--porcelain", "--untracked-files=no"))
    exe = Path(sys.executable)
    return Build("HEAD+" if dirty else "HEAD", _git("rev-parse", "HEAD"), ROOT, exe,
                 exe.parent / "neuro-mrac")


if __name__ == "__main__":
    import argparse
    parser = argparse.ArgumentParser(description="install a baseline commit for benchmarks")
    parser.add_argument("commit")
    parser.add_argument("--extras", default="ros")
    args = parser.parse_args()
    try:
        b = build(args.commit, args.extras, quiet=False)
    except ValueError as exc:
        sys.exit(f"error: {exc}")
    print(f"{b.label} {b.commit[:12]}: {b.python}")
