"""The plugin registry: entry points, lookup, errors, and `rpo plugins`."""

import json
from importlib import metadata

import pytest

import doubles
from rpo_framework import hookimpl, hookspecs
from rpo_framework import registry as registry_mod
from rpo_framework.cli import main
from rpo_framework.errors import RpoError
from rpo_framework.registry import KINDS, Registry


def fake_entry_points(*eps):
    def entry_points(group=None):
        return [e for e in eps if group in (None, e.group)]

    return entry_points


def test_every_hook_is_documented_and_named_with_prefix():
    specs = [n for n in dir(hookspecs) if n.startswith("rpo_")]
    assert set(specs) == {"rpo_register_backends", "rpo_register_skills", "rpo_register_samplers",
                          "rpo_register_preconditions"}
    for n in specs:
        doc = getattr(hookspecs, n).__doc__
        assert doc and "Return" in doc


def test_lookup_by_kind_and_name():
    reg = Registry(load_entry_points=False, plugins=[doubles])
    assert reg.get("skill", "planar") is doubles.PlanarSkill
    assert reg.names("sampler") == ["random_planar", "slow"]
    assert reg.has("precondition", "right_half")
    with pytest.raises(RpoError, match=r"unknown sampler 'nope' \(available: random_planar, slow\)"):
        reg.get("sampler", "nope")
    with pytest.raises(ValueError):
        reg.names("widget")


def test_broken_plugin_is_reported_and_others_load(monkeypatch):
    eps = [metadata.EntryPoint("good", "doubles", "rpo"), metadata.EntryPoint("broken", "no_such_module_xyz", "rpo")]
    monkeypatch.setattr(registry_mod.metadata, "entry_points", fake_entry_points(*eps))
    reg = Registry(load_entry_points=True)
    assert reg.has("skill", "planar")
    assert len(reg.errors) == 1 and "broken" in reg.errors[0].error and "no_such_module_xyz" in reg.errors[0].error
    with pytest.raises(RpoError, match="plugins that failed to load: broken"):
        reg.get("skill", "missing")


def test_duplicate_names_are_refused():
    class Other:
        @hookimpl
        def rpo_register_skills(self):
            return [type("Dup", (), {"name": "planar"})]

    reg = Registry(load_entry_points=False, plugins=[doubles, Other()])
    with pytest.raises(RpoError, match="both named 'planar'"):
        reg.names("skill")


def test_misspelt_hook_is_an_error():
    class Typo:
        @hookimpl
        def rpo_register_skils(self):
            return []

    with pytest.raises(Exception, match="rpo_register_skils"):
        Registry(load_entry_points=False, plugins=[Typo()])


def test_builtin_plugins_use_the_public_entry_point_group():
    eps = {e.name: e.value for e in metadata.entry_points(group="rpo")}
    assert any(v.startswith("rpo_plugins.") for v in eps.values())
    dist_eps = [e for e in metadata.distribution("rpo").entry_points if e.group == "rpo"]
    assert dist_eps, "rpo's own plugins must be declared as entry points"


