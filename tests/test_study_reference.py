"""The study-file reference of the documentation (vict_mc/design/study_reference.py) covers every key the
parser accepts, has a text for each, keeps no text for a key that is gone, and knows every key the
shipped studies use."""

import json
import tomllib
from pathlib import Path

from vict_mc.design import limits, schema, study_reference

ROOT = Path(__file__).resolve().parents[1]


def test_every_key_has_a_text():
    assert study_reference.undocumented() == []


def test_no_text_outlives_its_key():
    assert set(study_reference.STUDY_TEXT) == set(schema.STUDY_KEYS)
    assert set(study_reference.REPORT_TEXT) == set(schema.REPORT_KEYS)
    assert set(limits.COMMON_TEXT) == set(limits.COMMON_KEYS) and set(limits.LIMIT_TEXT) == set(limits.LIMIT_KEYS)
    assert set(study_reference.as_dict()["reliability"]) == set(limits.section_keys())
    assert set(study_reference.TRACK_EXTRA_TEXT) == set(schema.TRACK_EXTRA) - set(schema.TRACK_TABLES)


def test_the_sections_are_the_parsers():
    documented = study_reference.as_dict()
    for section, cls in schema.PARAM_SECTIONS.items():
        names = {f for f in cls.__dataclass_fields__}
        assert names <= set(documented[section])
    assert set(documented["study"]) == set(schema.STUDY_KEYS)
    kinds = {s.split("(")[1].rstrip(")") for s in documented if s.startswith("irregularity (")}
    assert kinds == set(schema.irregularity_kinds())


def _keys(table: dict, prefix: str = ""):
    for key, value in table.items():
        if key == "vehicle" and isinstance(value, list):  # [[vehicle]]: a train, each car a [vehicle] table
            for car in value:
                yield from _keys(car, "vehicle.")
        elif isinstance(value, dict) and "dist" not in value:
            yield from _keys(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def test_every_key_the_studies_use_is_documented():
    documented = {f"{section}.{name}" for section, names in study_reference.as_dict().items() for name in names}
    missing = set()
    for path in sorted((ROOT / "studies").rglob("*.toml")):
        raw = tomllib.loads(path.read_text())
        for i, irr in enumerate(raw.pop("irregularity", [])):
            missing |= {
                f"{path.name}: irregularity.{i}.{k}"
                for k in irr
                if f"irregularity ({irr['kind']}).{k}" not in documented
            }
        for k, lim in enumerate(raw.get("reliability", {}).pop("limit", [])):
            missing |= {
                f"{path.name}: reliability.limit.{k}.{n}" for n in lim if f"reliability.limit.{n}" not in documented
            }
        raw.pop("sweep", None)
        report = raw.pop("report", {})
        missing |= {f"{path.name}: report.{k}" for k in report if f"report.{k}" not in documented}
        for key, _ in _keys(raw):
            if key not in documented:
                missing.add(f"{path.name}: {key}")
    assert missing == set()


def test_markdown_lists_every_key():
    text = study_reference.markdown()
    for key in study_reference.all_keys():
        assert f"| `{key.name}` |" in text


def test_the_tutorials_are_committed_without_outputs():
    """The docs build executes them (mkdocs-jupyter, allow_errors false): outputs in git would be stale."""
    notebooks = sorted((ROOT / "docs" / "tutorials").glob("*.ipynb"))
    assert len(notebooks) >= 3
    for path in notebooks:
        nb = json.loads(path.read_text())
        for cell in nb["cells"]:
            if cell["cell_type"] == "code":
                assert cell.get("outputs", []) == [] and cell.get("execution_count") is None, path.name
