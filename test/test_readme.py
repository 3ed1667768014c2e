import re
from pathlib import Path

from neuro_mrac import registry
from neuro_mrac.reference_tables import BEGIN, END, tables

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"


def test_readme_tables_match_the_code():
    """the README's topic and parameter tables are exactly what the code says.

    Regenerate with: python -m neuro_mrac.reference_tables
    """
    text = README.read_text()
    assert BEGIN in text and END in text
    block = text[text.index(BEGIN):text.index(END) + len(END)]
    assert block == tables(), "README is out of date: run python -m neuro_mrac.reference_tables"


def test_readme_commands_exist():
    """every `neuro-mrac <command>` the README shows is a real subcommand."""
    from neuro_mrac.cli import build_parser

    parser = build_parser()
    action = next(a for a in parser._actions if a.dest == "command")
    used = set(re.findall(r"neuro-mrac ([a-z][a-z-]+)", README.read_text()))
    assert used, "README shows no command"
    assert used <= set(action.choices), used - set(action.choices)


def test_readme_names_every_node_executable():
    """the README shows `ros2 run` for every node the package installs."""
    text = README.read_text()
    for exe in registry.LOOP_NODES + (registry.RECORDER,):
        assert re.search(rf"ros2 run neuro_mrac {exe}\b", text), exe


def test_readme_links_and_figures_exist():
    """every relative link and image in the README points at a file in the repository."""
    for target in re.findall(r"\]\(([^)#]+)\)", README.read_text()):
        if "://" not in target:
            assert (ROOT / target).exists(), target
