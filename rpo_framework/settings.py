"""Plugin settings: a pydantic model per plugin, checked like the task file.

A skill, sampler or precondition declares its settings as a :class:`PluginSettings`
subclass on its class attribute ``Settings``: every setting with its type, its default
and (as the field's description) what it means. The plugin's base class validates the
keyword arguments it is constructed with against it (:func:`validate_settings`) and keeps
the result both as the model (``plugin.config``) and as a plain dict (``plugin.settings``).
An unknown setting or a wrong value is one :class:`~rpo_framework.errors.RpoError` that
names every problem by its path, as the task file's errors do; ``rpo validate`` reports
them with their place in the task (``samplers.settings.heuristic.palm_angles: ...``), and
``rpo plugins --json`` shows each model's JSON schema.

    class MySettings(PluginSettings):
        reach: float = Field(0.5, gt=0, description="m, how far the palm may go")

    class MySkill(PalmSkill):
        Settings = MySettings

A plugin that declares no model (``Settings = None``) gets its keyword arguments as they are.
"""

from __future__ import annotations

from typing import Any, Mapping

from pydantic import BaseModel, ConfigDict, ValidationError

from .errors import RpoError

#: Names pydantic puts in an error's location for the member of a union that failed;
#: they are not part of the setting's path.
_UNION_MEMBERS = {"str", "int", "float", "bool", "none", "list", "dict", "tuple", "is-instance[Path]"}


class PluginSettings(BaseModel):
    """Base of every plugin's settings: unknown keys are errors, values are checked when
    given (defaults are trusted)."""

    model_config = ConfigDict(extra="forbid", arbitrary_types_allowed=True)


def _path(loc: tuple, where: str) -> str:
    parts = [str(p) for i, p in enumerate(loc)
             if i == 0 or not (isinstance(p, str) and (p in _UNION_MEMBERS or "[" in p))]
    return ".".join([where] * bool(where) + parts) or "(settings)"


def settings_problems(model: type[PluginSettings], given: Mapping[str, Any], where: str = "") -> list[str]:
    """Every problem of the settings ``given`` for ``model``, one line each, named by its
    path (below ``where``, e.g. ``skill_settings.pull_right``); empty when they are valid."""
    if not isinstance(given, Mapping):
        return [f"{where or '(settings)'}: expected a mapping of setting -> value"]
    try:
        model.model_validate(dict(given))
    except ValidationError as err:
        return _messages(err, model, where)
    return []


def _messages(err: ValidationError, model: type[PluginSettings], where: str) -> list[str]:
    out, unknown = [], False
    for e in err.errors():
        msg = e["msg"]
        if msg.startswith("Value error, "):
            msg = msg[len("Value error, "):]
        if e["type"] == "extra_forbidden":
            msg, unknown = "unknown setting (check the spelling)", True
        out.append(f"{_path(e['loc'], where)}: {msg}")
    if unknown:
        out.append(f"{where + ': ' if where else ''}known settings: {', '.join(model.model_fields)}")
    return list(dict.fromkeys(out))


def validate_settings(model: type[PluginSettings], given: Mapping[str, Any], what: str,
                      where: str = "") -> PluginSettings:
    """``given`` validated into ``model``; an :class:`RpoError` headed ``what`` (e.g.
    ``sampler 'heuristic'``) listing every problem otherwise."""
    if not isinstance(given, Mapping):
        raise RpoError(f"{what}: invalid settings", settings_problems(model, given, where))
    try:
        return model.model_validate(dict(given))
    except ValidationError as err:
        raise RpoError(f"{what}: invalid settings", _messages(err, model, where)) from None


def settings_schema(model: type[PluginSettings] | None) -> dict[str, Any] | None:
    """The JSON schema of a settings model (``None`` for a plugin without one)."""
    return None if model is None else model.model_json_schema()


def settings_from_defaults(name: str, base: type[PluginSettings], defaults: Mapping[str, Any]) -> type[PluginSettings]:
    """A subclass of ``base`` with the settings ``defaults`` (``name: default``): new
    defaults of ``base``'s settings keep their type and description; new settings are typed
    by their default (bool, int, float, str, else anything)."""
    from pydantic import Field, create_model

    fields: dict[str, Any] = {}
    for key, value in defaults.items():
        known = base.model_fields.get(key)
        if known is not None:
            fields[key] = (known.annotation, Field(value, description=known.description))
        else:
            kind = type(value) if isinstance(value, (bool, int, float, str)) else Any
            fields[key] = (kind, Field(value))
    return create_model(name, __base__=base, **fields)
