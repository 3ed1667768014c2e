"""The typed parameter records of core/params.py: SCHEMA's sections, defaults only there."""

import ast
import dataclasses
from pathlib import Path

import pytest

from neuro_mrac.core import params
from neuro_mrac.core.config import resolve
from neuro_mrac.core.schema import SCHEMA, ConfigError

RECORDS = [params.PlantParams, params.ReferenceParams, params.AugmentedParams,
           params.IdentifierParams, params.SensitivityParams, params.ControllerParams]
CORE = Path(params.__file__).resolve().parent
# Modules of core/ that read raw mappings on purpose: a params file being validated, the
# environment.
RAW = {"config.py", "kernel.py"}


def schema_type(spec) -> str:
    default = spec.default
    if spec.per_entry is not None:
        return "Entries"    # a number, or one per output / input
    if isinstance(default, list):
        return "tuple[str, ...]" if default and isinstance(default[0], str) else \
            "tuple[float, ...]"
    return type(default).__name__


@pytest.mark.parametrize("record", RECORDS, ids=lambda r: r.SECTION)
def test_fields_are_the_sections_keys_with_their_types(record):
    """a record's fields are its SCHEMA section's keys, in order, typed as SCHEMA types them."""
    got = [(f.name, f.type) for f in dataclasses.fields(record)]
    want = [(k, schema_type(p)) for k, p in SCHEMA[record.SECTION].items()]
    assert got == want


@pytest.mark.parametrize("record", RECORDS, ids=lambda r: r.SECTION)
def test_defaults_come_from_schema_alone(record):
    """no field has a default of its own; a resolved empty section gives SCHEMA's."""
    assert all(f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
               for f in dataclasses.fields(record))
    rec = record.of(resolve(record.SECTION, {}))
    for key, p in SCHEMA[record.SECTION].items():
        want = tuple(p.default) if isinstance(p.default, list) else p.default
        assert getattr(rec, key) == want, key
    with pytest.raises(dataclasses.FrozenInstanceError):
        rec.sample_time = 1.0


def test_a_section_is_resolved_first():
    """a missing or unknown key is a one-line ConfigError naming it."""
    section = resolve("controller", {})
    del section["rate_delta"]
    with pytest.raises(ConfigError, match="controller: no value for 'rate_delta'"):
        params.ControllerParams.of(section)
    with pytest.raises(ConfigError, match="sensitivity: unknown parameter 'nope'"):
        params.SensitivityParams.of({**resolve("sensitivity", {}), "nope": 1})


@pytest.mark.parametrize("path", sorted(p for p in CORE.glob("*.py") if p.name not in RAW),
                         ids=lambda p: p.name)
def test_core_blocks_restate_no_default(path):
    """the blocks read their records: no ``.get(key, default)`` and no ``g = params.get``."""
    bad = [f"{path.name}:{node.lineno} uses .get" for node in ast.walk(ast.parse(path.read_text()))
           if isinstance(node, ast.Attribute) and node.attr == "get"]
    assert not bad, "\n".join(bad)


def test_network_sizes():
    """the records give the networks' input counts: NNI 5 (3 y, 2 u) plus d u taps, NNC 6."""
    assert params.IdentifierParams.of(resolve("identifier", {})).inputs() == 5
    assert params.IdentifierParams.of(resolve("identifier", {"input_delay": 2})).inputs() == 7
    assert params.IdentifierParams.of(resolve("identifier", {"input_delay": 1})).inputs(2, 3) \
        == 2 * 3 + 3 * (2 + 1)
    assert params.ControllerParams.of(resolve("controller", {})).inputs() == 6
    assert params.ControllerParams.of(resolve("controller", {})).inputs(2, 3) == 2 * 4 + 3 * 2
