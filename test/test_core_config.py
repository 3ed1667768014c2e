from pathlib import Path

import pytest
import yaml

from neuro_mrac.core.config import from_dict, load_config, non_fact_keys
from neuro_mrac.core.schema import CONFIG_FACTS, SCHEMA, ConfigError

CONFIGS = sorted(Path(__file__).resolve().parent.parent.joinpath("config").rglob("*.yaml"))


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: str(p.relative_to(p.parents[1])))
def test_every_shipped_config_loads(path, monkeypatch):
    """every config in config/ validates (the user plants of config/holdout/ and
    config/holdout2/ with their directory on the import path, as their READMEs run them)."""
    monkeypatch.syspath_prepend(str(path.parent))
    cfg = load_config(path)
    assert cfg.samples >= 1


def base():
    return {"/**": {"ros__parameters": {"seed": 1}},
            "identifier": {"ros__parameters": {"hidden": 4}}}


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d["identifier"]["ros__parameters"].update(hiden=4), "unknown parameter 'hiden'"),
    (lambda d: d["identifier"]["ros__parameters"].update(hidden=0), "'hidden' = 0 is below"),
    (lambda d: d["identifier"]["ros__parameters"].update(hidden=2.5), "must be an integer"),
    (lambda d: d["identifier"]["ros__parameters"].update(learning_rate="x"), "must be a number"),
    (lambda d: d.update(identifer={"ros__parameters": {}}), "unknown section 'identifer'"),
    (lambda d: d["/**"]["ros__parameters"].update(hidden=3), "not a shared parameter"),
    (lambda d: d["/**"]["ros__parameters"].update(mode="fast"), "must be one of"),
    (lambda d: d.update(controller={"hidden": 3}), "ros__parameters"),
    (lambda d: d["/**"]["ros__parameters"].update(u_min=5.0, u_max=1.0), "must be below"),
])
def test_bad_config_is_one_line_error_naming_the_key(mutate, match):
    """unknown keys and out-of-range values are rejected with one line naming them."""
    d = base()
    mutate(d)
    with pytest.raises(ConfigError, match=match) as info:
        from_dict(d)
    assert "\n" not in str(info.value)


def test_shared_values_reach_every_node():
    """/** sets a shared value everywhere it is declared; a section may repeat it."""
    d = base()
    d["/**"]["ros__parameters"]["sample_time"] = 0.01
    d["controller"] = {"ros__parameters": {"sample_time": 0.01}}
    cfg = from_dict(d)
    assert cfg.params("plant_sim")["sample_time"] == 0.01
    assert cfg.params("controller")["sample_time"] == 0.01
    assert cfg.params("identifier")["seed"] == 1


@pytest.mark.parametrize("section, key, value", [
    ("controller", "sample_time", 0.02),
    ("orchestrator", "pipelined", True),    # once ran the in-process loop pipelined only
    ("plant_sim", "seed", 3),
])
def test_a_shared_value_set_differently_in_one_section_is_refused(section, key, value):
    """a node reads /** and its own section: one section's shared value would reach it alone."""
    d = base()
    d[section] = {"ros__parameters": {key: value}}
    with pytest.raises(ConfigError, match=f"{section}: '{key}' = .* differs from the "
                                          "experiment's .*set it in /\\*\\*"):
        from_dict(d)


def test_overrides_win(tmp_path):
    """command-line overrides replace the file's shared values."""
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(base()))
    cfg = load_config(p, {"seed": 7, "duration": 0.5})
    assert cfg.experiment["seed"] == 7 and cfg.samples == 500


def test_missing_and_malformed_files(tmp_path):
    """a missing file or bad YAML is a one-line error."""
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1,\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(bad)


def test_every_parameter_is_described():
    """each schema entry carries a description a ROS user sees in its descriptor."""
    for node, params in SCHEMA.items():
        for name, spec in params.items():
            assert spec.description, f"{node}.{name}"


def with_section(section: str, **values) -> dict:
    d = base()
    d.setdefault(section, {"ros__parameters": {}})["ros__parameters"].update(values)
    return d