def test_plugins_json_lists_kind_name_distribution_version(monkeypatch, capsys):
    monkeypatch.setattr(registry_mod, "_default", Registry(load_entry_points=False, plugins=[doubles]))
    assert main(["plugins", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    assert {"kind": "skill", "name": "planar"}.items() <= data[[d["name"] for d in data].index("planar")].items()
    assert all(set(d) == {"kind", "name", "distribution", "version", "settings"} for d in data)
    assert {d["kind"] for d in data} <= set(KINDS)
    assert main(["plugins"]) == 0
    assert "random_planar" in capsys.readouterr().out


def test_version_and_help(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("rpo ")
    for cmd in ("plugins", "validate", "plan", "run"):
        assert main([cmd, "--help"]) == 0
        assert "Usage" in capsys.readouterr().out


def test_hooks_are_called_through_pluggy_so_monitoring_sees_them():
    reg = Registry(load_entry_points=False, plugins=[doubles])
    calls = []
    undo = reg.pm.add_hookcall_monitoring(
        lambda name, impls, kwargs: calls.append((name, [i.plugin_name for i in impls])),
        lambda outcome, name, impls, kwargs: calls.append((name, outcome.get_result())))
    assert reg.names("skill") == ["planar"]
    undo()
    hooks = [c[0] for c in calls]
    assert set(hooks) == {"rpo_register_backends", "rpo_register_skills", "rpo_register_samplers",
                          "rpo_register_preconditions"}
    assert ("rpo_register_skills", [[doubles.PlanarSkill]]) in calls
    assert ("rpo_register_skills", [reg.pm.get_name(doubles)]) in calls


def test_rpo_trace_plugins_traces_every_hook_call_to_stderr(monkeypatch, capsys):
    monkeypatch.setenv("RPO_TRACE_PLUGINS", "1")
    reg = Registry(load_entry_points=False, plugins=[doubles])
    reg.names("sampler")
    err = capsys.readouterr().err
    assert "rpo hook rpo_register_samplers(): " in err
    assert "rpo hook rpo_register_samplers -> [['RandomPlanarSampler', 'SlowSampler']]" in err
    monkeypatch.delenv("RPO_TRACE_PLUGINS")
    Registry(load_entry_points=False, plugins=[doubles]).names("sampler")
    assert "rpo hook" not in capsys.readouterr().err


def test_a_raising_hook_is_traced_and_recorded_by_name(capsys):
    import io

    from rpo_framework.registry import trace_hook_calls

    class Broken:
        @hookimpl
        def rpo_register_skills(self):
            raise ValueError("boom")

    reg = Registry(load_entry_points=False, plugins=[doubles, Broken()])
    out = io.StringIO()
    trace_hook_calls(reg.pm, out)
    assert reg.names("skill") == ["planar"]
    assert "rpo_register_skills raised ValueError: boom" in out.getvalue()
    assert any("failed in rpo_register_skills: boom" in e.error for e in reg.errors)


def test_plugins_json_shows_each_settings_schema(capsys):
    assert main(["plugins", "--json"]) == 0
    data = {(d["kind"], d["name"]): d for d in json.loads(capsys.readouterr().out)}
    oracle = data[("sampler", "oracle")]["settings"]
    assert oracle["additionalProperties"] is False
    assert oracle["properties"]["flip_prob"] == {"default": 0.15, "description": "grasp-reorient: share of 180 "
                                                 "degree flips among the turns", "title": "Flip Prob", "type": "number"}
    assert data[("skill", "push_right")]["settings"]["properties"]["press_depth"]["default"] == 0.002
    assert data[("precondition", "reorient_region")]["settings"]["properties"]["x_range"]["default"] == [0.28, 0.46]
    assert data[("backend", "pybullet")]["settings"] is None


def test_task_settings_are_checked_with_their_yaml_paths():
    from rpo_framework.task import load_task

    with pytest.raises(RpoError) as exc:
        load_task("tasks/pull_grasp.yaml", ["samplers.settings.heuristic.palm_angles=many",
                                            "skill_settings.pull_right.speeed=1",
                                            "samplers.settings.gat_cvae.mask_threshold=2",
                                            "preconditions.grasp_reorient=[{name: reorient_region, "
                                            "settings: {x_range: [0.5, 0.4]}}]"],
                  registry=Registry())
    problems = exc.value.problems
    assert "samplers.settings.heuristic.palm_angles: Input should be a valid integer, unable to parse string as " \
           "an integer" in problems
    assert "skill_settings.pull_right.speeed: unknown setting (check the spelling)" in problems
    assert any(p.startswith("skill_settings.pull_right: known settings: press_depth, ") for p in problems)
    assert "samplers.settings.gat_cvae.mask_threshold: Input should be less than 1" in problems
    assert "preconditions.grasp_reorient.0.settings.x_range: must have low < high" in problems
    assert load_task("tasks/pull_grasp.yaml", registry=Registry()).name == "pull_grasp"


def test_a_settings_dict_still_extends_the_inherited_model():
    from rpo_framework.skills_base import LiftPalmSkill, LiftSkillSettings

    class Turn(LiftPalmSkill):
        name = "turn_test"
        arms = ("left", "right")
        SETTINGS = {**LiftPalmSkill.SETTINGS, "lift_height": 0.03, "max_turn_deg": 90.0}

    assert issubclass(Turn.Settings, LiftSkillSettings)
    assert Turn.Settings.model_fields["lift_height"].description == LiftSkillSettings.model_fields[
        "lift_height"].description
    s = Turn(max_turn_deg=45)
    assert s.settings["lift_height"] == 0.03 and s.settings["max_turn_deg"] == 45.0
    assert s.config.carry_clearance == 0.02
    with pytest.raises(RpoError, match="max_turn_deg: Input should be a valid number"):
        Turn(max_turn_deg="far")
