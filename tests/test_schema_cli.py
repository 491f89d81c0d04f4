"""`rpo schema`: the JSON Schema of task files, for editors. It is valid JSON and a valid
draft 2020-12 schema, it names every top-level task key, and the shipped task files (with
the loader's shorthands, such as `skeleton: [pull_right, grasp_reorient]`) conform to it.

The schema is checked with jsonschema, which the test extra brings (Ray depends on it)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jsonschema
import pytest
import yaml

from rpo_framework.cli import main
from rpo_framework.task import Task

ROOT = Path(__file__).resolve().parents[1]
TASK_FILES = sorted((ROOT / "tasks").glob("*.yaml")) + [ROOT / "examples" / "skill_plugin_template" / "tasks" / "lift_turn.yaml"]


@pytest.fixture(scope="module")
def schema():
    import io
    from contextlib import redirect_stdout

    buf = io.StringIO()
    with redirect_stdout(buf):
        code = main(["schema"])
    assert code == 0
    return json.loads(buf.getvalue())  # valid JSON


def test_schema_is_a_draft_2020_12_schema_of_the_top_level_task_keys(schema):
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["type"] == "object" and schema["additionalProperties"] is False
    assert set(schema["properties"]) == set(Task.model_fields)
    assert {"name", "backend", "surfaces", "object", "goal", "skeleton", "samplers", "planner"} <= set(schema["properties"])
    assert sorted(schema["required"]) == ["goal", "name", "object", "skeleton"]


@pytest.mark.parametrize("path", TASK_FILES, ids=lambda p: p.name)
def test_shipped_task_files_conform(schema, path):
    errors = [f"{list(e.absolute_path)}: {e.message}" for e in
              jsonschema.Draft202012Validator(schema).iter_errors(yaml.safe_load(path.read_text()))]
    assert errors == []


def test_the_documented_example_conforms(schema):
    block = re.search(r"```yaml\n(.*?)```", (ROOT / "docs" / "tasks.md").read_text(), re.S).group(1)
    assert list(jsonschema.Draft202012Validator(schema).iter_errors(yaml.safe_load(block))) == []


@pytest.mark.parametrize("change,where", [
    ({"colour": "red"}, []),                                           # unknown top-level key
    ({"skeleton": "pull_right"}, ["skeleton"]),                        # a name, not a list
    ({"skeleton": [{"skil": "pull_right"}]}, ["skeleton", 0]),
    ({"planner": {"k_max": 0}}, ["planner", "k_max"]),
    ({"object": {"shape": {"type": "sphere"}, "start": {"surface": "table", "xy": [0.3, 0]}}}, ["object", "shape"]),
])
def test_schema_flags_what_the_loader_refuses(schema, change, where):
    data = {**yaml.safe_load((ROOT / "tasks" / "grasp_pull.yaml").read_text()), **change}
    errors = list(jsonschema.Draft202012Validator(schema).iter_errors(data))
    assert errors and any(list(e.absolute_path)[:len(where)] == where for e in errors), [e.message for e in errors]