@pytest.mark.parametrize("section, values, match", [
    ("controller", {"rate_ao": 0.2, "y_taps": 2},
     "controller: unknown parameter 'rate_ao' \\(did you mean 'rate_a0' or 'rate_a1'\\?\\)"),
    ("controller", {"rat_a0": 0.2}, "unknown parameter 'rat_a0' \\(did you mean 'rate_a0'\\?\\)"),
    ("identifier", {"learning_rte": 0.2}, "did you mean 'learning_rate'\\?"),
    ("controler", {}, "unknown section 'controler' \\(did you mean 'controller'\\?\\)"),
    ("sensitivity", {"gate_timeout": 1.0},
     "sensitivity 'gate_timeout' = 1 must equal controller 'warmup_max' = 2"),
    ("plant_sim", {"model": "lti", "lti_num": [1.0, 2.0], "lti_den": [1.0, 3.0]},
     "plant_sim: G\\(s\\) = .* is not strictly proper: y\\(k\\) would depend on u\\(k\\)"),
    ("plant_sim", {"model": "lti", "lti_num": [0.0, 0.0], "lti_den": [1.0, 3.0]},
     "plant_sim: 'lti_num' is zero"),
    ("plant_sim", {"model": "lti", "lti_den": [3.0]}, "'lti_den' must have degree >= 1"),
    ("plant_sim", {"model": "lti", "y0": 1.5},
     "plant_sim: 'y0' = 1.5: an lti plant starts at rest"),
    ("reference_model", {"signal": "steps", "levels": []}, "'steps' needs at least one entry"),
    ("augmented_output", {"A": [1.5], "B": [0.5]}, "root outside the unit"),
    ("augmented_output", {"A": [0.1], "B": [0.1, 0.2]}, "'B' must hold n\\*n numbers"),
    ("augmented_output", {"B": [0.1]}, "'B' is given but 'A' is not"),
])
def test_a_config_that_cannot_run_is_refused_at_load(section, values, match):
    """every constraint between parameters is checked when the file is loaded, one line."""
    with pytest.raises(ConfigError, match=match) as info:
        from_dict(with_section(section, **values), Path("x.yaml"))
    assert "\n" not in str(info.value) and str(info.value).startswith("x.yaml: ")


@pytest.mark.parametrize("section, values", [
    ("sensitivity", {"gate_timeout": 1.0, "gate_error_ratio": 0.0}),   # gate off: no bound
    ("plant_sim", {"model": "lti", "lti_num": [2.0], "lti_den": [1.0, 1.0]}),
    ("plant_sim", {"model": "example1", "y0": 1.5}),
])
def test_configs_that_can_run_still_load(section, values):
    """the checks refuse only what cannot run."""
    from_dict(with_section(section, **values))


FACT_CONFIGS = [p for p in CONFIGS if "paper" not in p.relative_to(p.parents[1]).parts
                and p.parent.name != "paper"]


@pytest.mark.parametrize("path", FACT_CONFIGS, ids=lambda p: p.name)
def test_configs_state_only_facts(path):
    """a config under config/ (not config/paper/) sets no key outside CONFIG_FACTS: every
    learning option stays at its default or is chosen by the blocks from measurements."""
    assert non_fact_keys(yaml.safe_load(path.read_text())) == []


def test_non_fact_keys_names_each_offender():
    """the rule itself: allowed keys pass, learning options are named section.key, eq 4's
    A and B, the sizes, taps and warm-up among them."""
    raw = {"/**": {"ros__parameters": {"sample_time": 0.01, "y_max": 1.0, "pipelined": True}},
           "plant_sim": {"ros__parameters": {"model": "tank", "y0": 5.0}},
           "identifier": {"ros__parameters": {"hidden": 4, "predict_increment": True}},
           "controller": {"ros__parameters": {"warmup": 0.2, "step_rule": "gauss_newton"}},
           "augmented_output": {"ros__parameters": {"A": [0.1], "B": [0.0]}}}
    assert non_fact_keys(raw) == ["/**.pipelined", "identifier.hidden",
                                  "identifier.predict_increment", "controller.warmup",
                                  "controller.step_rule", "augmented_output.A",
                                  "augmented_output.B"]
    assert set(CONFIG_FACTS) <= set(SCHEMA) | {"/**"}
